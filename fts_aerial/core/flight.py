"""The flight phases: take-off with the payload on the floor, the mission, landing, abort.

What the controller flies, phase by phase (docs/flight.md). :class:`FlightPhases` is fed, every
control period, the estimated vehicle state (world ENU position [m], velocity [m/s]), the cable
status (:class:`CableStatus`: the measured cable length |gamma_p - gamma| [m] and the payload
position, or None while the payload is not seen), whether the vehicle is armed and in offboard,
and the caller's clock ``t_s`` [s] (the node's ``time.monotonic()``, a test's simulated time).
It answers with a :class:`FlightCommand`: the setpoint for the controller (a ramp at the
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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from enum import StrEnum
from typing import Any, Callable, Sequence

from fts_aerial.core import vec3
from fts_aerial.core.controllers import ControlStep
from fts_aerial.core.params import Fields, ParamsError
from fts_aerial.core.vec3 import Vec3

__all__ = ['Phase', 'Step', 'CableStatus', 'FlightCommand', 'FlightParams', 'FLIGHT_DEFAULTS',
           'flight_params_from_fields', 'payload_position', 'FlightPhases', 'AIRBORNE',
           'THRUST_CUT_STEPS', 'supervise_phase', 'cut_thrust_step', 'SortiePlan',
           'sortie_from_fields', 'SortieAction', 'SortieSequencer']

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
        lowest = _lowest_takeoff_height(params, cable_length_m)
        if params.takeoff_height_m < lowest:
            raise ParamsError(f.source, f.key('takeoff_height_m'), f'must be at least '
                              f'{lowest:g} m (the payload off the floor), got '
                              f'{params.takeoff_height_m:g}')
    return params


def _lowest_takeoff_height(p: FlightParams, cable_length_m: float) -> float:
    """The lowest take-off height above the floor that lifts the payload clear [m]."""
    return cable_length_m + 2.0 * p.payload_floor_tolerance_m + p.position_tolerance_m


def _no_event(level: str, text: str) -> None:
    pass


def _horizontal(a: Vec3, b: Vec3) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


class FlightPhases:
    """The flight-phase supervisor (module docstring; docs/flight.md).

    ``cable_length_m`` is l; ``max_height_m`` the highest setpoint allowed (the geofence's
    top, world z). ``on_event(level, text)`` is told of every phase change and refusal
    (``info``, ``warning`` or ``error``), as :class:`~fts_aerial.core.supervisor.Supervisor`
    tells its events.
    """

    def __init__(self, params: FlightParams, *, cable_length_m: float,
                 max_height_m: float = math.inf,
                 on_event: Callable[[str, str], None] = _no_event) -> None:
        self.params = params
        self.cable_length_m = float(cable_length_m)
        self.max_height_m = float(max_height_m)
        self._event = on_event
        self.phase = Phase.IDLE
        self.step = Step.GROUND
        self.refusals = 0
        self.last: FlightCommand | None = None
        self._t: float | None = None
        self._position: Vec3 | None = None
        self._velocity: Vec3 = vec3.ZERO
        self._cable: CableStatus | None = None
        self._armed = False
        self._setpoint: Vec3 = vec3.ZERO
        self._takeoff_z = params.floor_z_m + params.takeoff_height_m
        self._slack_z = params.floor_z_m + params.slack_hover_height_m
        self._target: Vec3 = vec3.ZERO
        self._aside_z = 0.0
        self._goal: Vec3 | None = None
        self._wait_since: float | None = None
        self._wait_target: Vec3 = vec3.ZERO  # where the setpoint stopped
        self._abort_aside = False  # the abort has stepped aside from the payload
        self._timeout_told = False

    # commands ---------------------------------------------------------------------------------
    def height_refusal(self, height_m: float) -> str | None:
        """Why a take-off height above the floor [m] cannot be flown, or None."""
        p = self.params
        lowest = _lowest_takeoff_height(p, self.cable_length_m)
        if not math.isfinite(height_m):
            return f'height {height_m} m is not finite'
        if height_m < lowest:
            return f'height {height_m:g} m is below {lowest:g} m (the payload would not ' \
                   'leave the floor)'
        if p.floor_z_m + height_m > self.max_height_m:
            return f'height {height_m:g} m is above the geofence (z <= {self.max_height_m:g} m)'
        return None

    def takeoff(self, t_s: float, height_m: float | None = None) -> str | None:
        """Start ``takeoff`` to ``height_m`` above the floor (default: the parameter's).

        None if accepted, else the one-line reason.
        """
        p = self.params
        height = p.takeoff_height_m if height_m is None else float(height_m)
        why, slack_z = None, 0.0
        if self.phase is not Phase.IDLE:
            why = f'phase is {self.phase}'
        elif not self._armed:
            why = 'vehicle not armed and in offboard'
        elif self._t is None or self._position is None or t_s - self._t > p.state_timeout_s:
            why = 'no fresh state' if self._t is None else \
                f'no fresh state (the last is {t_s - self._t:.2f} s old)'
        elif self._cable is None:
            why = 'payload not seen'
        else:
            why = self.height_refusal(height)
            if why is None:
                slack_z, why = self._slack_climb_height(self._position, self._cable)
        if why is not None:
            return self._refuse(f'takeoff refused: {why}')
        assert self._position is not None
        self._takeoff_z = p.floor_z_m + height
        self._slack_z = slack_z
        self._setpoint = self._position
        self._goal = None
        self._enter(t_s, Phase.TAKEOFF, Step.CLIMB_SLACK,
                    f'to {height:g} m, over the payload at {self._slack_z:.2f} m first')
        return None

    def land(self, t_s: float) -> str | None:
        """Start ``landing`` (in mission or takeoff): None if accepted, else the reason."""
        if self.phase not in (Phase.MISSION, Phase.TAKEOFF):
            return self._refuse(f'land refused: phase is {self.phase} (land only in mission '
                                'or takeoff)')
        self._enter(t_s, Phase.LANDING, Step.LOWER, 'lowering the payload')
        return None

    def abort(self, t_s: float, why: str = 'commanded') -> str | None:
        """Start ``abort`` (in takeoff, mission, landing): None if accepted, else the reason."""
        if self.phase is Phase.ABORT:
            return self._refuse('abort refused: phase is abort (already aborting)')
        if self.phase not in AIRBORNE:
            return self._refuse(f'abort refused: phase is {self.phase} (abort only in flight)')
        if self._position is not None:
            self._setpoint = self._position  # descend from where the vehicle is
        self._abort_aside = False
        self._enter(t_s, Phase.ABORT, Step.DESCEND, why,
                    level='info' if why == 'commanded' else 'error')
        return None

    def goal_refusal(self) -> str | None:
        """Why a goal is refused in this phase, or None (goals only in mission)."""
        if self.phase is Phase.MISSION:
            return None
        return f'goal refused: phase is {self.phase} (goals only in mission)'

    def set_goal(self, goal_m: Sequence[float]) -> str | None:
        """A checked goal gamma_d (world, m) for the mission: None if taken, else the reason."""
        why = self.goal_refusal()
        if why is not None:
            return self._refuse(why)
        self._goal = vec3.vec(goal_m)
        return None

    def _refuse(self, why: str) -> str:
        self.refusals += 1
        self._event('warning', why)
        return why

    # the control period ---------------------------------------------------------------------
    def update(self, t_s: float, position_m: Sequence[float], velocity_m_s: Sequence[float],
               cable: CableStatus | None, armed_offboard: bool) -> FlightCommand:
        """One control period: the command of the phase (see the module docstring)."""
        dt = 0.0 if self._t is None else min(max(t_s - self._t, 0.0), MAX_RAMP_DT_S)
        self._t = t_s
        self._position = vec3.vec(position_m)
        self._velocity = vec3.vec(velocity_m_s)
        self._cable = cable
        self._armed = bool(armed_offboard)
        if self.phase in AIRBORNE and self.step is not Step.CUT and not self._armed:
            if self.phase is not Phase.ABORT:
                self.abort(t_s, 'the vehicle is no longer armed and in offboard')
        handler = {Phase.IDLE: self._on_ground, Phase.LANDED: self._on_ground,
                   Phase.TAKEOFF: self._takeoff_step, Phase.MISSION: self._mission_step,
                   Phase.LANDING: self._landing_step, Phase.ABORT: self._abort_step}
        handler[self.phase](t_s, dt)
        cut = self.step in THRUST_CUT_STEPS
        self.last = FlightCommand(self.phase, self.step, self._setpoint,
                                  swing_feedback=not cut and self._taut_and_lifted(),
                                  cut_thrust=cut)
        return self.last

    def _on_ground(self, t_s: float, dt: float) -> None:
        assert self._position is not None
        self._setpoint = self._position

    def _takeoff_step(self, t_s: float, dt: float) -> None:
        p = self.params
        cable = self._cable
        sp = self._setpoint
        if self.step is Step.CLIMB_SLACK:
            if self._ramp((sp[0], sp[1], self._slack_z), p.horizontal_speed_m_s,
                          p.climb_speed_m_s, dt, t_s) and self._near(sp):
                self._next(t_s, Step.OVER_PAYLOAD)
        elif self.step is Step.OVER_PAYLOAD:
            if cable is None:
                self._ramp(sp, 0.0, 0.0, dt, t_s)  # hold until the payload is seen again
            else:
                target = (cable.payload_position_m[0], cable.payload_position_m[1], sp[2])
                if self._ramp(target, p.horizontal_speed_m_s, p.climb_speed_m_s, dt, t_s) and \
                        self._near(self._setpoint) and \
                        _horizontal(self._here(), cable.payload_position_m) \
                        <= p.position_tolerance_m:
                    self._next(t_s, Step.LIFT)
        elif self.step is Step.LIFT:
            if self._taut_and_lifted():
                self._next(t_s, Step.CLIMB)
            elif cable is None:
                self._ramp(sp, 0.0, 0.0, dt, t_s)
            else:
                self._ramp((sp[0], sp[1], self._takeoff_z), p.horizontal_speed_m_s,
                           p.lift_speed_m_s, dt, t_s)
        elif self.step is Step.CLIMB:
            if self._ramp((sp[0], sp[1], self._takeoff_z), p.horizontal_speed_m_s,
                          p.climb_speed_m_s, dt, t_s) and self._near(self._setpoint):
                self._enter(t_s, Phase.MISSION, Step.GOALS, 'at the take-off height')
        self._check_wait(t_s)

    def _mission_step(self, t_s: float, dt: float) -> None:
        if self._goal is not None:
            self._setpoint = self._goal  # the mission's goals, as the controller takes them

    def _landing_step(self, t_s: float, dt: float) -> None:
        p = self.params
        cable = self._cable
        sp = self._setpoint
        if self.step is Step.LOWER:
            if cable is not None and self._payload_rests(cable):
                self._start_aside(cable)
                self._next(t_s, Step.ASIDE)
            elif cable is None:
                self._ramp(sp, 0.0, 0.0, dt, t_s)  # hold until the payload is seen again
            else:
                self._ramp((sp[0], sp[1], self._slack_z_floor()), p.horizontal_speed_m_s,
                           p.descent_speed_m_s, dt, t_s)
        elif self.step is Step.ASIDE:
            if sp[2] > self._aside_z + 1e-9:  # first down to where the offset keeps it slack
                self._ramp((sp[0], sp[1], self._aside_z), p.horizontal_speed_m_s,
                           p.descent_speed_m_s, dt, t_s)
            elif self._ramp(self._target, p.horizontal_speed_m_s, p.descent_speed_m_s, dt,
                            t_s) and self._near(self._target):
                self._next(t_s, Step.DESCEND)
        elif self.step is Step.DESCEND:
            self._descend(t_s, dt, p.descent_speed_m_s)
        elif self.step is Step.CUT:
            self._settle(t_s)
        self._check_wait(t_s)

    def _abort_step(self, t_s: float, dt: float) -> None:
        p = self.params
        cable = self._cable
        speed = p.abort_descent_speed_m_s
        if self.step is Step.DESCEND:
            if cable is not None and not self._abort_aside and self._payload_rests(cable) and \
                    _horizontal(self._here(), cable.payload_position_m) < p.landing_offset_m:
                # the payload came down under the vehicle: not onto it, aside first
                self._abort_aside = True
                self._start_aside(cable)
                self._next(t_s, Step.ASIDE)
            else:
                self._descend(t_s, dt, speed)
        elif self.step is Step.ASIDE:
            sp = self._setpoint
            if sp[2] > self._aside_z + 1e-9:
                self._ramp((sp[0], sp[1], self._aside_z), p.horizontal_speed_m_s, speed, dt,
                           t_s)
            elif self._ramp(self._target, p.horizontal_speed_m_s, speed, dt, t_s) and \
                    self._near(self._target):
                self._next(t_s, Step.DESCEND)
        elif self.step is Step.CUT:
            self._settle(t_s)
        self._check_wait(t_s)

    def _descend(self, t_s: float, dt: float, speed: float) -> None:
        p = self.params
        rest_z = p.floor_z_m + p.vehicle_rest_height_m
        sp = self._setpoint
        reached = self._ramp((sp[0], sp[1], rest_z), p.horizontal_speed_m_s, speed, dt, t_s)
        if reached and self._here()[2] <= rest_z + p.touchdown_tolerance_m:
            self._next(t_s, Step.CUT)

    def _settle(self, t_s: float) -> None:
        if vec3.norm(self._velocity) < REST_SPEED_M_S:
            self._enter(t_s, Phase.LANDED, Step.GROUND, 'thrust cut, vehicle at rest')

    def _start_aside(self, cable: CableStatus) -> None:
        """The touchdown point: ``landing_offset_m`` from the payload, away from it."""
        p = self.params
        payload = cable.payload_position_m
        here = self._here()
        dx, dy = here[0] - payload[0], here[1] - payload[1]
        dist = math.hypot(dx, dy)
        ux, uy = (dx / dist, dy / dist) if dist > 0.01 else (1.0, 0.0)
        reach = self.cable_length_m - 2.0 * p.taut_tolerance_m
        rise = math.sqrt(max(reach * reach - p.landing_offset_m ** 2, 0.0))
        self._aside_z = max(min(self._setpoint[2], payload[2] + rise),
                            p.floor_z_m + p.vehicle_rest_height_m)
        self._target = (payload[0] + p.landing_offset_m * ux,
                        payload[1] + p.landing_offset_m * uy, self._aside_z)

    # conditions -------------------------------------------------------------------------------
    def _here(self) -> Vec3:
        assert self._position is not None
        return self._position

    def _near(self, point: Vec3) -> bool:
        return vec3.norm(vec3.sub(self._here(), point)) <= self.params.position_tolerance_m

    def _taut_and_lifted(self) -> bool:
        c, p = self._cable, self.params
        return c is not None and c.length_m >= self.cable_length_m - p.taut_tolerance_m and \
            c.payload_position_m[2] > p.floor_z_m + p.payload_floor_tolerance_m

    def _payload_rests(self, c: CableStatus) -> bool:
        p = self.params
        return c.length_m < self.cable_length_m - p.taut_tolerance_m and \
            c.payload_position_m[2] <= p.floor_z_m + p.payload_floor_tolerance_m

    def _slack_z_floor(self) -> float:
        """The lowest setpoint of the lowering: the slack hover height."""
        return self.params.floor_z_m + self.params.slack_hover_height_m

    def _slack_climb_height(self, position: Vec3, cable: CableStatus
                            ) -> tuple[float, str | None]:
        """The first climb's height: the slack hover height, lower if the cable would tighten."""
        p = self.params
        payload = cable.payload_position_m
        reach = self.cable_length_m - 2.0 * p.taut_tolerance_m
        aside = _horizontal(position, payload)
        if aside >= reach:
            return 0.0, f'payload {aside:.2f} m aside: the cable would come taut before the ' \
                        f'vehicle is over it (needs < {reach:.2f} m)'
        z = min(p.floor_z_m + p.slack_hover_height_m,
                payload[2] + math.sqrt(reach * reach - aside * aside))
        lowest = p.floor_z_m + p.vehicle_rest_height_m + 2.0 * p.position_tolerance_m
        if z < lowest:
            return 0.0, f'payload {aside:.2f} m aside: the cable would come taut below ' \
                        f'{lowest:.2f} m'
        return z, None

    # setpoint ramp and waits ----------------------------------------------------------------
    def _ramp(self, target: Vec3, speed_xy: float, speed_z: float, dt: float,
              t_s: float) -> bool:
        """Move the setpoint towards ``target`` (horizontal, vertical speeds); True once there."""
        sp = self._setpoint
        dx, dy, dz = target[0] - sp[0], target[1] - sp[1], target[2] - sp[2]
        dist = math.hypot(dx, dy)
        step = speed_xy * dt
        if dist > step:
            x, y = sp[0] + dx * step / dist, sp[1] + dy * step / dist
        else:
            x, y = target[0], target[1]
        step = speed_z * dt
        z = target[2] if abs(dz) <= step else sp[2] + math.copysign(step, dz)
        self._setpoint = (x, y, z)
        reached = self._setpoint == target
        if reached and self._wait_since is None:
            self._wait_since, self._wait_target = t_s, target
        elif not reached and self._wait_since is not None and \
                vec3.norm(vec3.sub(target, self._wait_target)) > \
                0.1 * self.params.position_tolerance_m:
            # a target that only jitters (the payload's measured position) keeps the wait on
            self._wait_since = None
        return reached

    def _check_wait(self, t_s: float) -> None:
        """A step whose setpoint stopped ``condition_timeout_s`` ago without its condition."""
        if self._wait_since is None or \
                t_s - self._wait_since <= self.params.condition_timeout_s:
            return
        what = f'{self.phase}: {self.step} not done {self.params.condition_timeout_s:g} s ' \
               'after the setpoint stopped'
        if self.phase is Phase.ABORT and self.step is Step.DESCEND and \
                vec3.norm(self._velocity) < REST_SPEED_M_S:
            rest_z = self.params.floor_z_m + self.params.vehicle_rest_height_m
            above = self._here()[2] - rest_z
            if above <= CUT_HEIGHT_M:
                self._event('warning', f'{what}: the vehicle stands {above:.2f} m above its '
                            'resting height, on something: thrust cut')
                self._next(t_s, Step.CUT)
                return
            if not self._timeout_told:  # hovering: a cut from there would drop it
                self._event('error', f'{what}: the vehicle hovers {above:.2f} m above its '
                            'resting height and does not come down: holding; land it by '
                            'hand or by its own failsafe')
                self._timeout_told = True
            return
        if self.phase is Phase.ABORT or self.step is Step.CUT:
            if not self._timeout_told:
                self._event('warning', what)
                self._timeout_told = True
            return
        self.abort(t_s, what)

    def _next(self, t_s: float, step: Step) -> None:
        self.step = step
        self._wait_since = None
        self._timeout_told = False
        self._event('info', f'flight phase {self.phase}: {step}')

    def _enter(self, t_s: float, phase: Phase, step: Step, why: str, *,
               level: str = 'info') -> None:
        old = self.phase
        self.phase, self.step = phase, step
        self._wait_since = None
        self._timeout_told = False
        self._event(level, f'flight phase {old} -> {phase} ({why})')

    # reporting --------------------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        """Diagnostics values: phase, step, setpoint, refusals."""
        return {'phase': self.phase.value, 'flight_step': self.step.value,
                'flight_setpoint_m': [round(v, 4) for v in self._setpoint],
                'flight_refusals': self.refusals}


# -- the phases around the Supervisor, and a sortie plan ----------------------------------------
def supervise_phase(flight: FlightPhases, supervisor: Any, t_s: float, state: Any,
                    swing: tuple[int, tuple[float, float], tuple[float, float]] | None,
                    cable_length_m: float | None, armed_offboard: bool) -> FlightCommand:
    """One control period of the phases in front of a :class:`Supervisor` (node and runner).

    ``state``: the estimated :class:`~fts_aerial.core.plant.StateFloats`; ``swing``: the last
    (stamp [ns], Theta, Theta') with the measured cable length, None when not fresh. The
    phases get the cable status (the payload at gamma + |d| p(Theta)); the supervisor gets the
    swing with the cable taut and the payload off the floor, zero swing otherwise, and the
    phase's setpoint as its goal. The caller then runs ``supervisor.on_state`` and, where the
    command says ``cut_thrust``, sends :func:`cut_thrust_step` instead of the control law.
    """
    cable = None
    if swing is not None and cable_length_m is not None:
        cable = CableStatus(cable_length_m,
                            payload_position(state.position, swing[1], cable_length_m))
    cmd = flight.update(t_s, state.position, state.velocity, cable, armed_offboard)
    if swing is not None:
        if cmd.swing_feedback:
            supervisor.on_swing(*swing)
        else:
            supervisor.on_swing(swing[0], (0.0, 0.0), (0.0, 0.0))
    supervisor.goal = cmd.setpoint_m
    return cmd


def cut_thrust_step(state: Any, cmd: FlightCommand) -> ControlStep:
    """The level zero-thrust command at the state's yaw (thrust cut, on the ground)."""
    return ControlStep(thrust_n=0.0, torque_nm=vec3.ZERO,
                       rotation_desired=vec3.rot_z(vec3.yaw_of(state.rotation)),
                       angular_velocity_desired=vec3.ZERO, virtual_goal_m=cmd.setpoint_m,
                       force_disturbance_hat_n=vec3.ZERO, torque_disturbance_hat_nm=vec3.ZERO,
                       f_gamma_n=vec3.ZERO)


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


class SortieSequencer:
    """A :class:`SortiePlan` against the phases, the same for fts-bringup and fts-sim.

    :meth:`next` says, from the clock [s] and the phase, what to do now (None: nothing); the
    caller does it (a service call, or the runner's own call) and reports with :meth:`result`.
    Take-off is retried every ``retry_s`` while refused (no state yet) for ``takeoff_retry_s``;
    once in mission the goal goes out, the damage ``damage_after_s`` into it (``damage``: the
    caller can cut blades), landing after ``mission_s``; landed, a disarm (``disarm``), then
    :data:`SortieAction.DONE` ``tail_s`` later. ``failed`` says why a sortie did not end
    landed as planned (refused, aborted, a phase not reached within ``phase_timeout_s``).
    """

    def __init__(self, plan: SortiePlan, *, damage: bool, disarm: bool,
                 takeoff_retry_s: float = 30.0, phase_timeout_s: float = 90.0,
                 retry_s: float = 0.5, tail_s: float = 1.0) -> None:
        self.plan = plan
        self.damage, self.disarm = damage, disarm
        self.takeoff_retry_s, self.phase_timeout_s = takeoff_retry_s, phase_timeout_s
        self.retry_s, self.tail_s = retry_s, tail_s
        self.stage = 'takeoff'
        self.failed: str | None = None
        self.finished = False
        self._since: float | None = None
        self._last_try = -math.inf
        self._damaged = plan.damage_after_s is None or not damage

    def _enter(self, t_s: float, stage: str) -> None:
        self.stage, self._since = stage, t_s

    def next(self, t_s: float, phase: str) -> SortieAction | None:
        """The action due at ``t_s`` in ``phase`` (a :class:`Phase` value), or None."""
        if self._since is None:
            self._since = t_s
        waited = t_s - self._since
        if self.finished:
            return None
        if self.stage == 'takeoff':
            if waited > self.takeoff_retry_s:
                return self._finish(t_s, 'take-off refused for '
                                    f'{self.takeoff_retry_s:.0f} s')
            if t_s - self._last_try >= self.retry_s:
                self._last_try = t_s
                return SortieAction.TAKEOFF
        elif self.stage == 'climb':
            if phase == Phase.MISSION:
                self._enter(t_s, 'mission')
                return SortieAction.GOAL
            if phase in (Phase.ABORT, Phase.LANDED):
                self.failed = f'take-off ended in {phase}'
                self._enter(t_s, 'landing')
            elif waited > self.phase_timeout_s:
                return self._finish(t_s, f'no mission phase after {self.phase_timeout_s:.0f} s')
        elif self.stage == 'mission':
            if phase != Phase.MISSION:
                self.failed = f'the mission ended in {phase}'
                self._enter(t_s, 'landing')
            elif not self._damaged and self.plan.damage_after_s is not None and \
                    waited >= self.plan.damage_after_s:
                self._damaged = True
                return SortieAction.DAMAGE
            elif waited >= self.plan.mission_s:
                return SortieAction.LAND
        elif self.stage == 'landing':
            if phase == Phase.LANDED:
                self._enter(t_s, 'disarm' if self.disarm else 'tail')
                if self.disarm:
                    return SortieAction.DISARM
            elif waited > self.phase_timeout_s:
                return self._finish(t_s, f'not landed after {self.phase_timeout_s:.0f} s')
        elif self.stage == 'tail' and waited >= self.tail_s:
            self.finished = True
            return SortieAction.DONE
        return None

    def _finish(self, t_s: float, why: str) -> SortieAction:
        self.failed = why
        self.finished = True
        return SortieAction.DONE

    def result(self, t_s: float, action: SortieAction, ok: bool, text: str = '') -> None:
        """How ``action`` went (``text``: the answer or the refusal)."""
        if action is SortieAction.TAKEOFF and ok:
            self._enter(t_s, 'climb')
        elif action is SortieAction.LAND:
            if ok:
                self._enter(t_s, 'landing')
            else:
                self.failed = f'landing refused: {text}'
                self.finished = True
        elif action is SortieAction.DISARM:
            if not ok:
                self.failed = f'disarm refused: {text}'
            self._enter(t_s, 'tail')
