"""Flight metrics of docs/design.md section 6 (paper Table II style).

They are computed one way everywhere: by ``fts-sim`` on its log and by ``fts-analyze`` on a bag.

- steady-state error per axis: mean |gamma - gamma_d| over the last 3 s (m);
- rise time per axis: from 10% to 90% of the commanded step (s);
- maximum and RMS swing per axis (deg), and the time after which the swing stays below 1 deg;
- observer convergence after each damage event: time until the estimate error stays below 10% of
  the jump in the true lumped disturbance (force as a vector norm, torques per axis), until the
  next event or the end of the run (sim only). The jump is the largest change of the true
  disturbance from its value just before the event, within that window.
- a crash into the floor (every world has one, docs/world.md): its instant (s) and the
  vehicle's impact speed, |gamma'| and the downward -z', as it met the floor (m/s); null
  without a crash.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ['FlightSeries', 'DamageMark', 'Crash', 'compute_metrics', 'METRIC_KEYS',
           'STEADY_WINDOW_S', 'SWING_SETTLE_DEG', 'CONVERGENCE_FRACTION']

STEADY_WINDOW_S = 3.0
SWING_SETTLE_DEG = 1.0
CONVERGENCE_FRACTION = 0.1

#: The keys of one metrics record, in order (the ``--json`` contract).
METRIC_KEYS = ('scenario', 'controller', 'duration_s', 'wall_time_s', 'realtime_factor',
               'steady_state_error_m', 'rise_time_s', 'max_swing_deg', 'rms_swing_deg',
               'swing_settle_s', 'final_position_m', 'min_altitude_m', 'crashed',
               'crash_time_s', 'impact_speed_m_s', 'impact_vertical_speed_m_s',
               'max_motor_speed_rad_s', 'observer_convergence_s')


@dataclass(frozen=True)
class DamageMark:
    """A blade-damage event: at ``time_s`` rotor ``rotor`` (1..4) was cut by ``fraction``."""

    time_s: float
    rotor: int
    fraction: float


@dataclass(frozen=True)
class Crash:
    """The vehicle crashed into the floor at ``time_s`` [s, the series' clock].

    ``speed_m_s`` |gamma'| and ``vertical_speed_m_s`` -z' (positive downwards) [m/s]: its
    velocity as it met the floor, before the floor stopped it.
    """

    time_s: float
    speed_m_s: float
    vertical_speed_m_s: float

    @staticmethod
    def at(t_ns: int, vx: float, vy: float, vz: float) -> 'Crash':
        """The crash at ``t_ns`` [ns] with the velocity gamma' = (vx, vy, vz) [m/s], world ENU."""
        return Crash(int(t_ns) / 1e9, math.sqrt(vx * vx + vy * vy + vz * vz), -float(vz))

    def values(self) -> dict[str, float]:
        """``crash_time_s``, ``impact_speed_m_s``, ``impact_vertical_speed_m_s``."""
        return {'crash_time_s': self.time_s, 'impact_speed_m_s': self.speed_m_s,
                'impact_vertical_speed_m_s': self.vertical_speed_m_s}


@dataclass
class FlightSeries:
    """The time series the metrics need, sampled together.

    Attributes:
        t_s: (N,) sample times [s].
        position_m: (N, 3) multirotor position, world [m].
        goal_m: (N, 3) goal gamma_d, world [m].
        swing_rad: (N, 2) (theta_x, theta_y) [rad].
        motor_speeds_rad_s: (N, 4) or None.
        force_hat_n, force_true_n: (N, 3) estimated and true lumped force (world, N), or None.
        torque_hat_nm, torque_true_nm: (N, 3) estimated and true torque (body, N m), or None.
        damage: the damage events.
        crash: the crash into the floor that ended the run, or None.
    """

    t_s: np.ndarray
    position_m: np.ndarray
    goal_m: np.ndarray
    swing_rad: np.ndarray
    motor_speeds_rad_s: np.ndarray | None = None
    force_hat_n: np.ndarray | None = None
    force_true_n: np.ndarray | None = None
    torque_hat_nm: np.ndarray | None = None
    torque_true_nm: np.ndarray | None = None
    damage: list[DamageMark] = field(default_factory=list)
    crash: Crash | None = None


def _num(value: float) -> float | None:
    return float(value) if value is not None and math.isfinite(value) else None


def _rise_time(t: np.ndarray, x: np.ndarray, start: float, goal: float) -> float | None:
    step = goal - start
    if abs(step) < 1e-6:
        return None
    progress = (x - start) / step
    above10 = np.nonzero(progress >= 0.1)[0]
    above90 = np.nonzero(progress >= 0.9)[0]
    if above10.size == 0 or above90.size == 0:
        return None
    return float(t[above90[0]] - t[above10[0]])


def _settle_index(ok: np.ndarray) -> int | None:
    """First index from which ``ok`` holds to the end, or None."""
    if ok.size == 0 or not ok[-1]:
        return None
    bad = np.nonzero(~ok)[0]
    return 0 if bad.size == 0 else int(bad[-1]) + 1


def _convergence(t: np.ndarray, err: np.ndarray, jump: float, i0: int, i1: int) -> float | None:
    if not jump > 1e-9:
        return None
    idx = _settle_index(err[i0:i1] < CONVERGENCE_FRACTION * jump)
    return None if idx is None else float(t[i0 + idx] - t[i0])


def observer_convergence(series: FlightSeries) -> list[dict[str, Any]]:
    """Convergence times, one entry per damage event.

    Keys ``time_s``, ``rotor``, ``fraction``, ``thrust_s`` and ``torque_s`` [3]; None where the
    estimate never settles or nothing jumped.
    """
    out: list[dict[str, Any]] = []
    if series.force_hat_n is None or series.force_true_n is None or \
            series.torque_hat_nm is None or series.torque_true_nm is None:
        return out
    t = series.t_s
    marks = sorted(series.damage, key=lambda d: d.time_s)
    for k, mark in enumerate(marks):
        i0 = int(np.searchsorted(t, mark.time_s - 1e-9))
        if i0 >= t.size:
            continue
        # the window ends at the next later event (several rotors may be cut at one instant)
        t_end = next((m.time_s for m in marks[k + 1:] if m.time_s > mark.time_s), math.inf)
        i1 = int(np.searchsorted(t, t_end - 1e-9)) if math.isfinite(t_end) else t.size
        before_f = series.force_true_n[i0 - 1] if i0 > 0 else np.zeros(3)
        before_t = series.torque_true_nm[i0 - 1] if i0 > 0 else np.zeros(3)
        # the jump: the largest change of the true disturbance from its value before the event
        # (it keeps growing after the cut while the controller spins the damaged rotor up)
        jump_f = float(np.max(np.linalg.norm(series.force_true_n[i0:i1] - before_f, axis=1)))
        err_f = np.linalg.norm(series.force_hat_n - series.force_true_n, axis=1)
        torque_s = []
        for axis in range(3):
            jump_t = float(np.max(np.abs(series.torque_true_nm[i0:i1, axis] - before_t[axis])))
            err_t = np.abs(series.torque_hat_nm[:, axis] - series.torque_true_nm[:, axis])
            torque_s.append(_convergence(t, err_t, jump_t, i0, i1))
        out.append({'time_s': float(mark.time_s), 'rotor': int(mark.rotor),
                    'fraction': float(mark.fraction),
                    'thrust_s': _convergence(t, err_f, jump_f, i0, i1), 'torque_s': torque_s})
    return out


def compute_metrics(series: FlightSeries, *, scenario: str, controller: str,
                    wall_time_s: float | None = None) -> dict[str, Any]:
    """The metrics record of one run, keyed by :data:`METRIC_KEYS` (None where undefined)."""
    t = np.asarray(series.t_s, dtype=float)
    if t.size < 2:
        raise ValueError('need at least two samples to compute metrics')
    pos = np.asarray(series.position_m, dtype=float)
    goal = np.asarray(series.goal_m, dtype=float)
    swing_deg = np.degrees(np.asarray(series.swing_rad, dtype=float))
    duration = float(t[-1] - t[0])
    last = t >= t[-1] - STEADY_WINDOW_S
    sse = np.mean(np.abs(pos[last] - goal[last]), axis=0)
    rise = [_rise_time(t, pos[:, i], float(pos[0, i]), float(goal[0, i])) for i in range(3)]
    settle_idx = _settle_index(np.max(np.abs(swing_deg), axis=1) < SWING_SETTLE_DEG)
    speeds = series.motor_speeds_rad_s
    crash = series.crash
    record: dict[str, Any] = {
        'scenario': scenario,
        'controller': controller,
        'duration_s': duration,
        'wall_time_s': _num(wall_time_s) if wall_time_s is not None else None,
        'realtime_factor': _num(duration / wall_time_s) if wall_time_s else None,
        'steady_state_error_m': [float(v) for v in sse],
        'rise_time_s': rise,
        'max_swing_deg': [float(v) for v in np.max(np.abs(swing_deg), axis=0)],
        'rms_swing_deg': [float(v) for v in np.sqrt(np.mean(swing_deg ** 2, axis=0))],
        'swing_settle_s': None if settle_idx is None else float(t[settle_idx] - t[0]),
        'final_position_m': [float(v) for v in pos[-1]],
        'min_altitude_m': float(np.min(pos[:, 2])),
        'crashed': crash is not None,
        **(dict.fromkeys(('crash_time_s', 'impact_speed_m_s', 'impact_vertical_speed_m_s'))
           if crash is None else crash.values()),
        'max_motor_speed_rad_s': None if speeds is None or len(speeds) == 0
        else float(np.max(speeds)),
        'observer_convergence_s': observer_convergence(series),
    }
    return record
