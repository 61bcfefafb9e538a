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
import math
import time
from typing import Any, Sequence

import numpy as np

from fts_aerial.analysis.series import RunSeries, marks_on_grid
from fts_aerial.campaign.kernel import STATUS_OK, air_filter, compile_lock_path, fly_compiled
from fts_aerial.campaign.rows import NAN, METRIC_COLUMNS, columns_from_series, damage_marks, \
    row_of
from fts_aerial.core import vec3
from fts_aerial.core.autopilot import AutopilotGains
from fts_aerial.core.controllers import make_controller
from fts_aerial.core.damage import mixer_matrix, blade_damage_coefficients
from fts_aerial.core.estimator import estimator_settings
from fts_aerial.core.plant import ground_constants, plant_constants
from fts_aerial.core.supervisor import supervisor_settings
from fts_aerial.core.timing import NS
from fts_aerial.core.world import ImuSimulator, MocapSimulator

__all__ = ['fly_chunk_compiled', 'fly_scenario_compiled', 'warm_up', 'CompiledFlight']


class CompiledFlight:
    """One run flown by the kernel: its rows (:data:`kernel.ROW_FIELDS`), status, frames lost."""

    def __init__(self, rows: np.ndarray, status: int, frames_lost: int, wall_s: float) -> None:
        self.rows = rows
        self.status = status
        self.frames_lost = frames_lost
        self.wall_s = wall_s

    @property
    def diverged(self) -> bool:
        """Whether the run stopped early (left the box or a non-finite state)."""
        return self.status != STATUS_OK

    def series(self, scenario: Any, controller: str) -> RunSeries:
        """The recorded rows as the series :func:`compute_metrics` reads (as the runner's log)."""
        r = self.rows
        return RunSeries(
            scenario=scenario.name, controller=controller,
            t_s=r[:, 0].astype(np.int64) * 1e-9, position_m=r[:, 1:4], goal_m=r[:, 4:7],
            swing_rad=r[:, 7:9], motor_speeds_rad_s=r[:, 9:13], force_hat_n=r[:, 13:16],
            force_true_n=r[:, 16:19], torque_hat_nm=r[:, 19:22], torque_true_nm=r[:, 22:25],
            damage=marks_on_grid(damage_marks(scenario)), wall_time_s=self.wall_s, start_ns=0)


def _pack(scenario: Any, controller: str) -> tuple:
    """The kernel's arguments for ``scenario`` flown by ``controller``."""
    veh, gains = scenario.vehicle, scenario.gains
    ctrl = make_controller(controller, veh, gains)  # validates the name; its settings
    sup, est, mc = scenario.supervisor, scenario.estimator, scenario.mocap
    if sup is None:
        raise ValueError(f'scenario {scenario.name!r} has no supervision settings')
    if scenario.sortie is not None:
        raise NotImplementedError(f'scenario {scenario.name!r} flies a sortie: the compiled '
                                  'kernel has no flight phases (fly it with --scalar)')
    rate_ns = int(round(NS / gains.rate_hz))
    truth = scenario.plant_vehicle
    world = scenario.world.dynamics(veh)
    y0, w0 = world.plant.hybrid_state
    fx = world.pack
    est_f = np.array([*estimator_settings(est), est.cable_length_m])
    # the actual mixer rows after each damage event, as Mixer.set_damage builds them; first,
    # at t = 0, the rotors as they are (a vehicle spread's)
    events = sorted(scenario.damage, key=lambda e: e.time_s)
    zeta_f, zeta_tau = np.ones(4), np.ones(4)
    damage_ns = np.array([0] + [e.time_ns for e in events], dtype=np.int64)
    damage_rows = np.zeros((len(events) + 1, 16))
    damage_rows[0] = np.array(scenario.world.mixer(veh).actual_rows)
    for i, e in enumerate(events):
        zeta_f[e.rotor - 1], zeta_tau[e.rotor - 1] = blade_damage_coefficients(e.fraction)
        damage_rows[i + 1] = mixer_matrix(truth, zeta_f, zeta_tau, scenario.com_offset_m).ravel()
    duration_ns = int(round(scenario.duration_s * NS))
    frames = duration_ns // mc.period_ns + 2
    sim = MocapSimulator(mc)
    normals, uniforms = sim.frame_draws(frames)
    windows = [sim.dropouts_ns, sim.occlusions_ns]
    mocap_f = np.array([mc.dropout_probability, mc.orientation_noise_std_rad,
                        mc.position_noise_std_m])
    imu = ImuSimulator(scenario.imu, mc.seed, mc.rate_hz)
    loop = scenario.attitude_loop
    ap_std = 0.0 if scenario.imu is None or loop is None else \
        scenario.imu.gyro_noise_density / math.sqrt(loop.period_ns * 1e-9)
    imu_f = np.array([0.0 if scenario.imu is None else 1.0, imu.white_std, imu.walk_std,
                      *imu.bias, ap_std])
    imu_rows = imu.draws(frames) if scenario.imu is not None else np.zeros((1, 9))
    imu_ap_rows = imu.autopilot_draws(duration_ns // loop.period_ns + 2) \
        if scenario.imu is not None and loop is not None else np.zeros((1, 3))
    ap = AutopilotGains()
    ap_f = np.zeros(8) if loop is None else np.array([
        1.0, loop.period_ns, loop.tilt_max_rad, loop.thrust_model, loop.hover_throttle,
        veh.max_thrust_n, ap.rate_max_rad_s, ap.integral_max])
    ap_v = np.array([ap.k_att, ap.k_rate_p, ap.k_rate_i, ap.k_rate_d], dtype=float)
    rows = 2 * duration_ns // rate_ns + 16
    out = np.zeros((rows, 26))
    box = float('inf') if scenario.stop_box_m is None else float(scenario.stop_box_m)
    air = fx.air.cover(duration_ns / NS + 1.0, air_filter) if fx.air.wind is not None else \
        np.zeros((2, 3))
    return (plant_constants(truth), ground_constants(scenario.ground), fx.ec, air, fx.imbalance,
            fx.battery, y0, w0, world.e, duration_ns, box, ctrl.settings,
            supervisor_settings(sup, rate_ns), vec3.vec(scenario.goal_m),
            est_f, damage_ns, damage_rows, mc.period_ns, mc.latency_ns, mocap_f, normals,
            uniforms, windows[0], windows[1], imu_f, imu_rows, imu_ap_rows, ap_f, ap_v,
            np.array([scenario.link.command_latency_ns, 1.0 if scenario.link.float32 else 0.0]),
            out)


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
    rows, status, lost = fly_compiled(*args)
    return CompiledFlight(args[-1][:rows], int(status), int(lost),
                          time.perf_counter() - wall0)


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
