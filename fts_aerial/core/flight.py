"""The flight phases: take-off with the payload on the floor, the mission, landing, abort.

What the controller flies, phase by phase (docs/flight.md). The phases are plain data, a
:class:`FlightMemory`, advanced by step functions marked ``@jitable`` (as the supervisor's,
:mod:`fts_aerial.core.supervisor`): :func:`flight_update_step` once a control period, and
:func:`flight_takeoff_step`, :func:`flight_land_step`, :func:`flight_abort_step`,
:func:`flight_goal_step` for the commands, each returning the new memory and an integer code;
the log lines and refusals are made from the codes outside the steps (:func:`update_events`,
:func:`refusal_text`). :class:`FlightPhases` wraps the memory for the controller node, the
offline runner and fts-bringup. Every control period it is fed the estimated vehicle state
(world ENU position [m], velocity [m/s]), the cable status (:class:`CableStatus`: the measured
cable length |gamma_p - gamma| [m] and the payload position, or None while the payload is not
seen), whether the vehicle is armed and in offboard, and the caller's clock ``t_s`` [s] (the
node clock live, the simulation time offline and in tests; nothing here reads a clock). It
answers with a :class:`FlightCommand`: the setpoint for the controller (a ramp at the
configured speeds, never a jump, except the mission's goals, which the controller takes as
today), whether the swing feedback is used, and whether the thrust is cut (the node then sends
a level zero-thrust command instead of the control law).

- ``idle``: on the ground, thrust cut. ``takeoff`` (allowed only here, armed and in offboard,
  with a fresh state and the payload seen) climbs to the slack hover height (lower if the
  payload lies so far aside that the cable would come taut), moves over the payload, climbs
  slowly until the cable is taut (length >= l - ``taut_tolerance_m``) and the payload is off
  the floor (z > floor + ``payload_floor_tolerance_m``), then climbs to the take-off height:
  ``mission``.
- ``mission``: the controller on the goals (goals are accepted only here).
- ``land`` (in mission or takeoff): ``landing`` descends slowly until the payload rests on the
  floor and the cable is slack, moves aside by ``landing_offset_m`` with the vehicle closer to
  the payload than l - 2 ``taut_tolerance_m`` (first down, then sideways), descends to the
  resting height, cuts the thrust, and once the vehicle is still: ``landed``.
- ``abort`` (from takeoff, mission, landing; also when a condition is not met
  ``condition_timeout_s`` after the setpoint stopped, or when the vehicle leaves offboard in
  flight): descent at the current horizontal position at ``abort_descent_speed_m_s`` to the
  resting height, thrust cut, ``landed``; a payload that comes to rest under the vehicle
  (closer than ``landing_offset_m``) makes it step aside first, as landing does, instead of
  landing on it. A stale state is not handled here: the
  :class:`~fts_aerial.core.supervisor.Supervisor`'s failsafe, then the vehicle's own.

Swing feedback is on only with the cable taut and the payload off the floor. Each refused
command returns one line naming the phase (``"takeoff refused: phase is mission"``).

Every setpoint meets the geofence: :func:`fence_check` decides whether a point is inside it
(finite, inside the box), for :meth:`Supervisor.set_goal
<fts_aerial.core.supervisor.Supervisor.set_goal>` and for the phases' setpoints alike, and a
phase's setpoint outside it is clamped into it (:func:`fence_clamp`) before it reaches the
controller, counted and logged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from enum import StrEnum
from typing import Any, Callable, NamedTuple, Sequence

from fts_aerial.core import vec3
from fts_aerial.core.controllers import ControlStep
from fts_aerial.core.fence import FENCE_INSIDE, FENCE_NON_FINITE, fence_check, fence_clamp
from fts_aerial.core.supervisor import SupervisorMemory, supervisor_swing_step
from fts_aerial.core.jit import jitable
from fts_aerial.core.params import Fields, ParamsError
from fts_aerial.core.vec3 import Vec3

__all__ = ['Phase', 'Step', 'CableStatus', 'FlightCommand', 'FlightParams', 'FLIGHT_DEFAULTS',
           'flight_params_from_fields', 'payload_position', 'FlightPhases', 'AIRBORNE',
           'THRUST_CUT_STEPS', 'supervise_phase', 'cut_thrust_step', 'SortiePlan',
           'sortie_from_fields', 'SortieAction', 'SortieSequencer',
           'FlightSettings', 'FlightMemory', 'flight_settings', 'flight_memory',
           'flight_update_step', 'flight_takeoff_step', 'flight_land_step', 'flight_abort_step',
           'flight_goal_step', 'flight_goal_check', 'flight_height_check', 'flight_cuts_thrust',
           'flight_swing_feedback', 'update_events', 'refusal_text', 'SortieSettings',
           'SortieMemory', 'sortie_settings', 'sortie_memory', 'sortie_next_step',
           'sortie_result_step', 'sortie_failure_text', 'phase_code', 'flight_supervise_step',
           'flight_cut_command', 'command_events', 'phase_of']

#: the longest a ramp advances in one update [s] (a gap in the states does not make it jump)
MAX_RAMP_DT_S = 0.1
#: below this speed [m/s] a vehicle with its thrust cut is at rest
REST_SPEED_M_S = 0.1
#: an abort's descent that stops this close above the resting height [m] is standing on
#: something and cuts the thrust (a drop from there stays below a crash's speed)
CUT_HEIGHT_M = 0.04


class Phase(StrEnum):
    """The flight phase; the values go on /fts/flight/phase."""

    IDLE = 'idle'
    TAKEOFF = 'takeoff'
    MISSION = 'mission'
    LANDING = 'landing'
    LANDED = 'landed'
    ABORT = 'abort'


#: the phases in which the vehicle flies
AIRBORNE = frozenset({Phase.TAKEOFF, Phase.MISSION, Phase.LANDING, Phase.ABORT})


class Step(StrEnum):
    """Where a phase is (diagnostics and logs)."""

    GROUND = 'on the ground'
    CLIMB_SLACK = 'climbing with the cable slack'
    OVER_PAYLOAD = 'moving over the payload'
    LIFT = 'lifting the payload'
    CLIMB = 'climbing to the take-off height'
    GOALS = 'on the goals'
    LOWER = 'lowering the payload to the floor'
    ASIDE = 'moving aside from the payload'
    DESCEND = 'descending to the floor'
    CUT = 'thrust cut, settling'


#: the steps in which the node sends a zero-thrust command instead of the control law
THRUST_CUT_STEPS = frozenset({Step.GROUND, Step.CUT})


@dataclass(frozen=True)
class CableStatus:
    """What the estimator measures of the cable: |gamma_p - gamma| [m], gamma_p (world, m)."""

    length_m: float
    payload_position_m: Vec3


@jitable
def payload_position(vehicle_position_m: Sequence[float], swing_rad: Sequence[float],
                     cable_length_measured_m: float) -> Vec3:
    """gamma_p = gamma + |gamma_p - gamma| p(Theta), p = [Sx Cy, Sy, -Cx Cy] (design section 3).

    For a slack cable Theta is the direction of gamma_p - gamma, so this holds at any length.
    """
    sx, cx = math.sin(swing_rad[0]), math.cos(swing_rad[0])
    sy, cy = math.sin(swing_rad[1]), math.cos(swing_rad[1])
    d = cable_length_measured_m
    return (float(vehicle_position_m[0]) + d * sx * cy, float(vehicle_position_m[1]) + d * sy,
            float(vehicle_position_m[2]) - d * cx * cy)


@dataclass(frozen=True)
class FlightCommand:
    """What the controller does this control period."""

    phase: Phase
    step: Step
    setpoint_m: Vec3
    swing_feedback: bool
    cut_thrust: bool


@dataclass(frozen=True)
class FlightParams:
    """The ``flight:`` section of the controller's parameters (heights are world z [m]).

    Attributes:
        enabled: the controller runs the phases (false: airborne from the start, as before).
        takeoff_height_m: height above the floor of ``takeoff`` without a height.
        climb_speed_m_s: climb speed to the slack hover height and to the take-off height.
        lift_speed_m_s: the slow climb while the cable comes taut.
        descent_speed_m_s: landing descent speed.
        horizontal_speed_m_s: speed over the payload and aside from it.
        slack_hover_height_m: height above the floor of the move over the payload (< l).
        taut_tolerance_m: the cable is taut when its measured length >= l - this.
        payload_floor_tolerance_m: the payload is on the floor when its z <= floor + this.
        landing_offset_m: horizontal distance from the payload of the touchdown point.
        floor_z_m: world z of the floor.
        vehicle_rest_height_m: the landed vehicle's CoM height above the floor.
        position_tolerance_m: a setpoint counts as reached within this distance.
        touchdown_tolerance_m: thrust is cut below the resting height plus this.
        condition_timeout_s: a step waits this long after its setpoint stopped, then aborts.
        abort_descent_speed_m_s: descent speed of ``abort``.
        state_timeout_s: ``takeoff`` needs a state younger than this.
    """

    enabled: bool = False
    takeoff_height_m: float = 1.5
    climb_speed_m_s: float = 0.3
    lift_speed_m_s: float = 0.1
    descent_speed_m_s: float = 0.2
    horizontal_speed_m_s: float = 0.2
    slack_hover_height_m: float = 0.3
    taut_tolerance_m: float = 0.02
    payload_floor_tolerance_m: float = 0.02
    landing_offset_m: float = 0.3
    floor_z_m: float = 0.0
    vehicle_rest_height_m: float = 0.1
    position_tolerance_m: float = 0.05
    touchdown_tolerance_m: float = 0.02
    condition_timeout_s: float = 20.0
    abort_descent_speed_m_s: float = 0.3
    state_timeout_s: float = 0.25


#: every key of the ``flight:`` section with its default (documented in params/controller.yaml)
FLIGHT_DEFAULTS: dict[str, Any] = {f.name: f.default for f in fields(FlightParams)}

#: (minimum, maximum) of each number; a speed, height or tolerance is > 0 unless it says 0
_RANGES: dict[str, tuple[float, float]] = {
    'takeoff_height_m': (0.05, 100.0), 'climb_speed_m_s': (0.01, 5.0),
    'lift_speed_m_s': (0.01, 2.0), 'descent_speed_m_s': (0.01, 2.0),
    'horizontal_speed_m_s': (0.01, 5.0), 'slack_hover_height_m': (0.05, 10.0),
    'taut_tolerance_m': (0.001, 0.5), 'payload_floor_tolerance_m': (0.001, 0.5),
    'landing_offset_m': (0.0, 10.0), 'floor_z_m': (-100.0, 100.0),
    'vehicle_rest_height_m': (0.0, 2.0), 'position_tolerance_m': (0.005, 1.0),
    'touchdown_tolerance_m': (0.001, 0.5), 'condition_timeout_s': (0.1, 600.0),
    'abort_descent_speed_m_s': (0.01, 2.0), 'state_timeout_s': (0.005, 5.0)}


def flight_params_from_fields(f: Fields, *, cable_length_m: float | None = None
                              ) -> FlightParams:
    """The ``flight:`` section (strict: unknown, mistyped, out-of-range keys raise ParamsError).

    Every key may be left out (:data:`FLIGHT_DEFAULTS`). With ``cable_length_m`` (l) the
    geometry is checked too: the slack hover height and the landing offset below l minus twice
    the taut tolerance, and the take-off height above the resting height plus l.
    """
    values: dict[str, Any] = {}
    if f.has('enabled'):
        enabled = f.raw('enabled')
        if not isinstance(enabled, bool):
            raise ParamsError(f.source, f.key('enabled'), f'expected true or false, got '
                              f'{enabled!r}')
        values['enabled'] = enabled
    for name, (lo, hi) in _RANGES.items():
        if f.has(name):
            values[name] = f.number(name, minimum=lo, maximum=hi)
    f.finish()
    params = FlightParams(**values)
    if cable_length_m is not None:
        reach = cable_length_m - 2.0 * params.taut_tolerance_m
        for name in ('slack_hover_height_m', 'landing_offset_m'):
            if getattr(params, name) >= reach:
                raise ParamsError(f.source, f.key(name), f'must lie below the cable length '
                                  f'minus twice taut_tolerance_m ({reach:g} m), got '
                                  f'{getattr(params, name):g}')
        if params.slack_hover_height_m <= params.vehicle_rest_height_m:
            raise ParamsError(f.source, f.key('slack_hover_height_m'), f'must lie above '
                              f'vehicle_rest_height_m ({params.vehicle_rest_height_m:g} m)')
        lowest = _lowest_takeoff_height(cable_length_m, params.payload_floor_tolerance_m,
                                        params.position_tolerance_m)
        if params.takeoff_height_m < lowest:
            raise ParamsError(f.source, f.key('takeoff_height_m'), f'must be at least '
                              f'{lowest:g} m (the payload off the floor), got '
                              f'{params.takeoff_height_m:g}')
    return params


# -- the phases as plain data --------------------------------------------------------------------
#: :class:`Phase` as the step functions hold it (the enum's order)
PHASE_IDLE, PHASE_TAKEOFF, PHASE_MISSION, PHASE_LANDING, PHASE_LANDED, PHASE_ABORT = range(6)
_PHASES = (Phase.IDLE, Phase.TAKEOFF, Phase.MISSION, Phase.LANDING, Phase.LANDED, Phase.ABORT)
#: a phase word the code does not know (a caller's empty phase before the first one came)
PHASE_UNKNOWN = -1
_PHASE_CODES = {p.value: code for code, p in enumerate(_PHASES)}
#: :class:`Step` as the step functions hold it (the enum's order)
(STEP_GROUND, STEP_CLIMB_SLACK, STEP_OVER_PAYLOAD, STEP_LIFT, STEP_CLIMB, STEP_GOALS, STEP_LOWER,
 STEP_ASIDE, STEP_DESCEND, STEP_CUT) = range(10)
_STEPS = (Step.GROUND, Step.CLIMB_SLACK, Step.OVER_PAYLOAD, Step.LIFT, Step.CLIMB, Step.GOALS,
          Step.LOWER, Step.ASIDE, Step.DESCEND, Step.CUT)
#: what :func:`flight_update_step` did, as bits of its code (:func:`update_events` has the order
#: of their log lines): the vehicle left armed-and-offboard in flight (abort); a new step; a new
#: phase; a step's condition timed out: abort, cut (standing on something), hold (hovering),
#: told (in abort or with the thrust cut); the setpoint left the fence (clamped), came back
(UPDATE_DISARMED_ABORT, UPDATE_STEP, UPDATE_PHASE, UPDATE_TIMEOUT_ABORT, UPDATE_TIMEOUT_CUT,
 UPDATE_TIMEOUT_HOLD, UPDATE_TIMEOUT_WARN, UPDATE_FENCED, UPDATE_FENCE_BACK) = \
    (1 << k for k in range(9))
#: what a command step did: accepted, or why not (:func:`refusal_text`)
(ACCEPTED, REFUSED_PHASE, REFUSED_ABORTING, REFUSED_NOT_ARMED, REFUSED_NO_STATE,
 REFUSED_STALE_STATE, REFUSED_NO_PAYLOAD, REFUSED_HEIGHT_NON_FINITE, REFUSED_HEIGHT_LOW,
 REFUSED_HEIGHT_HIGH, REFUSED_PAYLOAD_FAR, REFUSED_PAYLOAD_LOW) = range(12)


_T27 = 134217729.0  # Veltkamp's splitting constant 2^27 + 1


@jitable
def _hypot(x: float, y: float) -> float:
    """sqrt(x^2 + y^2), the very bits of CPython 3.11's ``math.hypot(x, y)``.

    numba compiles ``math.hypot`` to the C library's, which differs from CPython's (correctly
    rounded in nearly every case) in the last bit of about one result in 500; this is
    CPython's ``vector_norm`` (Modules/mathmodule.c, 3.11: power-of-two scaling, Dekker's
    squaring, compensated sums, one differential correction of the root) in plain arithmetic,
    so the phases interpreted, compiled and as they were before give the same ramps.
    """
    a, b = abs(x), abs(y)
    if math.isinf(a) or math.isinf(b):
        return math.inf
    if math.isnan(a) or math.isnan(b):
        return math.nan
    top = a if a > b else b
    if top == 0.0:
        return top
    max_e = math.frexp(top)[1]
    csum, frac1, frac2, frac3 = 1.0, 0.0, 0.0, 0.0
    if max_e < -1023:  # ldexp(1, -max_e) would overflow: divide by the largest instead
        for v in (a, b):
            v = v / top
            v = v * v
            old = csum
            csum += v
            frac1 += (old - csum) + v
        return top * math.sqrt(csum - 1.0 + frac1)
    scale = math.ldexp(1.0, -max_e)
    for v in (a, b):
        v = v * scale  # lossless
        t = v * _T27
        hi = t - (t - v)
        lo = v - hi
        v = hi * hi
        old = csum
        csum += v
        frac1 += (old - csum) + v
        v = 2.0 * hi * lo
        old = csum
        csum += v
        frac2 += (old - csum) + v
        frac3 += lo * lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2 + frac3))
    t = h * _T27
    hi = t - (t - h)
    lo = h - hi
    v = -hi * hi
    old = csum
    csum += v
    frac1 += (old - csum) + v
    v = -2.0 * hi * lo
    old = csum
    csum += v
    frac2 += (old - csum) + v
    v = -lo * lo
    old = csum
    csum += v
    frac3 += (old - csum) + v
    v = csum - 1.0 + (frac1 + frac2 + frac3)
    return (h + v / (2.0 * h)) / scale


@jitable
def _horizontal(a: Vec3, b: Vec3) -> float:
    """The horizontal distance of two points [m]."""
    return _hypot(a[0] - b[0], a[1] - b[1])


class FlightSettings(NamedTuple):
    """The phases' constants: :class:`FlightParams`' numbers, l and the highest setpoint.

    Heights world z [m], speeds [m/s], times [s]; ``cable_length_m`` l, ``max_height_m`` the
    geofence's top (the take-off height's limit).
    """

    takeoff_height_m: float
    climb_speed_m_s: float
    lift_speed_m_s: float
    descent_speed_m_s: float
    horizontal_speed_m_s: float
    slack_hover_height_m: float
    taut_tolerance_m: float
    payload_floor_tolerance_m: float
    landing_offset_m: float
    floor_z_m: float
    vehicle_rest_height_m: float
    position_tolerance_m: float
    touchdown_tolerance_m: float
    condition_timeout_s: float
    abort_descent_speed_m_s: float
    state_timeout_s: float
    cable_length_m: float
    max_height_m: float


def flight_settings(params: FlightParams, cable_length_m: float,
                    max_height_m: float = math.inf) -> FlightSettings:
    """``params`` with l [m] and the geofence's top [m], as the step functions read them."""
    return FlightSettings(*(float(getattr(params, name)) for name in FlightSettings._fields[:16]),
                          float(cable_length_m), float(max_height_m))


class FlightMemory(NamedTuple):
    """What the phases remember, as plain data.

    Advanced only by :func:`flight_update_step` and the command steps (the
    :class:`FlightPhases` of the controller node; the offline loop, interpreted and compiled).
    ``phase``/``step`` codes (``PHASE_*``, ``STEP_*``); the last update's input (``has_state``
    once there was one): its clock ``t_s`` [s], the vehicle's position [m] and velocity [m/s],
    the measured cable length [m] and payload position [m] (``payload_seen``), ``armed`` (and
    in offboard). The phase's own setpoint ``setpoint_m`` (the ramp), the take-off and slack
    hover heights, the landing's aside target and height, the mission's goal (``has_goal``),
    the condition's wait (``waiting`` since ``wait_since_s`` on ``wait_target_m``, where the
    setpoint stopped), whether the abort has stepped aside, whether the timeout was told,
    the refused commands. ``command_m`` is what the controller gets: the setpoint inside the
    geofence (``fenced``: it was not this period; ``setpoints_fenced`` such periods).
    """

    phase: int
    step: int
    has_state: bool
    t_s: float
    position_m: Vec3
    velocity_m_s: Vec3
    cable_m: float
    payload_m: Vec3
    payload_seen: bool
    armed: bool
    setpoint_m: Vec3
    takeoff_z_m: float
    slack_z_m: float
    aside_target_m: Vec3
    aside_z_m: float
    goal_m: Vec3
    has_goal: bool
    waiting: bool
    wait_since_s: float
    wait_target_m: Vec3
    abort_aside: bool
    timeout_told: bool
    refusals: int
    command_m: Vec3
    fenced: bool
    setpoints_fenced: int


@jitable
def flight_memory(s: FlightSettings) -> FlightMemory:
    """On the ground, before the first state: idle."""
    z = (0.0, 0.0, 0.0)
    return FlightMemory(PHASE_IDLE, STEP_GROUND, False, 0.0, z, z, 0.0, z, False, False, z,
                        s.floor_z_m + s.takeoff_height_m, s.floor_z_m + s.slack_hover_height_m,
                        z, 0.0, z, False, False, 0.0, z, False, False, 0, z, False, 0)


@jitable
def _commanded(m: FlightMemory, phase: int, step: int, setpoint: Vec3, takeoff_z: float,
               slack_z: float, has_goal: bool, abort_aside: bool, refusals: int
               ) -> FlightMemory:
    """``m`` after a command (a new phase restarts the condition's wait)."""
    waiting, told = m.waiting, m.timeout_told
    if phase != m.phase:
        waiting, told = False, False
    return FlightMemory(phase, step, m.has_state, m.t_s, m.position_m, m.velocity_m_s,
                        m.cable_m, m.payload_m, m.payload_seen, m.armed, setpoint, takeoff_z,
                        slack_z, m.aside_target_m, m.aside_z_m, m.goal_m, has_goal, waiting,
                        m.wait_since_s, m.wait_target_m, abort_aside, told, refusals,
                        m.command_m, m.fenced, m.setpoints_fenced)


@jitable
def _refused(m: FlightMemory) -> FlightMemory:
    return _commanded(m, m.phase, m.step, m.setpoint_m, m.takeoff_z_m, m.slack_z_m, m.has_goal,
                      m.abort_aside, m.refusals + 1)


@jitable
def _airborne(phase: int) -> bool:
    return phase == PHASE_TAKEOFF or phase == PHASE_MISSION or phase == PHASE_LANDING or \
        phase == PHASE_ABORT


@jitable
def _lowest_takeoff_height(cable_length_m: float, payload_floor_tolerance_m: float,
                           position_tolerance_m: float) -> float:
    """The lowest take-off height above the floor that lifts the payload clear [m]."""
    return cable_length_m + 2.0 * payload_floor_tolerance_m + position_tolerance_m


@jitable
def _reach(s: FlightSettings) -> float:
    """How far from the payload the cable stays slack [m]: l - 2 taut_tolerance."""
    return s.cable_length_m - 2.0 * s.taut_tolerance_m


@jitable
def _lowest_slack_climb(s: FlightSettings) -> float:
    """The lowest first climb [m]: the resting height plus twice the position tolerance."""
    return s.floor_z_m + s.vehicle_rest_height_m + 2.0 * s.position_tolerance_m


@jitable
def _slack_climb_height(s: FlightSettings, position: Vec3, payload: Vec3
                        ) -> tuple[float, int]:
    """The first climb's height: the slack hover height, lower if the cable would tighten."""
    reach = _reach(s)
    aside = _horizontal(position, payload)
    if aside >= reach:
        return 0.0, REFUSED_PAYLOAD_FAR
    z = min(s.floor_z_m + s.slack_hover_height_m,
            payload[2] + math.sqrt(reach * reach - aside * aside))
    if z < _lowest_slack_climb(s):
        return 0.0, REFUSED_PAYLOAD_LOW
    return z, ACCEPTED


@jitable
def flight_height_check(s: FlightSettings, height_m: float) -> int:
    """Whether a take-off height above the floor [m] can be flown: ACCEPTED or why not."""
    if not math.isfinite(height_m):
        return REFUSED_HEIGHT_NON_FINITE
    if height_m < _lowest_takeoff_height(s.cable_length_m, s.payload_floor_tolerance_m,
                                         s.position_tolerance_m):
        return REFUSED_HEIGHT_LOW
    if s.floor_z_m + height_m > s.max_height_m:
        return REFUSED_HEIGHT_HIGH
    return ACCEPTED


@jitable
def flight_takeoff_step(m: FlightMemory, s: FlightSettings, t_s: float, height_m: float
                        ) -> tuple[FlightMemory, int]:
    """``takeoff`` at ``t_s`` [s] to ``height_m`` above the floor: (memory, ACCEPTED or why not).

    Only in idle, armed and in offboard, with a state younger than the state timeout, the
    payload seen, a height that lifts it clear inside the fence, and the payload close enough
    that the cable stays slack on the way over it.
    """
    code, slack_z = ACCEPTED, 0.0
    if m.phase != PHASE_IDLE:
        code = REFUSED_PHASE
    elif not m.armed:
        code = REFUSED_NOT_ARMED
    elif not m.has_state:
        code = REFUSED_NO_STATE
    elif t_s - m.t_s > s.state_timeout_s:
        code = REFUSED_STALE_STATE
    elif not m.payload_seen:
        code = REFUSED_NO_PAYLOAD
    else:
        code = flight_height_check(s, height_m)
        if code == ACCEPTED:
            slack_z, code = _slack_climb_height(s, m.position_m, m.payload_m)
    if code != ACCEPTED:
        return _refused(m), code
    return _commanded(m, PHASE_TAKEOFF, STEP_CLIMB_SLACK, m.position_m,
                      s.floor_z_m + height_m, slack_z, False, m.abort_aside,
                      m.refusals), ACCEPTED


@jitable
def flight_land_step(m: FlightMemory, s: FlightSettings, t_s: float
                     ) -> tuple[FlightMemory, int]:
    """``land`` at ``t_s`` [s] (in mission or takeoff): (memory, ACCEPTED or REFUSED_PHASE)."""
    if m.phase != PHASE_MISSION and m.phase != PHASE_TAKEOFF:
        return _refused(m), REFUSED_PHASE
    return _commanded(m, PHASE_LANDING, STEP_LOWER, m.setpoint_m, m.takeoff_z_m, m.slack_z_m,
                      m.has_goal, m.abort_aside, m.refusals), ACCEPTED


@jitable
def _aborted(m: FlightMemory, setpoint: Vec3) -> FlightMemory:
    """``m`` in abort, descending from ``setpoint``."""
    return _commanded(m, PHASE_ABORT, STEP_DESCEND, setpoint, m.takeoff_z_m, m.slack_z_m,
                      m.has_goal, False, m.refusals)


@jitable
def flight_abort_step(m: FlightMemory, s: FlightSettings, t_s: float
                      ) -> tuple[FlightMemory, int]:
    """``abort`` at ``t_s`` [s] (in flight): (memory, ACCEPTED or why not).

    The descent starts where the vehicle is.
    """
    if m.phase == PHASE_ABORT:
        return _refused(m), REFUSED_ABORTING
    if not _airborne(m.phase):
        return _refused(m), REFUSED_PHASE
    return _aborted(m, m.position_m if m.has_state else m.setpoint_m), ACCEPTED


@jitable
def flight_goal_check(m: FlightMemory) -> int:
    """Whether a goal is taken in this phase: ACCEPTED (mission) or REFUSED_PHASE."""
    return ACCEPTED if m.phase == PHASE_MISSION else REFUSED_PHASE


@jitable
def flight_goal_step(m: FlightMemory, goal_m: Vec3) -> tuple[FlightMemory, int]:
    """A checked goal gamma_d (world, m) for the mission: (memory, ACCEPTED or REFUSED_PHASE)."""
    code = flight_goal_check(m)
    if code != ACCEPTED:
        return _refused(m), code
    return FlightMemory(m.phase, m.step, m.has_state, m.t_s, m.position_m, m.velocity_m_s,
                        m.cable_m, m.payload_m, m.payload_seen, m.armed, m.setpoint_m,
                        m.takeoff_z_m, m.slack_z_m, m.aside_target_m, m.aside_z_m, goal_m, True,
                        m.waiting, m.wait_since_s, m.wait_target_m, m.abort_aside,
                        m.timeout_told, m.refusals, m.command_m, m.fenced,
                        m.setpoints_fenced), ACCEPTED


@jitable
def flight_cuts_thrust(m: FlightMemory) -> bool:
    """Whether the node sends a level zero-thrust command (on the ground, or cut)."""
    return m.step == STEP_GROUND or m.step == STEP_CUT


@jitable
def _taut_and_lifted(s: FlightSettings, seen: bool, cable_m: float, payload: Vec3) -> bool:
    return seen and cable_m >= s.cable_length_m - s.taut_tolerance_m and \
        payload[2] > s.floor_z_m + s.payload_floor_tolerance_m


@jitable
def _payload_rests(s: FlightSettings, cable_m: float, payload: Vec3) -> bool:
    return cable_m < s.cable_length_m - s.taut_tolerance_m and \
        payload[2] <= s.floor_z_m + s.payload_floor_tolerance_m


@jitable
def flight_swing_feedback(m: FlightMemory, s: FlightSettings) -> bool:
    """Whether the control law gets the swing: cable taut, payload off the floor, thrust on."""
    return not flight_cuts_thrust(m) and \
        _taut_and_lifted(s, m.payload_seen, m.cable_m, m.payload_m)


@jitable
def _near(position: Vec3, point: Vec3, tolerance: float) -> bool:
    return vec3.norm(vec3.sub(position, point)) <= tolerance


@jitable
def _ramp(sp: Vec3, target: Vec3, speed_xy: float, speed_z: float, dt: float, t_s: float,
          waiting: bool, wait_since: float, wait_target: Vec3, tolerance: float
          ) -> tuple[Vec3, bool, bool, float, Vec3]:
    """The setpoint ``sp`` moved towards ``target`` at the horizontal and vertical speeds.

    Returns (setpoint, reached, waiting, wait since, wait target): the condition's wait starts
    where the setpoint stops; a target that moves on by more than a tenth of the position
    tolerance ends it (one that only jitters, the payload's measured position, keeps it on).
    """
    dx, dy, dz = target[0] - sp[0], target[1] - sp[1], target[2] - sp[2]
    dist = _hypot(dx, dy)
    step = speed_xy * dt
    if dist > step:
        x, y = sp[0] + dx * step / dist, sp[1] + dy * step / dist
    else:
        x, y = target[0], target[1]
    step = speed_z * dt
    z = target[2] if abs(dz) <= step else sp[2] + math.copysign(step, dz)
    reached = x == target[0] and y == target[1] and z == target[2]
    if reached and not waiting:
        waiting, wait_since, wait_target = True, t_s, target
    elif not reached and waiting and \
            vec3.norm(vec3.sub(target, wait_target)) > 0.1 * tolerance:
        waiting = False
    return (x, y, z), reached, waiting, wait_since, wait_target


@jitable
def _aside(s: FlightSettings, here: Vec3, setpoint: Vec3, payload: Vec3) -> tuple[Vec3, float]:
    """The touchdown point ``landing_offset_m`` from the payload, away from it, and its height.

    The height is where the offset keeps the cable slack (first down to it, then sideways).
    """
    dx, dy = here[0] - payload[0], here[1] - payload[1]
    dist = _hypot(dx, dy)
    ux, uy = (dx / dist, dy / dist) if dist > 0.01 else (1.0, 0.0)
    reach = _reach(s)
    # the offset squared by a product: numba's x ** 2 is x * x, CPython's pow(x, 2.0), which
    # differs in the last bit for about one x in a thousand (not for 0.3 or 0.5 m)
    rise = math.sqrt(max(reach * reach - s.landing_offset_m * s.landing_offset_m, 0.0))
    aside_z = max(min(setpoint[2], payload[2] + rise), s.floor_z_m + s.vehicle_rest_height_m)
    return (payload[0] + s.landing_offset_m * ux, payload[1] + s.landing_offset_m * uy,
            aside_z), aside_z


@jitable
def flight_update_step(m: FlightMemory, s: FlightSettings, t_s: float, position_m: Vec3,
                       velocity_m_s: Vec3, cable_m: float, payload_m: Vec3, payload_seen: bool,
                       armed: bool, fence_min_m: Vec3, fence_max_m: Vec3
                       ) -> tuple[FlightMemory, int]:
    """One control period at ``t_s`` [s]: (memory, what happened as ``UPDATE_*`` bits).

    Inputs: the estimated position [m] and velocity [m/s] (world), the measured cable length
    [m] and payload position [m] (``payload_seen``; else ignored), armed and in offboard, and
    the geofence box [m]. The controller's setpoint is then ``command_m``: the phase's setpoint
    where it is inside the fence, else clamped into it (:func:`fence_clamp`).
    """
    dt = 0.0 if not m.has_state else min(max(t_s - m.t_s, 0.0), MAX_RAMP_DT_S)
    here, seen, payload = position_m, payload_seen, payload_m
    phase, step, sp = m.phase, m.step, m.setpoint_m
    takeoff_z, slack_z = m.takeoff_z_m, m.slack_z_m
    target, aside_z = m.aside_target_m, m.aside_z_m
    waiting, wait_since, wait_target = m.waiting, m.wait_since_s, m.wait_target_m
    abort_aside, told = m.abort_aside, m.timeout_told
    tol, hs = s.position_tolerance_m, s.horizontal_speed_m_s
    rest_z = s.floor_z_m + s.vehicle_rest_height_m
    code = 0
    if _airborne(phase) and step != STEP_CUT and not armed and phase != PHASE_ABORT:
        sp, abort_aside = here, False  # descend from where the vehicle is
        phase, step, waiting, told = PHASE_ABORT, STEP_DESCEND, False, False
        code |= UPDATE_DISARMED_ABORT
    sp0 = sp
    reached = False
    if phase == PHASE_IDLE or phase == PHASE_LANDED:
        sp = here
    elif phase == PHASE_MISSION:
        if m.has_goal:
            sp = m.goal_m  # the mission's goals, as the controller takes them
    elif phase == PHASE_TAKEOFF:
        if step == STEP_CLIMB_SLACK:
            sp, reached, waiting, wait_since, wait_target = _ramp(
                sp0, (sp0[0], sp0[1], slack_z), hs, s.climb_speed_m_s, dt, t_s, waiting,
                wait_since, wait_target, tol)
            if reached and _near(here, sp0, tol):
                step, waiting, told, code = STEP_OVER_PAYLOAD, False, False, code | UPDATE_STEP
        elif step == STEP_OVER_PAYLOAD:
            if not seen:  # hold until the payload is seen again
                sp, reached, waiting, wait_since, wait_target = _ramp(
                    sp0, sp0, 0.0, 0.0, dt, t_s, waiting, wait_since, wait_target, tol)
            else:
                sp, reached, waiting, wait_since, wait_target = _ramp(
                    sp0, (payload[0], payload[1], sp0[2]), hs, s.climb_speed_m_s, dt, t_s,
                    waiting, wait_since, wait_target, tol)
                if reached and _near(here, sp, tol) and _horizontal(here, payload) <= tol:
                    step, waiting, told, code = STEP_LIFT, False, False, code | UPDATE_STEP
        elif step == STEP_LIFT:
            if _taut_and_lifted(s, seen, cable_m, payload):
                step, waiting, told, code = STEP_CLIMB, False, False, code | UPDATE_STEP
            elif not seen:
                sp, reached, waiting, wait_since, wait_target = _ramp(
                    sp0, sp0, 0.0, 0.0, dt, t_s, waiting, wait_since, wait_target, tol)
            else:
                sp, reached, waiting, wait_since, wait_target = _ramp(
                    sp0, (sp0[0], sp0[1], takeoff_z), hs, s.lift_speed_m_s, dt, t_s, waiting,
                    wait_since, wait_target, tol)
        elif step == STEP_CLIMB:
            sp, reached, waiting, wait_since, wait_target = _ramp(
                sp0, (sp0[0], sp0[1], takeoff_z), hs, s.climb_speed_m_s, dt, t_s, waiting,
                wait_since, wait_target, tol)
            if reached and _near(here, sp, tol):
                phase, step, waiting, told = PHASE_MISSION, STEP_GOALS, False, False
                code |= UPDATE_PHASE
    else:  # landing, abort
        landing = phase == PHASE_LANDING
        speed = s.descent_speed_m_s if landing else s.abort_descent_speed_m_s
        if landing and step == STEP_LOWER:
            if seen and _payload_rests(s, cable_m, payload):
                target, aside_z = _aside(s, here, sp0, payload)
                step, waiting, told, code = STEP_ASIDE, False, False, code | UPDATE_STEP
            elif not seen:  # hold until the payload is seen again
                sp, reached, waiting, wait_since, wait_target = _ramp(
                    sp0, sp0, 0.0, 0.0, dt, t_s, waiting, wait_since, wait_target, tol)
            else:
                sp, reached, waiting, wait_since, wait_target = _ramp(
                    sp0, (sp0[0], sp0[1], s.floor_z_m + s.slack_hover_height_m), hs, speed, dt,
                    t_s, waiting, wait_since, wait_target, tol)
        elif not landing and step == STEP_DESCEND and seen and not abort_aside and \
                _payload_rests(s, cable_m, payload) and \
                _horizontal(here, payload) < s.landing_offset_m:
            # the payload came down under the vehicle: not onto it, aside first
            abort_aside = True
            target, aside_z = _aside(s, here, sp0, payload)
            step, waiting, told, code = STEP_ASIDE, False, False, code | UPDATE_STEP
        elif step == STEP_ASIDE:
            if sp0[2] > aside_z + 1e-9:  # first down to where the offset keeps it slack
                sp, reached, waiting, wait_since, wait_target = _ramp(
                    sp0, (sp0[0], sp0[1], aside_z), hs, speed, dt, t_s, waiting, wait_since,
                    wait_target, tol)
            else:
                sp, reached, waiting, wait_since, wait_target = _ramp(
                    sp0, target, hs, speed, dt, t_s, waiting, wait_since, wait_target, tol)
                if reached and _near(here, target, tol):
                    step, waiting, told, code = STEP_DESCEND, False, False, code | UPDATE_STEP
        elif step == STEP_DESCEND:
            sp, reached, waiting, wait_since, wait_target = _ramp(
                sp0, (sp0[0], sp0[1], rest_z), hs, speed, dt, t_s, waiting, wait_since,
                wait_target, tol)
            if reached and here[2] <= rest_z + s.touchdown_tolerance_m:
                step, waiting, told, code = STEP_CUT, False, False, code | UPDATE_STEP
        elif step == STEP_CUT and vec3.norm(velocity_m_s) < REST_SPEED_M_S:
            phase, step, waiting, told = PHASE_LANDED, STEP_GROUND, False, False
            code |= UPDATE_PHASE
    if phase != PHASE_IDLE and phase != PHASE_LANDED and phase != PHASE_MISSION and waiting \
            and t_s - wait_since > s.condition_timeout_s:
        # a step whose setpoint stopped condition_timeout_s ago without its condition
        if phase == PHASE_ABORT and step == STEP_DESCEND and \
                vec3.norm(velocity_m_s) < REST_SPEED_M_S:
            if here[2] - rest_z <= CUT_HEIGHT_M:  # standing on something
                step, waiting, told = STEP_CUT, False, False
                code |= UPDATE_TIMEOUT_CUT | UPDATE_STEP
            elif not told:  # hovering: a cut from there would drop it
                told, code = True, code | UPDATE_TIMEOUT_HOLD
        elif phase == PHASE_ABORT or step == STEP_CUT:
            if not told:
                told, code = True, code | UPDATE_TIMEOUT_WARN
        else:
            sp, abort_aside = here, False
            phase, step, waiting, told = PHASE_ABORT, STEP_DESCEND, False, False
            code |= UPDATE_TIMEOUT_ABORT
    command, fenced, count = sp, False, m.setpoints_fenced
    if fence_check(sp, fence_min_m, fence_max_m) != FENCE_INSIDE:
        command, fenced, count = fence_clamp(sp, m.command_m, fence_min_m, fence_max_m), True, \
            count + 1
        if not m.fenced:
            code |= UPDATE_FENCED
    elif m.fenced:
        code |= UPDATE_FENCE_BACK
    return FlightMemory(phase, step, True, t_s, here, velocity_m_s, cable_m, payload, seen,
                        armed, sp, takeoff_z, slack_z, target, aside_z, m.goal_m, m.has_goal,
                        waiting, wait_since, wait_target, abort_aside, told, m.refusals, command,
                        fenced, count), code


# -- the log lines and refusals, from the codes ---------------------------------------------------
def _words(m: FlightMemory) -> tuple[Phase, Step]:
    return _PHASES[m.phase], _STEPS[m.step]


def _rounded(v: Sequence[float]) -> list[float]:
    return [round(float(x), 4) for x in v]


def _height_text(code: int, s: FlightSettings, height_m: float) -> str:
    lowest = _lowest_takeoff_height(s.cable_length_m, s.payload_floor_tolerance_m,
                                    s.position_tolerance_m)
    if code == REFUSED_HEIGHT_NON_FINITE:
        return f'height {height_m} m is not finite'
    if code == REFUSED_HEIGHT_LOW:
        return f'height {height_m:g} m is below {lowest:g} m (the payload would not leave the ' \
               'floor)'
    return f'height {height_m:g} m is above the geofence (z <= {s.max_height_m:g} m)'


def refusal_text(command: str, code: int, m: FlightMemory, s: FlightSettings, t_s: float = 0.0,
                 height_m: float = 0.0) -> str:
    """The one line of a refused ``command`` (takeoff, land, abort, goal) with ``code``.

    ``m`` the memory the command was refused in, ``t_s`` [s] its time, ``height_m`` the
    take-off height asked for.
    """
    phase = _PHASES[m.phase]
    if command == 'land':
        return f'land refused: phase is {phase} (land only in mission or takeoff)'
    if command == 'abort':
        return 'abort refused: phase is abort (already aborting)' if code == REFUSED_ABORTING \
            else f'abort refused: phase is {phase} (abort only in flight)'
    if command == 'goal':
        return f'goal refused: phase is {phase} (goals only in mission)'
    aside = _horizontal(m.position_m, m.payload_m)
    why = {REFUSED_PHASE: f'phase is {phase}',
           REFUSED_NOT_ARMED: 'vehicle not armed and in offboard',
           REFUSED_NO_STATE: 'no fresh state',
           REFUSED_STALE_STATE: f'no fresh state (the last is {t_s - m.t_s:.2f} s old)',
           REFUSED_NO_PAYLOAD: 'payload not seen',
           REFUSED_PAYLOAD_FAR: f'payload {aside:.2f} m aside: the cable would come taut '
                                f'before the vehicle is over it (needs < {_reach(s):.2f} m)',
           REFUSED_PAYLOAD_LOW: f'payload {aside:.2f} m aside: the cable would come taut '
                                f'below {_lowest_slack_climb(s):.2f} m'}.get(code)
    return f'takeoff refused: {why or _height_text(code, s, height_m)}'


def update_events(code: int, was: FlightMemory, now: FlightMemory, s: FlightSettings,
                  fence_min_m: Sequence[float], fence_max_m: Sequence[float]
                  ) -> list[tuple[str, str]]:
    """The log lines (level, text) of :func:`flight_update_step`'s ``code``, in their order.

    ``was`` the memory before the step, ``now`` after it; the fence the step was given.
    """
    out: list[tuple[str, str]] = []
    if not code:
        return out
    phase, step = _words(was)  # a timeout's phase and step: no transition came before it
    if code & UPDATE_DISARMED_ABORT:
        out.append(('error', f'flight phase {phase} -> abort (the vehicle is no longer armed '
                    'and in offboard)'))
    what = f'{phase}: {step} not done {s.condition_timeout_s:g} s after the setpoint stopped'
    above = now.position_m[2] - (s.floor_z_m + s.vehicle_rest_height_m)
    if code & UPDATE_TIMEOUT_CUT:
        out.append(('warning', f'{what}: the vehicle stands {above:.2f} m above its resting '
                    'height, on something: thrust cut'))
    if code & UPDATE_TIMEOUT_HOLD:
        out.append(('error', f'{what}: the vehicle hovers {above:.2f} m above its resting '
                    'height and does not come down: holding; land it by hand or by its own '
                    'failsafe'))
    if code & UPDATE_TIMEOUT_WARN:
        out.append(('warning', what))
    new_phase, new_step = _words(now)
    if code & UPDATE_STEP:
        out.append(('info', f'flight phase {new_phase}: {new_step}'))
    if code & UPDATE_PHASE:
        why = 'at the take-off height' if now.phase == PHASE_MISSION else \
            'thrust cut, vehicle at rest'
        out.append(('info', f'flight phase {phase} -> {new_phase} ({why})'))
    if code & UPDATE_TIMEOUT_ABORT:
        out.append(('error', f'flight phase {phase} -> abort ({what})'))
    if code & UPDATE_FENCED:
        fence = f'the geofence {_rounded(fence_min_m)} .. {_rounded(fence_max_m)}'
        if fence_check(now.setpoint_m, vec3.vec(fence_min_m),
                       vec3.vec(fence_max_m)) == FENCE_NON_FINITE:
            what = f'setpoint {list(now.setpoint_m)} not finite: holding ' \
                   f'{_rounded(now.command_m)}'
        else:
            what = f'setpoint {_rounded(now.setpoint_m)} outside {fence}: clamped to ' \
                   f'{_rounded(now.command_m)}'
        out.append(('warning', f'flight phase {new_phase}: {new_step}: {what}'))
    if code & UPDATE_FENCE_BACK:
        out.append(('info', f'flight phase {new_phase}: {new_step}: setpoint back inside the '
                    f'geofence ({now.setpoints_fenced} control periods fenced)'))
    return out


def command_events(command: str, code: int, was: FlightMemory, now: FlightMemory,
                   s: FlightSettings, t_s: float = 0.0, height_m: float = 0.0,
                   why: str = 'commanded') -> list[tuple[str, str]]:
    """The log line (level, text) of a command step (takeoff, land, abort, goal) and its code.

    ``was`` the memory before the step, ``now`` after it, ``t_s`` [s] its time, ``height_m``
    the take-off height asked for, ``why`` an abort's reason. A refusal is a warning
    (:func:`refusal_text`); a goal taken says nothing.
    """
    if code != ACCEPTED:
        return [('warning', refusal_text(command, code, was, s, t_s, height_m))]
    phase = _PHASES[was.phase]
    if command == 'takeoff':
        return [('info', f'flight phase {phase} -> takeoff (to {height_m:g} m, over the '
                 f'payload at {now.slack_z_m:.2f} m first)')]
    if command == 'land':
        return [('info', f'flight phase {phase} -> landing (lowering the payload)')]
    if command == 'abort':
        return [('info' if why == 'commanded' else 'error', f'flight phase {phase} -> abort '
                 f'({why})')]
    return []


def _no_event(level: str, text: str) -> None:
    pass


def _vec(a: Sequence[float]) -> Vec3:
    return (float(a[0]), float(a[1]), float(a[2]))


class FlightPhases:
    """The flight-phase supervisor (module docstring; docs/flight.md).

    ``cable_length_m`` is l; ``max_height_m`` the highest setpoint allowed (the geofence's
    top, world z). ``on_event(level, text)`` is told of every phase change and refusal
    (``info``, ``warning`` or ``error``), as :class:`~fts_aerial.core.supervisor.Supervisor`
    tells its events. The memory is a :class:`FlightMemory` advanced by the step functions
    above (``memory``, with their constants ``settings``); the log lines are the class's own.
    """

    def __init__(self, params: FlightParams, *, cable_length_m: float,
                 max_height_m: float = math.inf,
                 on_event: Callable[[str, str], None] = _no_event) -> None:
        self.params = params
        self.cable_length_m = float(cable_length_m)
        self.max_height_m = float(max_height_m)
        self.settings = flight_settings(params, self.cable_length_m, self.max_height_m)
        self.memory = flight_memory(self.settings)
        #: the fence of :meth:`update` when it is given none: no bound but the top
        self.fence_m: tuple[Vec3, Vec3] = ((-math.inf, -math.inf, -math.inf),
                                           (math.inf, math.inf, self.max_height_m))
        self._event = on_event
        self.last: FlightCommand | None = None

    @property
    def phase(self) -> Phase:
        """The flight phase."""
        return _PHASES[self.memory.phase]

    @property
    def step(self) -> Step:
        """Where the phase is."""
        return _STEPS[self.memory.step]

    @property
    def refusals(self) -> int:
        """Commands refused so far."""
        return self.memory.refusals

    # commands ---------------------------------------------------------------------------------
    def height_refusal(self, height_m: float) -> str | None:
        """Why a take-off height above the floor [m] cannot be flown, or None."""
        code = flight_height_check(self.settings, float(height_m))
        return None if code == ACCEPTED else _height_text(code, self.settings, height_m)

    def _told(self, command: str, code: int, was: FlightMemory, t_s: float = 0.0,
              height_m: float = 0.0, why: str = 'commanded') -> str | None:
        """Tell a command step's log line; None if accepted, else the refusal."""
        events = command_events(command, code, was, self.memory, self.settings, t_s, height_m,
                                why)
        for level, text in events:
            self._event(level, text)
        return None if code == ACCEPTED else events[0][1]

    def takeoff(self, t_s: float, height_m: float | None = None) -> str | None:
        """Start ``takeoff`` to ``height_m`` above the floor (default: the parameter's).

        None if accepted, else the one-line reason.
        """
        height = self.settings.takeoff_height_m if height_m is None else float(height_m)
        was = self.memory
        self.memory, code = flight_takeoff_step(was, self.settings, float(t_s), height)
        return self._told('takeoff', code, was, float(t_s), height)

    def land(self, t_s: float) -> str | None:
        """Start ``landing`` (in mission or takeoff): None if accepted, else the reason."""
        was = self.memory
        self.memory, code = flight_land_step(was, self.settings, float(t_s))
        return self._told('land', code, was)

    def abort(self, t_s: float, why: str = 'commanded') -> str | None:
        """Start ``abort`` (in takeoff, mission, landing): None if accepted, else the reason."""
        was = self.memory
        self.memory, code = flight_abort_step(was, self.settings, float(t_s))
        return self._told('abort', code, was, why=why)

    def goal_refusal(self) -> str | None:
        """Why a goal is refused in this phase, or None (goals only in mission)."""
        code = flight_goal_check(self.memory)
        return None if code == ACCEPTED else \
            refusal_text('goal', code, self.memory, self.settings)

    def set_goal(self, goal_m: Sequence[float]) -> str | None:
        """A checked goal gamma_d (world, m) for the mission: None if taken, else the reason.

        A goal is checked against the geofence before (:meth:`Supervisor.set_goal
        <fts_aerial.core.supervisor.Supervisor.set_goal>`), and the mission's setpoint meets
        the fence again in :meth:`update`.
        """
        was = self.memory
        self.memory, code = flight_goal_step(was, _vec(goal_m))
        return self._told('goal', code, was)

    # the control period ---------------------------------------------------------------------
    def update(self, t_s: float, position_m: Sequence[float], velocity_m_s: Sequence[float],
               cable: CableStatus | None, armed_offboard: bool, *,
               fence_m: tuple[Sequence[float], Sequence[float]] | None = None
               ) -> FlightCommand:
        """One control period: the command of the phase (see the module docstring).

        ``fence_m``: the geofence (min, max) [m] the setpoint must stay in, the supervisor's
        (:func:`supervise_phase` gives it); None: :attr:`fence_m`.
        """
        lo, hi = self.fence_m if fence_m is None else (_vec(fence_m[0]), _vec(fence_m[1]))
        if cable is None:
            cable_m, payload, seen = 0.0, vec3.ZERO, False
        else:
            cable_m, payload, seen = float(cable.length_m), _vec(cable.payload_position_m), True
        was = self.memory
        self.memory, code = flight_update_step(was, self.settings, float(t_s), _vec(position_m),
                                               _vec(velocity_m_s), cable_m, payload, seen,
                                               bool(armed_offboard), lo, hi)
        return self.updated(code, was, lo, hi)

    def updated(self, code: int, was: FlightMemory, fence_min_m: Vec3, fence_max_m: Vec3
                ) -> FlightCommand:
        """After an update step from ``was`` with ``code``: its log lines, and the command."""
        s, m = self.settings, self.memory
        for level, text in update_events(code, was, m, s, fence_min_m, fence_max_m):
            self._event(level, text)
        self.last = FlightCommand(_PHASES[m.phase], _STEPS[m.step], m.command_m,
                                  swing_feedback=flight_swing_feedback(m, s),
                                  cut_thrust=flight_cuts_thrust(m))
        return self.last

    # reporting --------------------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        """Diagnostics values: phase, step, setpoint (the controller's), refusals, fenced."""
        m = self.memory
        return {'phase': self.phase.value, 'flight_step': self.step.value,
                'flight_setpoint_m': [round(v, 4) for v in m.command_m],
                'flight_refusals': m.refusals, 'flight_setpoints_fenced': m.setpoints_fenced}


# -- the phases around the Supervisor, and a sortie plan ----------------------------------------
@jitable
def flight_supervise_step(m: FlightMemory, s: FlightSettings, sm: SupervisorMemory, t_s: float,
                          position_m: Vec3, velocity_m_s: Vec3, has_swing: bool,
                          swing_stamp_ns: int, swing_rad: tuple[float, float],
                          swing_rate_rad_s: tuple[float, float], has_cable: bool,
                          cable_m: float, armed: bool, fence_min_m: Vec3, fence_max_m: Vec3
                          ) -> tuple[FlightMemory, int, SupervisorMemory]:
    """One control period of the phases in front of the supervision: (memory, code, sm).

    The estimated position [m] and velocity [m/s] (world) at ``t_s`` [s]; the last swing
    Theta [rad], Theta' [rad/s] taken at ``swing_stamp_ns`` (``has_swing``: fresh) with the
    measured cable length [m] (``has_cable``). The phases get the cable status, the payload
    at gamma + |d| p(Theta) (:func:`payload_position`), and the geofence [m]
    (:func:`flight_update_step`); the supervision's memory ``sm`` gets the swing with the
    cable taut and the payload off the floor (:func:`flight_swing_feedback`), zero swing
    otherwise. The controller's goal is then the memory's ``command_m``, inside the fence.
    """
    seen = has_swing and has_cable
    if seen:
        payload = payload_position(position_m, swing_rad, cable_m)
    else:
        cable_m, payload = 0.0, (0.0, 0.0, 0.0)
    m, code = flight_update_step(m, s, t_s, position_m, velocity_m_s, cable_m, payload, seen,
                                 armed, fence_min_m, fence_max_m)
    if has_swing:
        if flight_swing_feedback(m, s):
            sm = supervisor_swing_step(sm, swing_stamp_ns, swing_rad, swing_rate_rad_s)
        else:
            sm = supervisor_swing_step(sm, swing_stamp_ns, (0.0, 0.0), (0.0, 0.0))
    return m, code, sm


def supervise_phase(flight: FlightPhases, supervisor: Any, t_s: float, state: Any,
                    swing: tuple[int, tuple[float, float], tuple[float, float]] | None,
                    cable_length_m: float | None, armed_offboard: bool) -> FlightCommand:
    """One control period of the phases in front of a :class:`Supervisor` (the node).

    ``state``: the estimated :class:`~fts_aerial.core.plant.StateFloats`; ``swing``: the last
    (stamp [ns], Theta, Theta') with the measured cable length, None when not fresh. The step
    is :func:`flight_supervise_step` (the offline loop's, :mod:`fts_aerial.core.closed_loop`):
    the phases get the cable status and the supervisor's geofence, the supervisor the swing
    (zero unless the cable is taut and the payload off the floor) and the phase's setpoint
    as its goal, inside the geofence (:func:`fence_check`, the decision
    :meth:`Supervisor.set_goal <fts_aerial.core.supervisor.Supervisor.set_goal>` takes;
    clamped into it where the phase's is not, :func:`fence_clamp`). The caller then runs
    ``supervisor.on_state`` and, where the command says ``cut_thrust``, sends
    :func:`cut_thrust_step` instead of the control law.
    """
    params = supervisor.params
    lo, hi = _vec(params.fence_min_m), _vec(params.fence_max_m)
    has_swing = swing is not None
    stamp, theta, rate = (int(swing[0]), (float(swing[1][0]), float(swing[1][1])),
                          (float(swing[2][0]), float(swing[2][1]))) if swing is not None \
        else (0, (0.0, 0.0), (0.0, 0.0))
    was = flight.memory
    flight.memory, code, supervisor.memory = flight_supervise_step(
        was, flight.settings, supervisor.memory, float(t_s), _vec(state.position),
        _vec(state.velocity), has_swing, stamp, theta, rate, cable_length_m is not None,
        0.0 if cable_length_m is None else float(cable_length_m), bool(armed_offboard), lo, hi)
    cmd = flight.updated(code, was, lo, hi)
    supervisor.goal = cmd.setpoint_m  # inside the fence: the step checked it
    return cmd


@jitable
def flight_cut_command(rotation: Any, setpoint_m: Vec3) -> ControlStep:
    """The level zero-thrust command at the yaw of ``rotation`` (thrust cut, on the ground).

    ``setpoint_m`` the phase's setpoint [m], as the command's virtual goal.
    """
    z = (0.0, 0.0, 0.0)
    return ControlStep(0.0, z, vec3.rot_z(vec3.yaw_of(rotation)), z, setpoint_m, z, z, z)


def cut_thrust_step(state: Any, cmd: FlightCommand) -> ControlStep:
    """The level zero-thrust command at the state's yaw (:func:`flight_cut_command`)."""
    return flight_cut_command(state.rotation, cmd.setpoint_m)


@dataclass(frozen=True)
class SortiePlan:
    """A whole sortie from the floor (a scenario's ``sortie`` mapping; docs/flight.md).

    Take-off (``takeoff_height_m`` above the floor, None: the controller's default), the goal
    for ``mission_s`` seconds of the mission phase, the blade damage ``rotor_damage`` (Delta H /
    H of each rotor) ``damage_after_s`` into the mission (None: none), then landing and disarm.
    ``flight`` holds further keys for the controller's ``flight:`` section.
    """

    mission_s: float
    takeoff_height_m: float | None = None
    damage_after_s: float | None = None
    rotor_damage: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    flight: tuple[tuple[str, float], ...] = ()


def sortie_from_fields(f: Fields) -> SortiePlan:
    """The ``scenario.sortie`` mapping (strict; see :class:`SortiePlan`)."""
    damage = (0.0, 0.0, 0.0, 0.0)
    if f.has('rotor_damage'):
        damage = f.vector('rotor_damage', 4)  # type: ignore[assignment]
        if not all(0.0 <= v < 1.0 for v in damage):
            raise ParamsError(f.source, f.key('rotor_damage'), 'each fraction in [0, 1)')
    after = f.number('damage_after_s', minimum=0.0) if f.has('damage_after_s') else None
    mission = f.number('mission_s', positive=True)
    if after is not None and after >= mission:
        raise ParamsError(f.source, f.key('damage_after_s'), f'must come before the mission '
                          f'ends ({mission:g} s)')
    flight: list[tuple[str, float]] = []
    if f.has('flight'):
        raw = f.raw('flight')
        if not isinstance(raw, dict):
            raise ParamsError(f.source, f.key('flight'), 'must be a mapping of flight keys')
        for key in sorted(raw):
            if key not in FLIGHT_DEFAULTS or key in ('enabled', 'takeoff_height_m'):
                raise ParamsError(f.source, f'{f.key("flight")}.{key}',
                                  'set by the sortie itself (enabled), by '
                                  'sortie.takeoff_height_m, or not a flight key'
                                  if key in FLIGHT_DEFAULTS else 'not a flight key')
            value = raw[key]
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParamsError(f.source, f'{f.key("flight")}.{key}',
                                  f'expected a number, got {value!r}')
            flight.append((key, float(value)))
    plan = SortiePlan(mission_s=mission,
                      takeoff_height_m=f.number('takeoff_height_m', positive=True)
                      if f.has('takeoff_height_m') else None,
                      damage_after_s=after, rotor_damage=damage, flight=tuple(flight))
    f.finish()
    return plan


class SortieAction(StrEnum):
    """What :class:`SortieSequencer` asks its caller to do now."""

    TAKEOFF = 'takeoff'
    GOAL = 'goal'
    DAMAGE = 'damage'
    LAND = 'land'
    DISARM = 'disarm'
    DONE = 'done'


#: :class:`SortieAction` as the sortie's steps return it (ACTION_NONE: nothing due)
(ACTION_NONE, ACTION_TAKEOFF, ACTION_GOAL, ACTION_DAMAGE, ACTION_LAND, ACTION_DISARM,
 ACTION_DONE) = range(7)
_ACTIONS = (None, SortieAction.TAKEOFF, SortieAction.GOAL, SortieAction.DAMAGE,
            SortieAction.LAND, SortieAction.DISARM, SortieAction.DONE)
_ACTION_CODES = {action: code for code, action in enumerate(_ACTIONS) if action is not None}
#: where a sortie is: waiting for take-off, for the mission, in it, for the landing, for the
#: disarm, for the end
STAGE_TAKEOFF, STAGE_CLIMB, STAGE_MISSION, STAGE_LANDING, STAGE_DISARM, STAGE_TAIL = range(6)
_STAGES = ('takeoff', 'climb', 'mission', 'landing', 'disarm', 'tail')
#: why a sortie failed (:func:`sortie_failure_text`; FAILED_CALLER: the caller said why)
(FAILED_NONE, FAILED_TAKEOFF_REFUSED, FAILED_TAKEOFF_ENDED, FAILED_NO_MISSION,
 FAILED_MISSION_ENDED, FAILED_NOT_LANDED, FAILED_LAND_REFUSED, FAILED_DISARM_REFUSED,
 FAILED_CALLER) = range(9)


class SortieSettings(NamedTuple):
    """A :class:`SortiePlan` and the sequencer's times as the steps read them [s].

    ``has_damage_after``: the plan cuts blades ``damage_after_s`` into the mission; ``damage``,
    ``disarm``: the caller can cut blades, disarm.
    """

    mission_s: float
    damage_after_s: float
    has_damage_after: bool
    damage: bool
    disarm: bool
    takeoff_retry_s: float
    phase_timeout_s: float
    retry_s: float
    tail_s: float


def sortie_settings(plan: SortiePlan, damage: bool, disarm: bool, takeoff_retry_s: float,
                    phase_timeout_s: float, retry_s: float, tail_s: float) -> SortieSettings:
    """``plan`` and the sequencer's options as :class:`SortieSettings`."""
    after = plan.damage_after_s
    return SortieSettings(float(plan.mission_s), 0.0 if after is None else float(after),
                          after is not None, bool(damage), bool(disarm), float(takeoff_retry_s),
                          float(phase_timeout_s), float(retry_s), float(tail_s))


class SortieMemory(NamedTuple):
    """Where a sortie is, as plain data (:func:`sortie_next_step`, :func:`sortie_result_step`).

    ``stage`` (``STAGE_*``) entered at ``since_s`` [s] (``has_since``: the clock started), the
    last take-off try [s], whether the damage was done, whether the sortie is over, and why it
    failed (``FAILED_*``; ``failed_phase`` the phase code it names).
    """

    stage: int
    since_s: float
    has_since: bool
    last_try_s: float
    damaged: bool
    finished: bool
    failed: int
    failed_phase: int


@jitable
def sortie_memory(s: SortieSettings) -> SortieMemory:
    """Before the take-off."""
    return SortieMemory(STAGE_TAKEOFF, 0.0, False, -math.inf,
                        not s.has_damage_after or not s.damage, False, FAILED_NONE,
                        PHASE_UNKNOWN)


@jitable
def sortie_next_step(m: SortieMemory, s: SortieSettings, t_s: float, phase: int
                     ) -> tuple[SortieMemory, int]:
    """The action due at ``t_s`` [s] in ``phase`` (a ``PHASE_*`` code): (memory, ``ACTION_*``).

    Take-off every ``retry_s`` until it is accepted, for ``takeoff_retry_s``; in the mission
    the goal, the damage ``damage_after_s`` into it, the landing after ``mission_s``; landed,
    the disarm, then done ``tail_s`` later. A phase that does not come within
    ``phase_timeout_s`` ends the sortie.
    """
    stage, since, last_try, damaged = m.stage, m.since_s, m.last_try_s, m.damaged
    finished, failed, failed_phase = m.finished, m.failed, m.failed_phase
    if not m.has_since:
        since = t_s
    waited = t_s - since
    action = ACTION_NONE
    if finished:
        pass
    elif stage == STAGE_TAKEOFF:
        if waited > s.takeoff_retry_s:
            failed, finished, action = FAILED_TAKEOFF_REFUSED, True, ACTION_DONE
        elif t_s - last_try >= s.retry_s:
            last_try, action = t_s, ACTION_TAKEOFF
    elif stage == STAGE_CLIMB:
        if phase == PHASE_MISSION:
            stage, since, action = STAGE_MISSION, t_s, ACTION_GOAL
        elif phase == PHASE_ABORT or phase == PHASE_LANDED:
            failed, failed_phase, stage, since = FAILED_TAKEOFF_ENDED, phase, STAGE_LANDING, t_s
        elif waited > s.phase_timeout_s:
            failed, finished, action = FAILED_NO_MISSION, True, ACTION_DONE
    elif stage == STAGE_MISSION:
        if phase != PHASE_MISSION:
            failed, failed_phase, stage, since = FAILED_MISSION_ENDED, phase, STAGE_LANDING, t_s
        elif not damaged and s.has_damage_after and waited >= s.damage_after_s:
            damaged, action = True, ACTION_DAMAGE
        elif waited >= s.mission_s:
            action = ACTION_LAND
    elif stage == STAGE_LANDING:
        if phase == PHASE_LANDED:
            stage, since = (STAGE_DISARM if s.disarm else STAGE_TAIL), t_s
            if s.disarm:
                action = ACTION_DISARM
        elif waited > s.phase_timeout_s:
            failed, finished, action = FAILED_NOT_LANDED, True, ACTION_DONE
    elif stage == STAGE_TAIL and waited >= s.tail_s:
        finished, action = True, ACTION_DONE
    return SortieMemory(stage, since, True, last_try, damaged, finished, failed,
                        failed_phase), action


@jitable
def sortie_result_step(m: SortieMemory, s: SortieSettings, t_s: float, action: int, ok: bool
                       ) -> SortieMemory:
    """How ``action`` (``ACTION_*``) went at ``t_s`` [s]: the memory after it."""
    stage, since, has_since = m.stage, m.since_s, m.has_since
    finished, failed = m.finished, m.failed
    if action == ACTION_TAKEOFF and ok:
        stage, since, has_since = STAGE_CLIMB, t_s, True
    elif action == ACTION_LAND:
        if ok:
            stage, since, has_since = STAGE_LANDING, t_s, True
        else:
            failed, finished = FAILED_LAND_REFUSED, True
    elif action == ACTION_DISARM:
        if not ok:
            failed = FAILED_DISARM_REFUSED
        stage, since, has_since = STAGE_TAIL, t_s, True
    return SortieMemory(stage, since, has_since, m.last_try_s, m.damaged, finished, failed,
                        m.failed_phase)


def sortie_failure_text(m: SortieMemory, s: SortieSettings, answer: str = '',
                        phase_word: str = '') -> str | None:
    """Why the sortie of ``m`` failed (None: it did not).

    ``answer`` the refusal's text of a refused landing or disarm, ``phase_word`` the phase
    named by a phase code the steps do not know (PHASE_UNKNOWN).
    """
    phase = _PHASES[m.failed_phase].value if m.failed_phase >= 0 else phase_word
    return {FAILED_NONE: None,
            FAILED_TAKEOFF_REFUSED: f'take-off refused for {s.takeoff_retry_s:.0f} s',
            FAILED_TAKEOFF_ENDED: f'take-off ended in {phase}',
            FAILED_NO_MISSION: f'no mission phase after {s.phase_timeout_s:.0f} s',
            FAILED_MISSION_ENDED: f'the mission ended in {phase}',
            FAILED_NOT_LANDED: f'not landed after {s.phase_timeout_s:.0f} s',
            FAILED_LAND_REFUSED: f'landing refused: {answer}',
            FAILED_DISARM_REFUSED: f'disarm refused: {answer}',
            FAILED_CALLER: answer}[m.failed]


def phase_of(code: int) -> Phase:
    """The :class:`Phase` of a ``PHASE_*`` code."""
    return _PHASES[code]


def phase_code(phase: str) -> int:
    """A :class:`Phase` value (or member) as its ``PHASE_*`` code; PHASE_UNKNOWN for others."""
    return _PHASE_CODES.get(str(phase), PHASE_UNKNOWN)


class SortieSequencer:
    """A :class:`SortiePlan` against the phases, the same for fts-bringup and fts-sim.

    :meth:`next` says, from the clock [s] and the phase, what to do now (None: nothing); the
    caller does it (a service call, or the runner's own call) and reports with :meth:`result`.
    Take-off is retried every ``retry_s`` while refused (no state yet) for ``takeoff_retry_s``;
    once in mission the goal goes out, the damage ``damage_after_s`` into it (``damage``: the
    caller can cut blades), landing after ``mission_s``; landed, a disarm (``disarm``), then
    :data:`SortieAction.DONE` ``tail_s`` later. ``failed`` says why a sortie did not end
    landed as planned (refused, aborted, a phase not reached within ``phase_timeout_s``). The
    memory is a :class:`SortieMemory` advanced by :func:`sortie_next_step` and
    :func:`sortie_result_step`; the texts are the class's own.
    """

    def __init__(self, plan: SortiePlan, *, damage: bool, disarm: bool,
                 takeoff_retry_s: float = 30.0, phase_timeout_s: float = 90.0,
                 retry_s: float = 0.5, tail_s: float = 1.0) -> None:
        self.plan = plan
        self.damage, self.disarm = damage, disarm
        self.takeoff_retry_s, self.phase_timeout_s = takeoff_retry_s, phase_timeout_s
        self.retry_s, self.tail_s = retry_s, tail_s
        self.settings = sortie_settings(plan, damage, disarm, takeoff_retry_s, phase_timeout_s,
                                        retry_s, tail_s)
        self.memory = sortie_memory(self.settings)
        self._answer = ''  # the refusal of a landing or disarm, or the caller's reason
        self._phase_word = ''  # the phase of a failure, where the steps have no code for it

    @property
    def stage(self) -> str:
        """Where the sortie is (``takeoff``, ``climb``, ``mission``, ``landing``, ...)."""
        return _STAGES[self.memory.stage]

    @property
    def finished(self) -> bool:
        """Whether the sortie is over."""
        return self.memory.finished

    @property
    def failed(self) -> str | None:
        """Why the sortie did not end landed as planned, or None."""
        return sortie_failure_text(self.memory, self.settings, self._answer, self._phase_word)

    @failed.setter
    def failed(self, why: str | None) -> None:
        self._answer = why or ''
        self.memory = self.memory._replace(failed=FAILED_NONE if why is None else FAILED_CALLER)

    def next(self, t_s: float, phase: str) -> SortieAction | None:
        """The action due at ``t_s`` in ``phase`` (a :class:`Phase` value), or None."""
        was = self.memory
        self.memory, action = sortie_next_step(was, self.settings, float(t_s), phase_code(phase))
        m = self.memory
        if m.stage != was.stage and m.failed == FAILED_MISSION_ENDED and \
                m.failed_phase == PHASE_UNKNOWN:
            self._phase_word = str(phase)
        return _ACTIONS[action]

    def result(self, t_s: float, action: SortieAction, ok: bool, text: str = '') -> None:
        """How ``action`` went (``text``: the answer or the refusal)."""
        if not ok and action in (SortieAction.LAND, SortieAction.DISARM):
            self._answer = text
        self.memory = sortie_result_step(self.memory, self.settings, float(t_s),
                                         _ACTION_CODES[action], bool(ok))
