"""The benchmarks' shared measure of one run against a reference run.

Imported by the benchmarks run as scripts (``python benchmarks/NAME.py`` puts this
folder first on the path): :func:`deviation` is the accuracy column of
``casadi_engine.py`` and the integration-error and sampling-effect columns of
``sampled_data.py``.
"""

from __future__ import annotations

import numpy as np

#: the summary's transient peaks compared by :func:`deviation`
PEAKS = ("peak_abs_e1", "peak_abs_e2", "peak_abs_e3", "peak_abs_e_lambda", "peak_abs_torque",
         "peak_abs_u_f")


def deviation(run, ref) -> tuple[float, float]:
    """The largest relative deviations of ``run`` from ``ref``.

    Parameters
    ----------
    run, ref
        Two completed runs (:class:`posforce.simulation.runner.RunResult`) of the
        same loop on the same output grid.

    Returns
    -------
    tuple of float
        (the final e, e_lambda, a_hat, each relative to its reference signal's largest
        absolute value; the summary's :data:`PEAKS` and, in the adaptive case, the
        estimate's extrema ``min_a_hat``/``max_a_hat`` (b_hat's), each relative to the
        reference's own value).
    """
    finals = []
    for name in ("e", "e_lambda", "a_hat"):
        a, b = run.signals[name][-1], ref.signals[name][-1]
        if b.size:
            scale = np.maximum(np.abs(ref.signals[name]).max(axis=0), 1e-300)
            finals.append(float(np.max(np.abs(a - b) / scale)))
    peaks = [abs(run.summary[k] - ref.summary[k]) / abs(ref.summary[k]) for k in PEAKS]
    if ref.summary.get("max_a_hat"):
        for k in ("max_a_hat", "min_a_hat"):
            got, want = np.asarray(run.summary[k], float), np.asarray(ref.summary[k], float)
            peaks.append(float(np.max(np.abs(got - want) / np.abs(want))))
    return max(finals), max(peaks)
