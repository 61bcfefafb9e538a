"""The compiled engine's task: a chunk of runs flown by the compiled kernel.

:func:`fly_chunk_compiled` is a drop-in for :func:`fts_aerial.campaign.rows.fly_chunk` (same
rows, same columns, same reduction by :func:`~fts_aerial.campaign.rows.columns_from_series`):
each run's scenario is packed into the kernel's flat arguments, flown compiled, and its
recorded rows become the :class:`~fts_aerial.analysis.series.RunSeries` the metrics read.
numba compiles the kernel once per machine and version of the sources (cached, see
:func:`~fts_aerial.campaign.kernel.cache_dir`; a minute or more of CPU without the cache);
:func:`warm_up` does it ahead of a campaign. Processes that start at once on a cold cache (the
workers of a Dask cluster on one machine, or several campaigns) compile it once: the first
takes the cache's lock and compiles, the others wait for it and load what it wrote.
"""

from __future__ import annotations

import fcntl
import time
from typing import Any, Sequence

import numpy as np

from fts_aerial.analysis.series import RunSeries, marks_on_grid
from fts_aerial.campaign.kernel import STATUS_CRASHED, STATUS_OK, air_filter, \
    compile_lock_path, fly_compiled, noise_filter
from fts_aerial.campaign.rows import NAN, METRIC_COLUMNS, columns_from_series, damage_marks, \
    row_of
from fts_aerial.core.closed_loop import LoopArgs, pack
from fts_aerial.core.metrics import Crash

__all__ = ['fly_chunk_compiled', 'fly_scenario_compiled', 'warm_up', 'CompiledFlight']


class CompiledFlight:
    """One run flown by the kernel: its rows (:data:`kernel.ROW_FIELDS`), status, frames lost.

    ``touchdown``: the loop's (instant [ns], velocity (3) [m/s]) of the vehicle's touchdown
    (:func:`~fts_aerial.core.world_loop.world_touchdown`).
    """

    def __init__(self, rows: np.ndarray, status: int, frames_lost: int, wall_s: float,
                 touchdown: tuple = (-1, 0.0, 0.0, 0.0)) -> None:
        self.rows = rows
        self.status = status
        self.frames_lost = frames_lost
        self.wall_s = wall_s
        self.touchdown = touchdown

    @property
    def crash(self) -> Crash | None:
        """The crash into the floor that ended the run (its instant and impact), or None."""
        if self.status != STATUS_CRASHED:
            return None
        return Crash.at(*self.touchdown)

    @property
    def diverged(self) -> bool:
        """Whether the run stopped early (left the box, crashed, or a non-finite state)."""
        return self.status != STATUS_OK

    def series(self, scenario: Any, controller: str) -> RunSeries:
        """The recorded rows as the series :func:`compute_metrics` reads (as the runner's log)."""
        r = self.rows
        return RunSeries(
            scenario=scenario.name, controller=controller,
            t_s=r[:, 0].astype(np.int64) * 1e-9, position_m=r[:, 1:4], goal_m=r[:, 4:7],
            swing_rad=r[:, 7:9], motor_speeds_rad_s=r[:, 9:13], force_hat_n=r[:, 13:16],
            force_true_n=r[:, 16:19], torque_hat_nm=r[:, 19:22], torque_true_nm=r[:, 22:25],
            damage=marks_on_grid(damage_marks(scenario)), wall_time_s=self.wall_s, start_ns=0,
            crash=self.crash)


def _pack(scenario: Any, controller: str) -> LoopArgs:
    """The kernel's arguments for ``scenario`` flown by ``controller`` (the runner's own)."""
    return pack(scenario, controller, air_filter=air_filter, noise_filter=noise_filter)


_KERNEL_READY = [False]  # this process has the kernel, compiled or loaded


def _ensure_kernel() -> None:
    """Compile (or load) the kernel in this process, one process of the machine at a time."""
    if _KERNEL_READY[0]:
        return
    from fts_aerial.core.scenario import load_scenario
    lock_path = compile_lock_path()
    lock = None if lock_path is None else open(lock_path, 'a')
    try:
        if lock is not None:
            fcntl.flock(lock, fcntl.LOCK_EX)  # another process compiling: wait, then load
        scenario = load_scenario('hover_blade_damage').with_duration(0.05)
        fly_compiled(*_pack(scenario, 'proposed'))  # the dispatcher compiles on its first call
        air_filter(np.zeros(20), np.zeros(5), np.zeros((1, 5)), np.zeros((1, 3)))
        noise_filter(np.zeros(2), np.zeros(4), np.zeros((1, 4)), np.zeros((1, 4)))
        _KERNEL_READY[0] = True
    finally:
        if lock is not None:
            lock.close()  # (and with it the lock)


def fly_scenario_compiled(scenario: Any, controller: str) -> CompiledFlight:
    """Fly ``scenario`` with ``controller`` (``proposed``, ``pd_ftdo``, ``ec``) compiled.

    To the end of its duration, or until it leaves its ``stop_box_m``.
    """
    _ensure_kernel()
    args = _pack(scenario, controller)
    wall0 = time.perf_counter()
    rows, status, lost, touchdown = fly_compiled(*args)
    return CompiledFlight(args.out[:rows], int(status), int(lost),
                          time.perf_counter() - wall0,
                          (int(touchdown[0]), *(float(v) for v in touchdown[1:])))


def fly_compiled_run(campaign: Any, run: Any) -> dict[str, Any]:
    """The row of one campaign run flown compiled (as :func:`rows.fly` gives it)."""
    wall0 = time.perf_counter()
    scenario = campaign.scenario(run)
    try:
        flight = fly_scenario_compiled(scenario, run.controller)
    except (ArithmeticError, ValueError):  # singular maths, as the scalar runner's rows say
        return row_of(campaign, run, dict.fromkeys(METRIC_COLUMNS, NAN), True,
                      time.perf_counter() - wall0)
    if flight.rows.shape[0] < 2:
        columns, diverged = dict.fromkeys(METRIC_COLUMNS, NAN), True
    else:
        columns, diverged = columns_from_series(
            campaign, scenario, run.controller, flight.series(scenario, run.controller),
            flight.diverged)
    return row_of(campaign, run, columns, diverged, time.perf_counter() - wall0)


def fly_chunk_compiled(campaign: Any, runs: Sequence[Any]) -> list[dict[str, Any]]:
    """The rows of ``runs``, in order (one engine task), flown compiled."""
    return [fly_compiled_run(campaign, run) for run in runs]


def warm_up() -> float:
    """Compile (or load from the cache) the kernel; returns the time it took [s]."""
    wall0 = time.perf_counter()
    _ensure_kernel()
    return time.perf_counter() - wall0
