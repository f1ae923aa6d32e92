"""Reports of a run: the summary table and the paper's figures."""
