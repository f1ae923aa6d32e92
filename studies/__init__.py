"""Studies beyond one run: ``posforce sweep`` over gains, mismatch and initial states, on Dask.

:mod:`~posforce.studies.sweepfile` (the sweep file: axes, draws, points made from their
index),
:mod:`~posforce.studies.measures` (the metrics of a point),
:mod:`~posforce.studies.execution` (the points as batched Dask tasks),
:mod:`~posforce.studies.results` (the Parquet dataset ``results/``, appended as points
finish),
:mod:`~posforce.studies.plots` (the figures).  The shipped studies (package data):
``kf.toml``, ``adaptive_startup.toml``, ``mismatch.toml``, and issue 18's
``sample_period.toml``, ``torque_limits.toml``, ``unilateral.toml``, ``sensor_noise.toml``.
"""
