"""The interconnected system's outputs carry the signal names (posforce.simulation.diagram)."""

from __future__ import annotations

import pytest

from posforce.simulation.diagram import build_diagram
from posforce.simulation.scenario import paper_scenario


@pytest.mark.parametrize("case", ["nonadaptive", "adaptive"])
def test_the_outputs_are_named_after_the_outlist(case):
    diagram = build_diagram(paper_scenario(), case)
    labels = diagram.system.output_labels
    assert labels == diagram.outlist
    assert not any(label.startswith("y[") for label in labels)
    assert labels[diagram.system.output_index["e[0]"]] == "e[0]"
    assert ("a_hat[0]" in labels) == (case == "adaptive")
    # the output named e[i] is the error: at the start e = xi_1(0) - zeta_d(0) = (e, -1.5, 0)
    y = diagram.system.output(0.0, diagram.x0, [])
    index = diagram.system.output_index
    assert [y[index[f"e[{i}]"]] for i in range(3)] == pytest.approx([0.2, -1.5, 0.0], abs=1e-12)
