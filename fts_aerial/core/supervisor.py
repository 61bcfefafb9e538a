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
from typing import Callable, NamedTuple, Sequence

from fts_aerial.core import vec3
from fts_aerial.core.controllers import (ControllerMemory, ControlStep, GeometricController,
                                         GeometricSettings, controller_memory,
                                         controller_resync, controller_step, level_hold_step)
from fts_aerial.core.fence import FENCE_NON_FINITE, FENCE_OUTSIDE, fence_check
from fts_aerial.core.jit import jitable
from fts_aerial.core.params import ParamsError, Fields
from fts_aerial.core.plant import StateFloats
from fts_aerial.core.timing import NS
from fts_aerial.core.vec3 import Vec3

__all__ = ['Mode', 'SupervisorParams', 'Supervisor', 'supervisor_params_from_fields',
           'SupervisorMemory', 'SupervisorSettings', 'supervisor_settings', 'supervisor_memory',
           'supervisor_swing_step', 'supervisor_imu_step', 'supervisor_state_step',
           'supervisor_tick_step', 'state_events', 'tick_events']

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


#: :class:`Mode` as the step functions hold it
MODE_WAITING, MODE_HOLD, MODE_GOAL, MODE_FAILSAFE, MODE_SILENT = 0, 1, 2, 3, 4
_MODES = (Mode.WAITING, Mode.HOLD, Mode.GOAL, Mode.FAILSAFE, Mode.SILENT)
#: what :func:`supervisor_state_step` did with a state
STATE_SENT, STATE_WAITING_FOR_GOAL, STATE_NO_CONSUMER, STATE_DECIMATED, STATE_NON_FINITE = \
    0, 1, 2, 3, 4
#: what :func:`supervisor_tick_step` did
TICK_NOTHING, TICK_FAILSAFE, TICK_SILENT, TICK_NON_FINITE = 0, 1, 2, 3


class SupervisorMemory(NamedTuple):
    """What the supervision remembers, as plain data.

    Advanced by :func:`supervisor_swing_step`, :func:`supervisor_imu_step`,
    :func:`supervisor_state_step` and :func:`supervisor_tick_step` (the :class:`Supervisor` of
    the node and ``fts-sim``, and the campaign's compiled kernel). Stamps int ns of the
    state's capture; ``*_t_s`` the caller's clock [s]; ``has_*``: whether the value beside it
    was ever set. ``last_out`` is the last command sent (``has_last_out``).
    """

    swing_stamp_ns: int
    swing_rad: tuple[float, float]
    swing_rate_rad_s: tuple[float, float]
    has_swing: bool
    imu_t_s: float
    imu_omega_rad_s: Vec3
    imu_quat_wxyz: tuple[float, float, float, float]
    has_imu: bool  # with an orientation: the failsafe needs one
    first_state_t_s: float
    has_first_state: bool
    last_stamp_ns: int
    has_last_stamp: bool
    last_state_t_s: float
    last_failsafe_t_s: float
    mode: int
    hold_m: Vec3
    has_hold: bool
    last_out: ControlStep
    has_last_out: bool
    states_skipped: int
    swing_missing: int
    non_finite_outputs: int
    failsafe_commands: int


class SupervisorSettings(NamedTuple):
    """The supervision's constants.

    :class:`SupervisorParams`' timeouts [s], the descent fraction and goal wait [s], and the
    control period [ns].
    """

    stale_timeout_s: float
    swing_timeout_s: float
    descent_fraction: float
    imu_timeout_s: float
    goal_wait_s: float
    period_ns: int


def supervisor_settings(params: SupervisorParams, period_ns: int) -> SupervisorSettings:
    """``params`` with the control period ``period_ns`` [ns], as the step functions read them."""
    return SupervisorSettings(float(params.stale_timeout_s), float(params.swing_timeout_s),
                              float(params.descent_fraction), float(params.imu_timeout_s),
                              float(params.goal_wait_s), int(period_ns))


@jitable
def _no_command() -> ControlStep:
    z = (0.0, 0.0, 0.0)
    return ControlStep(0.0, z, vec3.IDENTITY, z, z, z, z, z)


@jitable
def supervisor_memory() -> SupervisorMemory:
    """Before the first state: waiting."""
    z = (0.0, 0.0, 0.0)
    return SupervisorMemory(0, (0.0, 0.0), (0.0, 0.0), False, 0.0, z, (1.0, 0.0, 0.0, 0.0),
                            False, 0.0, False, 0, False, 0.0, -math.inf, MODE_WAITING, z, False,
                            _no_command(), False, 0, 0, 0, 0)


@jitable
def _memory(m: SupervisorMemory, swing_stamp_ns: int, swing: tuple[float, float],
            swing_rate: tuple[float, float], has_swing: bool, imu_t_s: float, imu_omega: Vec3,
            imu_quat: tuple[float, float, float, float], has_imu: bool,
            first_state_t_s: float, has_first_state: bool, last_stamp_ns: int,
            has_last_stamp: bool, last_state_t_s: float, last_failsafe_t_s: float, mode: int,
            hold_m: Vec3, has_hold: bool, last_out: ControlStep, has_last_out: bool,
            states_skipped: int, swing_missing: int, non_finite_outputs: int,
            failsafe_commands: int) -> SupervisorMemory:
    return SupervisorMemory(swing_stamp_ns, swing, swing_rate, has_swing, imu_t_s, imu_omega,
                            imu_quat, has_imu, first_state_t_s, has_first_state, last_stamp_ns,
                            has_last_stamp, last_state_t_s, last_failsafe_t_s, mode, hold_m,
                            has_hold, last_out, has_last_out, states_skipped, swing_missing,
                            non_finite_outputs, failsafe_commands)


@jitable
def supervisor_swing_step(m: SupervisorMemory, stamp_ns: int, swing: tuple[float, float],
                          swing_rate: tuple[float, float]) -> SupervisorMemory:
    """The newest measured swing (theta_x, theta_y) [rad] and rates [rad/s]."""
    return _memory(m, stamp_ns, swing, swing_rate, True, m.imu_t_s, m.imu_omega_rad_s,
                   m.imu_quat_wxyz, m.has_imu, m.first_state_t_s, m.has_first_state,
                   m.last_stamp_ns, m.has_last_stamp, m.last_state_t_s, m.last_failsafe_t_s,
                   m.mode, m.hold_m, m.has_hold, m.last_out, m.has_last_out, m.states_skipped,
                   m.swing_missing, m.non_finite_outputs, m.failsafe_commands)


@jitable
def supervisor_imu_step(m: SupervisorMemory, t_s: float, omega: Vec3,
                        quat: tuple[float, float, float, float], has_quat: bool
                        ) -> SupervisorMemory:
    """The flight controller's body rate [rad/s] and attitude (if ``has_quat``) at ``t_s``.

    A non-finite sample is ignored; a rate without an orientation leaves the failsafe
    without one.
    """
    if not (math.isfinite(omega[0]) and math.isfinite(omega[1]) and math.isfinite(omega[2])):
        return m
    if has_quat and not (math.isfinite(quat[0]) and math.isfinite(quat[1])
                         and math.isfinite(quat[2]) and math.isfinite(quat[3])):
        return m
    return _memory(m, m.swing_stamp_ns, m.swing_rad, m.swing_rate_rad_s, m.has_swing, t_s,
                   omega, quat if has_quat else (1.0, 0.0, 0.0, 0.0), has_quat,
                   m.first_state_t_s, m.has_first_state, m.last_stamp_ns, m.has_last_stamp,
                   m.last_state_t_s, m.last_failsafe_t_s, m.mode, m.hold_m, m.has_hold,
                   m.last_out, m.has_last_out, m.states_skipped, m.swing_missing,
                   m.non_finite_outputs, m.failsafe_commands)


@jitable
def _finite_command(out: ControlStep) -> bool:
    """Whether every number of ``out`` that goes on the wire is finite."""
    ok = math.isfinite(out.thrust_n)
    for v in (out.torque_nm, out.angular_velocity_desired, out.virtual_goal_m,
              out.force_disturbance_hat_n, out.torque_disturbance_hat_nm):
        ok = ok and math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])
    for k in range(9):
        ok = ok and math.isfinite(out.rotation_desired[k])
    return ok


@jitable
def supervisor_state_step(m: SupervisorMemory, s: SupervisorSettings, cm: ControllerMemory,
                          cs: GeometricSettings, t_s: float, stamp_ns: int, state: StateFloats,
                          goal_m: Vec3, has_goal: bool, consumers: bool, offboard: bool
                          ) -> tuple[SupervisorMemory, ControllerMemory, int, ControlStep]:
    """One estimated state taken at ``t_s``: (memory, controller memory, what was done, command).

    The command is meaningful for STATE_SENT only. ``goal_m`` the valid goal gamma_d [m]
    (``has_goal``; else the take-over position is held); ``consumers``: something applies the
    commands (else the observer would wind up on commands nobody applies, and nothing is
    computed); ``offboard``: the commands reach the rotors (else the observer is held reset).
    """
    first_t, has_first = m.first_state_t_s, m.has_first_state
    if not has_first:
        first_t, has_first = t_s, True
    last_stamp, has_last = m.last_stamp_ns, m.has_last_stamp
    skipped, missing, non_finite = m.states_skipped, m.swing_missing, m.non_finite_outputs
    last_state_t, mode, hold, has_hold = m.last_state_t_s, m.mode, m.hold_m, m.has_hold
    last_out, has_last_out = m.last_out, m.has_last_out
    code = STATE_SENT
    out = last_out
    if not has_goal and t_s - first_t < s.goal_wait_s:
        code = STATE_WAITING_FOR_GOAL  # not taken over yet: waiting for a goal
    elif not consumers:
        code = STATE_NO_CONSUMER
        has_last = False
    elif has_last and stamp_ns - last_stamp < s.period_ns // 2:
        code = STATE_DECIMATED  # faster than the control rate
        skipped += 1
    else:
        swing, swing_rate = (0.0, 0.0), (0.0, 0.0)
        if m.has_swing and abs(stamp_ns - m.swing_stamp_ns) <= s.swing_timeout_s * 1e9:
            swing, swing_rate = m.swing_rad, m.swing_rate_rad_s
        else:
            missing += 1
        stale = mode == MODE_FAILSAFE or mode == MODE_SILENT
        if not has_last:
            cm = controller_memory()  # taking over
            dt = s.period_ns * 1e-9
        elif stamp_ns - last_stamp > s.stale_timeout_s * 1e9 or stale:
            cm = controller_resync(cm)  # the blade damage did not go away with the gap
            dt = s.period_ns * 1e-9
        else:
            dt = (stamp_ns - last_stamp) * 1e-9
        last_stamp, has_last, last_state_t = stamp_ns, True, t_s
        if not has_hold:
            hold, has_hold = state.position, True
        goal = goal_m if has_goal else hold
        mode = MODE_GOAL if has_goal else MODE_HOLD
        if not offboard:
            cm = controller_memory()  # the commands do not reach the rotors yet
        cm, out = controller_step(cm, cs, state.position, state.velocity, state.rotation,
                                  state.angular_velocity, swing, swing_rate, goal, dt)
        if not _finite_command(out):
            non_finite += 1
            cm = controller_memory()  # not sent; the observer restarts
            code = STATE_NON_FINITE
        else:
            last_out, has_last_out = out, True
    return _memory(m, m.swing_stamp_ns, m.swing_rad, m.swing_rate_rad_s, m.has_swing, m.imu_t_s,
                   m.imu_omega_rad_s, m.imu_quat_wxyz, m.has_imu, first_t, has_first,
                   last_stamp, has_last, last_state_t, m.last_failsafe_t_s, mode, hold,
                   has_hold, last_out, has_last_out, skipped, missing, non_finite,
                   m.failsafe_commands), cm, code, out


@jitable
def supervisor_tick_step(m: SupervisorMemory, s: SupervisorSettings, cs: GeometricSettings,
                         t_s: float) -> tuple[SupervisorMemory, int, ControlStep]:
    """While states may be stale: (memory, what was done, the failsafe command due at ``t_s``).

    No state for the stale timeout -> at most once per control period a level attitude at
    the IMU's yaw with the last hover thrust (M+m)(g - a_dis_hat_z) reduced by the descent
    fraction (TICK_FAILSAFE); without an IMU orientation younger than the IMU timeout,
    nothing (TICK_SILENT: the vehicle's own failsafe takes over).
    """
    nothing = _no_command()
    if not m.has_last_stamp or t_s - m.last_state_t_s <= s.stale_timeout_s or \
            t_s - m.last_failsafe_t_s < s.period_ns * 1e-9 * 0.95:
        return m, TICK_NOTHING, nothing
    mode, code, out, count = MODE_SILENT, TICK_SILENT, nothing, m.failsafe_commands
    if m.has_imu and t_s - m.imu_t_s <= s.imu_timeout_s:
        mode = MODE_FAILSAFE
        z = (0.0, 0.0, 0.0)
        force_hat = m.last_out.force_disturbance_hat_n if m.has_last_out else z
        tau_hat = m.last_out.torque_disturbance_hat_nm if m.has_last_out else z
        hover = cs.hover_n - force_hat[2]
        thrust, torque, r_d = level_hold_step(
            cs.inertia, cs.k_r, cs.k_omega, vec3.quat_to_rot(m.imu_quat_wxyz),
            m.imu_omega_rad_s, hover * (1.0 - s.descent_fraction), tau_hat, cs.mixer_inv,
            cs.mixer_rows, cs.sq_min, cs.sq_max)
        position = m.last_out.virtual_goal_m if m.has_last_out else m.hold_m
        out = ControlStep(thrust, torque, r_d, z, position, force_hat, tau_hat, z)
        if _finite_command(out):
            code, count = TICK_FAILSAFE, count + 1
        else:
            code, out = TICK_NON_FINITE, nothing
    return _memory(m, m.swing_stamp_ns, m.swing_rad, m.swing_rate_rad_s, m.has_swing, m.imu_t_s,
                   m.imu_omega_rad_s, m.imu_quat_wxyz, m.has_imu, m.first_state_t_s,
                   m.has_first_state, m.last_stamp_ns, m.has_last_stamp, m.last_state_t_s, t_s,
                   mode, m.hold_m, m.has_hold, m.last_out, m.has_last_out, m.states_skipped,
                   m.swing_missing, m.non_finite_outputs, count), code, out


def state_events(code: int, was_mode: int, resuming: bool) -> list[tuple[str, str]]:
    """The log lines (level, text) of :func:`supervisor_state_step`'s ``code``.

    ``was_mode`` the mode before the step, ``resuming`` whether a state had been used before.
    """
    out = []
    if code in (STATE_SENT, STATE_NON_FINITE) and resuming and \
            was_mode in (MODE_FAILSAFE, MODE_SILENT):
        out.append(('info', 'state is back: control resumes (disturbance estimates kept)'))
    if code == STATE_NON_FINITE:
        out.append(('error', 'controller produced a non-finite command: not sent; observer '
                    'restarted'))
    return out


def tick_events(code: int, was_mode: int, stale_for_s: float) -> list[tuple[str, str]]:
    """The log lines (level, text) of :func:`supervisor_tick_step`'s ``code``.

    ``was_mode`` the mode before the tick, ``stale_for_s`` the time since the last state [s].
    """
    out = []
    if code == TICK_SILENT and was_mode != MODE_SILENT:
        out.append(('error', 'state and IMU orientation stale: no command sent'))
    if code in (TICK_FAILSAFE, TICK_NON_FINITE) and was_mode != MODE_FAILSAFE:
        out.append(('error', f'no state for {1e3 * stale_for_s:.0f} ms: failsafe (level '
                    'attitude, descending)'))
    return out


def _no_event(level: str, text: str) -> None:
    pass


class Supervisor:
    """Take-over, goals, decimation, resync and the stale-state failsafe around a controller.

    ``on_event(level, text)`` is told of every change worth a log line (level ``info``,
    ``warning`` or ``error``). The memory is a :class:`SupervisorMemory` advanced by the step
    functions above; the goal (:meth:`set_goal`, or set directly) and the log lines are the
    class's own.
    """

    def __init__(self, controller: GeometricController, params: SupervisorParams, *,
                 on_event: Callable[[str, str], None] = _no_event) -> None:
        self.core = controller
        self.params = params
        self.period_ns = int(round(NS / controller.gains.rate_hz))
        self.settings = supervisor_settings(params, self.period_ns)
        self.memory = supervisor_memory()
        self._event = on_event
        self.goal: Vec3 | None = None
        self.goals_accepted = 0
        self.goals_rejected = 0
        self._no_consumer_told = False

    @property
    def mode(self) -> Mode:
        """What the controller is doing."""
        return _MODES[self.memory.mode]

    @property
    def hold_position(self) -> Vec3 | None:
        """Where the controller took over (world, m); None before."""
        return self.memory.hold_m if self.memory.has_hold else None

    @property
    def last_out(self) -> ControlStep | None:
        """The last command sent by :meth:`on_state`."""
        return self.memory.last_out if self.memory.has_last_out else None

    @property
    def states_skipped(self) -> int:
        """States decimated (faster than the control rate)."""
        return self.memory.states_skipped

    @property
    def swing_missing(self) -> int:
        """Control steps without a swing younger than the swing timeout."""
        return self.memory.swing_missing

    @property
    def non_finite_outputs(self) -> int:
        """Commands not sent for a non-finite number."""
        return self.memory.non_finite_outputs

    @property
    def failsafe_commands(self) -> int:
        """Failsafe commands sent."""
        return self.memory.failsafe_commands

    # inputs -----------------------------------------------------------------------------------
    def set_goal(self, goal_m: Sequence[float], frame: str = WORLD_FRAME) -> str | None:
        """Take a goal gamma_d (world, m): None if accepted, else why it was refused."""
        goal = [float(v) for v in goal_m]
        p = self.params
        why = None
        # the fence's one decision, as for the flight phases' setpoints (core.flight)
        fence = FENCE_NON_FINITE if len(goal) != 3 else \
            fence_check(vec3.vec(goal), p.fence_min_m, p.fence_max_m)
        if fence == FENCE_NON_FINITE:
            why = 'non-finite coordinate'
        elif frame not in ('', WORLD_FRAME):
            why = f'frame {frame!r} is not {WORLD_FRAME!r}'
        elif fence == FENCE_OUTSIDE:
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
        self.memory = supervisor_swing_step(self.memory, int(stamp_ns),
                                            (float(swing[0]), float(swing[1])),
                                            (float(swing_rate[0]), float(swing_rate[1])))

    def on_imu(self, t_s: float, angular_velocity: Sequence[float],
               quaternion_wxyz: Sequence[float] | None) -> None:
        """The flight controller's body rate [rad/s] and attitude, taken at ``t_s``.

        Non-finite samples are ignored.
        """
        quat = (1.0, 0.0, 0.0, 0.0) if quaternion_wxyz is None else \
            tuple(float(v) for v in quaternion_wxyz)
        self.memory = supervisor_imu_step(self.memory, float(t_s), vec3.vec(angular_velocity),
                                          quat, quaternion_wxyz is not None)

    # the control path -----------------------------------------------------------------------
    def on_state(self, t_s: float, stamp_ns: int, state: StateFloats, *,
                 consumers: bool = True, offboard: bool = True) -> ControlStep | None:
        """One estimated state taken at ``t_s``: the command to send, or None.

        ``consumers``: something applies the commands (else the observer would wind up on
        commands nobody applies, and nothing is computed); ``offboard``: the commands reach
        the rotors (else the observer is held reset).
        """
        was, resuming = self.memory.mode, self.memory.has_last_stamp
        goal = self.goal
        self.memory, self.core.memory, code, out = supervisor_state_step(
            self.memory, self.settings, self.core.memory, self.core.settings, float(t_s),
            int(stamp_ns), state, goal if goal is not None else vec3.ZERO, goal is not None,
            bool(consumers), bool(offboard))
        if code == STATE_NO_CONSUMER and not self._no_consumer_told:
            self._event('warning', 'nothing that applies /fts/cmd has subscribed yet: not '
                        'controlling')
            self._no_consumer_told = True
        for level, text in state_events(code, was, resuming):
            self._event(level, text)
        return out if code == STATE_SENT else None

    @property
    def last_state_stamp_ns(self) -> int | None:
        """Stamp of the last state used, None before take-over or after a consumer loss."""
        return self.memory.last_stamp_ns if self.memory.has_last_stamp else None

    def last_dt_s(self, stamp_ns: int) -> float | None:
        """Time from the previous state used to ``stamp_ns`` [s] (None if there was none)."""
        last = self.last_state_stamp_ns
        return None if last is None else (stamp_ns - last) * 1e-9

    # safety ---------------------------------------------------------------------------------
    def on_tick(self, t_s: float) -> ControlStep | None:
        """Called while states may be stale: the failsafe command due at ``t_s``, or None."""
        was = self.memory.mode
        stale_for_s = t_s - self.memory.last_state_t_s
        self.memory, code, out = supervisor_tick_step(self.memory, self.settings,
                                                      self.core.settings, float(t_s))
        for level, text in tick_events(code, was, stale_for_s):
            self._event(level, text)
        return out if code == TICK_FAILSAFE else None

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
