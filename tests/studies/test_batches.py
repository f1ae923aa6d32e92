"""The batch size of a sweep's tasks (studies.execution._Batches), from given per-point wall
and CPU times (no timing of this machine)."""

from __future__ import annotations

import math

import numpy as np

from posforce.studies.execution import (
    BATCH_S,
    CPU_KEY,
    MAX_AUTO_BATCH,
    TASK_DRIVER_CPU_S,
    TASK_DRIVER_SHARE,
    _Batches,
    batch_size_for,
)


def _rows(wall: float, cpu: float, n: int = 4) -> list[dict]:
    return [{"wall_s": wall, CPU_KEY: cpu} for _ in range(n)]


def _driver_share(size: int, cpu: float) -> float:
    return TASK_DRIVER_CPU_S / (size * cpu)


def test_on_a_loaded_machine_tasks_are_sized_from_the_points_cpu_time():
    """280 ms of wall time a point but 35 ms of CPU (the 10 000-point run under load):
    not one-point tasks (what the wall time alone gave) but enough points that a task's
    driver cost is at most TASK_DRIVER_SHARE of their CPU time."""
    batches = _Batches(np.arange(10_000), 0, 2)
    assert [len(batches.take()), len(batches.take())] == [1, 1]  # the probes
    batches.timed(_rows(0.280, 0.035))
    assert BATCH_S / 0.280 < 4 < batches.size
    assert _driver_share(batches.size, 0.035) <= TASK_DRIVER_SHARE
    assert _driver_share(batches.size - 1, 0.035) > TASK_DRIVER_SHARE  # no larger than that
    assert len(batches.take()) == batches.size


def test_on_a_quiet_machine_a_task_lasts_about_a_second_of_wall_time():
    size = batch_size_for(0.010, 0.010)
    assert size == round(BATCH_S / 0.010)
    assert _driver_share(size, 0.010) <= TASK_DRIVER_SHARE


def test_the_cap_the_median_and_rows_without_times():
    assert batch_size_for(1e-7, 1e-7) == MAX_AUTO_BATCH
    assert batch_size_for(100.0, 100.0) == 1  # a point of minutes: one a task
    batches = _Batches(np.arange(1000), 0, 2)
    # a failed row made by the driver has no times; one slow outlier does not count
    batches.timed([{"wall_s": math.nan}, {"status": "failed"}])
    assert batches.size == 1
    batches.timed(_rows(0.05, 0.05, 3) + _rows(5.0, 5.0, 1))
    assert batches.size == batch_size_for(0.05, 0.05)


def test_the_sweep_file_s_batch_size_is_kept_whatever_the_times():
    batches = _Batches(np.arange(100), 7, 2)
    batches.timed(_rows(0.280, 0.001))
    assert [len(batches.take()) for _ in range(3)] == [7, 7, 7]


def test_the_size_stops_following_the_times_after_the_first_points():
    batches = _Batches(np.arange(100_000), 0, 2)
    for _ in range(_Batches.timed_points // 4):
        batches.timed(_rows(0.02, 0.02))
    size = batches.size
    batches.timed(_rows(2.0, 2.0, 200))
    assert batches.size == size
