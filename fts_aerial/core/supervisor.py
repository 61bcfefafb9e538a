"""The controller's supervision, between the estimator and the control law.

What the controller does with the states, goals and IMU samples it is given.

The live controller node and the offline runner drive the same :class:`Supervisor`, so the
offline simulator flies the same take-over, hold, decimation, resync and failsafe through the
same mocap dropouts. Times: ``t_s`` arguments are the caller's monotonic clock [s] (the node's
``time.monotonic()``, the runner's simulation time); stamps are int nanoseconds of the state's
capture.

- Take-over: the first state once something applies the commands (``consumers``) and, with
  ``goal_wait_s`` > 0, once a goal is there or that time has passed since the first state.
  Taking over resets the observer; until a valid goal arrives the vehicle holds the position
  where the controller took over.
- Goals with a non-finite coordinate, in another frame or outside the geofence box are refused
  with the reason.
- Decimation: a state less than half a control period after the last one used is skipped.
- Resync: a state after a gap longer than ``stale_timeout_s`` (or after the failsafe) restarts
  the observer's integrators and keeps the disturbance estimates (the damage did not go away).
- Failsafe (:meth:`Supervisor.on_tick`): no state for ``stale_timeout_s`` -> at most once per
  control period a level attitude at the current yaw (IMU orientation) with the last hover
  thrust (M+m)(g - a_dis_hat_z) reduced by ``descent_fraction``; without an IMU orientation
  younger than ``imu_timeout_s``, nothing (the vehicle's own failsafe takes over).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Callable, Sequence

import numpy as np

from fts_aerial.core import vec3
from fts_aerial.core.controllers import (ControlStep, GeometricController,
                                         hover_thrust_estimate, level_hold)
from fts_aerial.core.params import ParamsError, Fields
from fts_aerial.core.plant import StateFloats
from fts_aerial.core.so3 import quat_to_rot
from fts_aerial.core.timing import NS
from fts_aerial.core.vec3 import Vec3

__all__ = ['Mode', 'SupervisorParams', 'Supervisor', 'supervisor_params_from_fields']

WORLD_FRAME = 'world'


class Mode(StrEnum):
    """What the controller is doing."""

    WAITING = 'waiting for state'
    HOLD = 'holding the take-over position (no valid goal)'
    GOAL = 'flying to the goal'
    FAILSAFE = 'state stale: level attitude, descending'
    SILENT = 'state and IMU stale: not commanding'


@dataclass(frozen=True)
class SupervisorParams:
    """Supervision settings (``controller.yaml``; units in the names)."""

    fence_min_m: tuple[float, float, float]
    fence_max_m: tuple[float, float, float]
    stale_timeout_s: float
    swing_timeout_s: float
    descent_fraction: float
    imu_timeout_s: float
    goal_wait_s: float = 0.0


def supervisor_params_from_fields(f: Fields) -> SupervisorParams:
    """The supervision keys of the controller's parameters (strict, named in errors).

    Required: ``geofence.min_m``/``max_m``, ``stale_timeout_s``, ``swing_timeout_s``,
    ``failsafe.descent_fraction``, ``failsafe.imu_timeout_s``; ``goal_wait_s`` defaults to 0.
    """
    fence = f.sub('geofence')
    lo, hi = fence.vector('min_m', 3), fence.vector('max_m', 3)
    if not all(a < b for a, b in zip(lo, hi)):
        raise ParamsError(f.source, fence.key('min_m'), f'must lie below geofence.max_m '
                          f'componentwise, got {list(lo)} and {list(hi)}')
    fence.finish()
    fs = f.sub('failsafe')
    params = SupervisorParams(
        fence_min_m=tuple(lo), fence_max_m=tuple(hi),  # type: ignore[arg-type]
        stale_timeout_s=f.number('stale_timeout_s', minimum=0.005, maximum=2.0),
        swing_timeout_s=f.number('swing_timeout_s', minimum=0.0, maximum=5.0),
        descent_fraction=fs.number('descent_fraction', minimum=0.0, maximum=0.5),
        imu_timeout_s=fs.number('imu_timeout_s', minimum=0.001, maximum=2.0),
        goal_wait_s=f.number('goal_wait_s', minimum=0.0, maximum=60.0)
        if f.has('goal_wait_s') else 0.0)
    fs.finish()
    return params


def _no_event(level: str, text: str) -> None:
    pass


class Supervisor:
    """Take-over, goals, decimation, resync and the stale-state failsafe around a controller.

    ``on_event(level, text)`` is told of every change worth a log line (level ``info``,
    ``warning`` or ``error``).
    """

    def __init__(self, controller: GeometricController, params: SupervisorParams, *,
                 on_event: Callable[[str, str], None] = _no_event) -> None:
        self.core = controller
        self.params = params
        self.period_ns = int(round(NS / controller.gains.rate_hz))
        self._event = on_event
        self.mode = Mode.WAITING
        self.goal: Vec3 | None = None
        self.hold_position: Vec3 | None = None
        self.goals_accepted = 0
        self.goals_rejected = 0
        self.states_skipped = 0
        self.swing_missing = 0
        self.non_finite_outputs = 0
        self.failsafe_commands = 0
        self.last_out: ControlStep | None = None
        self._swing: tuple[int, tuple[float, float], tuple[float, float]] | None = None
        self._imu: tuple[float, Vec3, tuple[float, float, float, float] | None] | None = None
        self._first_state_t: float | None = None
        self._last_stamp: int | None = None
        self._last_state_t = 0.0
        self._last_failsafe_t = -math.inf
        self._no_consumer_told = False

    # inputs -----------------------------------------------------------------------------------
    def set_goal(self, goal_m: Sequence[float], frame: str = WORLD_FRAME) -> str | None:
        """Take a goal gamma_d (world, m): None if accepted, else why it was refused."""
        goal = [float(v) for v in goal_m]
        p = self.params
        why = None
        if len(goal) != 3 or not all(math.isfinite(v) for v in goal):
            why = 'non-finite coordinate'
        elif frame not in ('', WORLD_FRAME):
            why = f'frame {frame!r} is not {WORLD_FRAME!r}'
        elif any(v < lo or v > hi for v, lo, hi in zip(goal, p.fence_min_m, p.fence_max_m)):
            why = f'outside the geofence {list(p.fence_min_m)} .. {list(p.fence_max_m)}'
        if why is not None:
            self.goals_rejected += 1
            self._event('warning', f'goal {goal} rejected: {why}')
            return why
        self.goal = vec3.vec(goal)
        self.goals_accepted += 1
        self._event('info', f'goal {goal} accepted')
        return None

    def on_swing(self, stamp_ns: int, swing: Sequence[float], swing_rate: Sequence[float]
                 ) -> None:
        """The newest measured swing (theta_x, theta_y) [rad] and rates [rad/s]."""
        self._swing = (stamp_ns, (float(swing[0]), float(swing[1])),
                       (float(swing_rate[0]), float(swing_rate[1])))

    def on_imu(self, t_s: float, angular_velocity: Sequence[float],
               quaternion_wxyz: Sequence[float] | None) -> None:
        """The flight controller's body rate [rad/s] and attitude, taken at ``t_s``.

        Non-finite samples are ignored.
        """
        omega = vec3.vec(angular_velocity)
        quat = None if quaternion_wxyz is None else tuple(float(v) for v in quaternion_wxyz)
        if vec3.all_finite(omega) and (quat is None or all(math.isfinite(v) for v in quat)):
            self._imu = (t_s, omega, quat)  # type: ignore[assignment]

    # the control path -----------------------------------------------------------------------
    def on_state(self, t_s: float, stamp_ns: int, state: StateFloats, *,
                 consumers: bool = True, offboard: bool = True) -> ControlStep | None:
        """One estimated state taken at ``t_s``: the command to send, or None.

        ``consumers``: something applies the commands (else the observer would wind up on
        commands nobody applies, and nothing is computed); ``offboard``: the commands reach
        the rotors (else the observer is held reset).
        """
        if self._first_state_t is None:
            self._first_state_t = t_s
        if self.goal is None and t_s - self._first_state_t < self.params.goal_wait_s:
            return None  # not taken over yet: waiting for a goal
        if not consumers:
            if not self._no_consumer_told:
                self._event('warning', 'nothing that applies /fts/cmd has subscribed yet: not '
                            'controlling')
                self._no_consumer_told = True
            self._last_stamp = None
            return None
        if self._last_stamp is not None and stamp_ns - self._last_stamp < self.period_ns // 2:
            self.states_skipped += 1  # faster than the control rate: decimate
            return None
        swing, swing_rate = (0.0, 0.0), (0.0, 0.0)
        if self._swing is not None and \
                abs(stamp_ns - self._swing[0]) <= self.params.swing_timeout_s * NS:
            swing, swing_rate = self._swing[1], self._swing[2]
        else:
            self.swing_missing += 1
        stale = self.mode in (Mode.FAILSAFE, Mode.SILENT)
        if self._last_stamp is None:
            self.core.reset()  # taking over
            dt = self.period_ns * 1e-9
        elif stamp_ns - self._last_stamp > self.params.stale_timeout_s * NS or stale:
            if stale:
                self._event('info', 'state is back: control resumes (disturbance estimates '
                            'kept)')
            self.core.resync()  # the blade damage did not go away with the gap
            dt = self.period_ns * 1e-9
        else:
            dt = (stamp_ns - self._last_stamp) * 1e-9
        self._last_stamp = stamp_ns
        self._last_state_t = t_s
        if self.hold_position is None:
            self.hold_position = state.position
        goal = self.goal if self.goal is not None else self.hold_position
        self.mode = Mode.GOAL if self.goal is not None else Mode.HOLD
        if not offboard:
            self.core.reset()  # the commands do not reach the rotors yet
        out = self.core.step(state.position, state.velocity, state.rotation,
                             state.angular_velocity, swing, swing_rate, goal, dt)
        if not out.is_finite():
            self.non_finite_outputs += 1
            self._event('error', 'controller produced a non-finite command: not sent; observer '
                        'restarted')
            self.core.reset()
            return None
        self.last_out = out
        return out

    @property
    def last_state_stamp_ns(self) -> int | None:
        """Stamp of the last state used, None before take-over or after a consumer loss."""
        return self._last_stamp

    def last_dt_s(self, stamp_ns: int) -> float | None:
        """Time from the previous state used to ``stamp_ns`` [s] (None if there was none)."""
        return None if self._last_stamp is None else (stamp_ns - self._last_stamp) * 1e-9

    # safety ---------------------------------------------------------------------------------
    def on_tick(self, t_s: float) -> ControlStep | None:
        """Called while states may be stale: the failsafe command due at ``t_s``, or None."""
        if self._last_stamp is None:
            return None
        p = self.params
        if t_s - self._last_state_t <= p.stale_timeout_s:
            return None
        if t_s - self._last_failsafe_t < self.period_ns * 1e-9 * 0.95:
            return None  # once per control period
        self._last_failsafe_t = t_s
        imu = self._imu
        if imu is None or imu[2] is None or t_s - imu[0] > p.imu_timeout_s:
            if self.mode is not Mode.SILENT:
                self._event('error', 'state and IMU orientation stale: no command sent')
            self.mode = Mode.SILENT
            return None
        if self.mode is not Mode.FAILSAFE:
            self._event('error', f'no state for {1e3 * (t_s - self._last_state_t):.0f} ms: '
                        'failsafe (level attitude, descending)')
        self.mode = Mode.FAILSAFE
        last = self.last_out
        force_hat = vec3.ZERO if last is None else last.force_disturbance_hat_n
        tau_hat = vec3.ZERO if last is None else last.torque_disturbance_hat_nm
        core = self.core
        hover = hover_thrust_estimate(core.vehicle, np.array(force_hat))
        thrust, torque, r_d = level_hold(core.vehicle, core.gains, quat_to_rot(imu[2]),
                                         np.array(imu[1]), hover * (1.0 - p.descent_fraction),
                                         np.array(tau_hat))
        position = self.hold_position if last is None else last.virtual_goal_m
        out = ControlStep(thrust_n=thrust, torque_nm=vec3.vec(torque),
                          rotation_desired=vec3.mat(r_d), angular_velocity_desired=vec3.ZERO,
                          virtual_goal_m=vec3.vec(position if position is not None
                                                  else vec3.ZERO),
                          force_disturbance_hat_n=force_hat, torque_disturbance_hat_nm=tau_hat,
                          f_gamma_n=vec3.ZERO)
        if not out.is_finite():
            return None
        self.failsafe_commands += 1
        return out

    def level(self) -> int:
        """Diagnostic level of the mode (0 ok, 1 warn, 2 error)."""
        return {Mode.WAITING: 1, Mode.HOLD: 0, Mode.GOAL: 0, Mode.FAILSAFE: 2,
                Mode.SILENT: 2}[self.mode]


@dataclass(frozen=True)
class ControllerSettings:
    """Everything the controller node reads besides the vehicle and the gains.

    ``supervisor`` is what the offline runner flies too; the rest is the node's: which
    subscribers of /fts/cmd only watch (``cmd_monitors``, fully qualified node names), whether
    the observer waits for /fts/vehicle/offboard_active, and the release phase (percentile of
    recent readiness, 0 = publish at once; longest hold [s]).
    """

    controller_type: str
    supervisor: SupervisorParams
    cmd_monitors: tuple[str, ...]
    require_offboard_active: bool
    release_percentile: float
    release_max_hold_s: float


#: the documented defaults of the controller node's knobs (everything else is required)
CONTROLLER_KNOB_DEFAULTS = {
    'controller_type': 'proposed',
    'cmd_monitors': ['/fts/recorder_data', '/rosbag2_recorder', '/foxglove_bridge'],
    'require_offboard_active': False,
    'cmd_release': {'percentile': 95.0, 'max_hold_s': 0.0015},
}


def controller_settings_from_mapping(mapping: dict, source: str, *,
                                     controllers: Sequence[str]) -> ControllerSettings:
    """The controller node's own keys (``vehicle``, ``gains`` and ``flight`` have their readers).

    Strict: unknown keys, wrong types and values out of range raise :class:`ParamsError`
    naming ``source`` and the key; the knobs of :data:`CONTROLLER_KNOB_DEFAULTS` may be left
    out.
    """
    values = {k: v for k, v in mapping.items() if k not in ('vehicle', 'gains', 'flight')}
    f = Fields(values, source, '')
    ctype = f.string('controller_type') if f.has('controller_type') else \
        CONTROLLER_KNOB_DEFAULTS['controller_type']
    if ctype not in controllers:
        raise ParamsError(source, 'controller_type',
                          f'must be one of {", ".join(controllers)}, got {ctype!r}')
    monitors = f.raw('cmd_monitors') if f.has('cmd_monitors') else \
        CONTROLLER_KNOB_DEFAULTS['cmd_monitors']
    if not isinstance(monitors, list) or not all(isinstance(m, str) for m in monitors):
        raise ParamsError(source, 'cmd_monitors', 'must be a list of node names')
    offboard = f.raw('require_offboard_active') if f.has('require_offboard_active') else False
    if not isinstance(offboard, bool):
        raise ParamsError(source, 'require_offboard_active', f'expected true or false, got '
                          f'{offboard!r}')
    percentile, hold = 95.0, 0.0015
    if f.has('cmd_release'):
        rel = f.sub('cmd_release')
        if rel.has('percentile'):
            percentile = rel.number('percentile', minimum=0.0, maximum=100.0)
        if rel.has('max_hold_s'):
            hold = rel.number('max_hold_s', minimum=0.0, maximum=0.005)
        rel.finish()
    settings = ControllerSettings(
        controller_type=ctype, supervisor=supervisor_params_from_fields(f),
        cmd_monitors=tuple(m for m in monitors if m), require_offboard_active=offboard,
        release_percentile=percentile, release_max_hold_s=hold)
    f.finish()
    return settings
