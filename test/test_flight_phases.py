"""The flight phases (fts_aerial.core.flight) against a closed-form vehicle and payload, no DDS.

The vehicle follows the setpoint as a first-order lag (time constant TAU) and rests on the floor
at its resting height; with the thrust cut it drops to the floor. The payload is a point on a
cable of length l: with the cable slack it lies where it is (falling to the floor if in the
air); taut and with the vehicle above l it hangs straight below the vehicle (quasi-static); taut
with the vehicle lower it is dragged along the floor at the cable's length (what the phases must
never cause).
"""

from __future__ import annotations

import math
import random
import time
from types import SimpleNamespace

import numpy as np
import pytest

from fts_aerial.core.estimator import swing_from_positions
from fts_aerial.core.fence import (FENCE_INSIDE, FENCE_NON_FINITE, FENCE_OUTSIDE, fence_check,
                                   fence_clamp)
from fts_aerial.core.flight import (
    ACTION_GOAL, ACTION_LAND, ACTION_NONE, ACTION_TAKEOFF, _PHASES, CableStatus,
    FLIGHT_DEFAULTS, FlightMemory, FlightParams, FlightPhases, Phase, Step, flight_abort_step,
    flight_cuts_thrust,
    flight_goal_step, flight_land_step, flight_memory, flight_params_from_fields,
    flight_swing_feedback, flight_takeoff_step, flight_update_step, payload_position, phase_code,
    sortie_memory, sortie_next_step, sortie_result_step, supervise_phase)
from fts_aerial.core.params import Fields, ParamsError

L = 0.5  # cable length [m]
DT = 0.01  # control period [s]
TAU = 0.15  # the vehicle's lag behind the setpoint [s]
PARAMS = FlightParams(enabled=True)
REST = PARAMS.floor_z_m + PARAMS.vehicle_rest_height_m


def _horizontal(a, b) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


class World:
    """The vehicle, the payload and the flight phases, stepped at the control period."""

    def __init__(self, params: FlightParams = PARAMS, *, vehicle=(0.0, 0.0, REST),
                 payload=(0.3, 0.1, 0.0), armed: bool = True, max_height_m=math.inf) -> None:
        self.events: list[tuple[str, str]] = []
        self.fp = FlightPhases(params, cable_length_m=L, max_height_m=max_height_m,
                               on_event=lambda level, text: self.events.append((level, text)))
        self.params = params
        self.t = 0.0
        self.x = list(vehicle)
        self.v = [0.0, 0.0, 0.0]
        self.p = list(payload)
        self.armed = armed
        self.seen = True
        self.dragged_m = 0.0  # horizontal payload travel along the floor
        self.log: list[dict] = []
        self.cmd = self.update()

    def cable(self) -> CableStatus | None:
        if not self.seen:
            return None
        length = math.dist(self.x, self.p)
        return CableStatus(length, tuple(self.p))

    def update(self):
        self.cmd = self.fp.update(self.t, self.x, self.v, self.cable(), self.armed)
        return self.cmd

    def _move_payload(self) -> None:
        floor = self.params.floor_z_m
        if math.dist(self.x, self.p) <= L:
            if self.p[2] > floor:
                self.p[2] = floor  # slack in the air: it falls (taut again before it lands
                #                     only if the vehicle climbs faster than it falls)
            return
        if self.x[2] - L > floor:
            new = [self.x[0], self.x[1], self.x[2] - L]
        else:
            dx, dy = self.p[0] - self.x[0], self.p[1] - self.x[1]
            h = math.hypot(dx, dy)
            r = math.sqrt(max(L * L - (self.x[2] - floor) ** 2, 0.0))
            new = [self.x[0] + dx / h * r, self.x[1] + dy / h * r, floor]
        if self.p[2] <= floor + 1e-12:
            self.dragged_m += _horizontal(new, self.p) if new[2] <= floor + 1e-12 else 0.0
        self.p = new

    def step(self) -> None:
        cmd = self.cmd
        if cmd.cut_thrust:
            self.v = [0.0, 0.0, 0.0]
            self.x[2] = REST
        else:
            self.v = [(s - x) / TAU for s, x in zip(cmd.setpoint_m, self.x)]
            self.x = [x + v * DT for x, v in zip(self.x, self.v)]
            if self.x[2] < REST:
                self.x[2], self.v[2] = REST, 0.0
        self._move_payload()
        self.t += DT
        self.update()
        self.log.append({'t': self.t, 'phase': self.cmd.phase, 'step': self.cmd.step,
                         'sp': self.cmd.setpoint_m, 'x': tuple(self.x), 'p': tuple(self.p),
                         'length': math.dist(self.x, self.p), 'cut': self.cmd.cut_thrust,
                         'swing_feedback': self.cmd.swing_feedback})

    def run_until(self, done, limit_s: float = 120.0) -> None:
        end = self.t + limit_s
        while not done(self):
            assert self.t < end, f'not done in {limit_s} s: {self.fp.phase} {self.fp.step}'
            self.step()

    def run_for(self, seconds: float) -> None:
        end = self.t + seconds
        while self.t < end - 1e-9:
            self.step()


def _in(phase: Phase):
    return lambda w: w.fp.phase is phase


def _phases(log) -> list[Phase]:
    out: list[Phase] = []
    for row in log:
        if not out or out[-1] is not row['phase']:
            out.append(row['phase'])
    return out


def _rates(log, step: Step, axis: int) -> list[float]:
    rows = [r for r in log if r['step'] is step]
    return [(b['sp'][axis] - a['sp'][axis]) / DT for a, b in zip(rows, rows[1:])]


def _airborne(phase: Phase) -> World:
    """A world flown into ``phase`` (takeoff: climbing with the cable slack)."""
    w = World()
    assert w.fp.takeoff(w.t) is None
    if phase is Phase.TAKEOFF:
        w.run_for(0.3)
        return w
    w.run_until(_in(Phase.MISSION))
    if phase is Phase.MISSION:
        return w
    assert w.fp.land(w.t) is None
    w.run_for(0.3)
    assert w.fp.phase is Phase.LANDING
    return w


def _world_in(phase: Phase) -> World:
    if phase is Phase.IDLE:
        return World()
    if phase is Phase.LANDED:
        w = _airborne(Phase.LANDING)
        w.run_until(_in(Phase.LANDED))
        return w
    if phase is Phase.ABORT:
        w = _airborne(Phase.MISSION)
        assert w.fp.abort(w.t) is None
        w.step()
        return w
    return _airborne(phase)


# the whole sortie ------------------------------------------------------------------------------
def test_sortie_takes_off_over_the_payload_and_lands_beside_it():
    w = World()
    assert w.cmd.phase is Phase.IDLE and w.cmd.cut_thrust and not w.cmd.swing_feedback
    assert w.fp.takeoff(w.t) is None
    w.run_until(_in(Phase.MISSION))
    assert w.fp.set_goal((0.5, -0.2, 1.2)) is None
    w.run_for(3.0)
    assert w.fp.land(w.t) is None
    w.run_until(_in(Phase.LANDED))
    w.run_for(1.0)
    log = w.log
    assert _phases(log) == [Phase.TAKEOFF, Phase.MISSION, Phase.LANDING, Phase.LANDED]
    steps = [r['step'] for r in log]
    order = [Step.CLIMB_SLACK, Step.OVER_PAYLOAD, Step.LIFT, Step.CLIMB, Step.GOALS, Step.LOWER,
             Step.ASIDE, Step.DESCEND, Step.CUT, Step.GROUND]
    assert [s for i, s in enumerate(steps) if i == 0 or steps[i - 1] is not s] == order
    # the payload is never dragged: the vehicle is over it before the cable comes taut
    assert w.dragged_m == 0.0
    taut = next(r for r in log if r['length'] >= L - PARAMS.taut_tolerance_m)
    assert _horizontal(taut['x'], taut['p']) < PARAMS.position_tolerance_m + 1e-6
    assert taut['step'] is Step.LIFT
    # the mission flies to the goal, the take-off height before it
    at_goal = [r for r in log if r['step'] is Step.GOALS][-1]
    assert math.dist(at_goal['x'], (0.5, -0.2, 1.2)) < 1e-3
    first_goal = next(r for r in log if r['step'] is Step.GOALS)
    assert first_goal['sp'][2] == pytest.approx(PARAMS.floor_z_m + PARAMS.takeoff_height_m)
    # landing: from the payload's touchdown on, the cable stays slack and the vehicle sets down
    # beside it, the landing offset away
    rows = [r for r in log if r['step'] in (Step.ASIDE, Step.DESCEND, Step.CUT, Step.GROUND)]
    assert max(r['length'] for r in rows) < L - PARAMS.taut_tolerance_m
    touchdown = next(r for r in log if r['step'] is Step.CUT)
    assert touchdown['x'][2] <= REST + PARAMS.touchdown_tolerance_m
    assert _horizontal(touchdown['x'], touchdown['p']) > \
        PARAMS.landing_offset_m - PARAMS.position_tolerance_m
    assert w.cmd.phase is Phase.LANDED and w.cmd.cut_thrust
    # swing feedback only with the cable taut and the payload off the floor
    for r in log:
        if r['swing_feedback']:
            assert r['length'] >= L - PARAMS.taut_tolerance_m
            assert r['p'][2] > PARAMS.floor_z_m + PARAMS.payload_floor_tolerance_m
    assert any(r['swing_feedback'] for r in log if r['step'] is Step.GOALS)
    unloaded = (Step.OVER_PAYLOAD, Step.ASIDE, Step.CUT)
    assert not any(r['swing_feedback'] for r in log if r['step'] in unloaded)
    changes = [text for level, text in w.events if '->' in text]
    assert changes[0].startswith('flight phase idle -> takeoff')
    assert changes[-1].startswith('flight phase landing -> landed')


def test_ramps_move_at_the_configured_speeds():
    w = World()
    w.fp.takeoff(w.t)
    w.run_until(_in(Phase.MISSION))
    w.fp.land(w.t)
    w.run_until(_in(Phase.LANDED))
    p = PARAMS
    for step, axis, speed in [(Step.CLIMB_SLACK, 2, p.climb_speed_m_s),
                              (Step.LIFT, 2, p.lift_speed_m_s),
                              (Step.CLIMB, 2, p.climb_speed_m_s),
                              (Step.LOWER, 2, -p.descent_speed_m_s),
                              (Step.DESCEND, 2, -p.descent_speed_m_s)]:
        rates = _rates(w.log, step, axis)
        assert rates, step
        assert max(abs(r) for r in rates) == pytest.approx(abs(speed), rel=1e-9), step
        # a ramp, not a jump: the speed is held until the last sample of the step
        assert sum(1 for r in rates if r == pytest.approx(speed, rel=1e-9)) >= \
            len(rates) // 2, step
    for step in (Step.OVER_PAYLOAD, Step.ASIDE):
        rows = [r for r in w.log if r['step'] is step]
        speeds = [_horizontal(a['sp'], b['sp']) / DT for a, b in zip(rows, rows[1:])]
        assert max(speeds) == pytest.approx(p.horizontal_speed_m_s, rel=1e-9), step
    # the climb with the cable slack, in closed form: z_sp(t) = z_0 + v t from the take-off
    climb = [r for r in w.log if r['step'] is Step.CLIMB_SLACK]
    t0 = w.log[0]['t'] - DT
    for r in climb[:20]:
        assert r['sp'][2] == pytest.approx(REST + p.climb_speed_m_s * (r['t'] - t0), abs=1e-9)


def test_slack_climb_stays_below_where_the_cable_would_tighten():
    # payload 0.4 m aside: the slack hover height 0.3 m would tighten a 0.5 m cable
    w = World(payload=(0.4, 0.0, 0.0))
    assert w.fp.takeoff(w.t) is None
    w.run_until(_in(Phase.MISSION))
    assert w.dragged_m == 0.0
    reach = L - 2 * PARAMS.taut_tolerance_m
    top = max(r['sp'][2] for r in w.log if r['step'] in (Step.CLIMB_SLACK, Step.OVER_PAYLOAD))
    assert top == pytest.approx(math.sqrt(reach ** 2 - 0.4 ** 2))


def test_takeoff_height_of_the_command():
    w = World(max_height_m=3.0)
    assert w.fp.takeoff(w.t, 2.0) is None
    w.run_until(_in(Phase.MISSION))
    assert w.cmd.setpoint_m[2] == pytest.approx(2.0)


# refusals --------------------------------------------------------------------------------------
ALL = list(Phase)


@pytest.mark.parametrize('phase', ALL)
def test_every_command_refused_where_the_phase_does_not_allow_it(phase):
    w = _world_in(phase)
    assert w.fp.phase is phase
    before = w.fp.refusals
    refused = 0
    if phase is not Phase.MISSION:
        assert w.fp.set_goal((0.0, 0.0, 1.0)) == \
            f'goal refused: phase is {phase} (goals only in mission)'
        assert w.fp.goal_refusal() is not None
        refused += 1
    else:
        assert w.fp.goal_refusal() is None
    if phase is not Phase.IDLE:
        assert w.fp.takeoff(w.t) == f'takeoff refused: phase is {phase}'
        refused += 1
    if phase not in (Phase.MISSION, Phase.TAKEOFF):
        assert w.fp.land(w.t) == \
            f'land refused: phase is {phase} (land only in mission or takeoff)'
        refused += 1
    if phase in (Phase.IDLE, Phase.LANDED):
        assert w.fp.abort(w.t) == f'abort refused: phase is {phase} (abort only in flight)'
        refused += 1
    if phase is Phase.ABORT:
        assert w.fp.abort(w.t) == 'abort refused: phase is abort (already aborting)'
        refused += 1
    assert w.fp.phase is phase  # a refusal changes nothing
    assert w.fp.refusals == before + refused
    warnings = [text for level, text in w.events if level == 'warning']
    assert len([t for t in warnings if 'refused' in t]) == w.fp.refusals


def test_takeoff_refusals_in_idle():
    w = World(armed=False)
    assert w.fp.takeoff(w.t) == 'takeoff refused: vehicle not armed and in offboard'
    w.armed = True
    w.update()
    assert w.fp.takeoff(w.t + 1.0).startswith('takeoff refused: no fresh state (the last is')
    w.seen = False
    w.update()
    assert w.fp.takeoff(w.t) == 'takeoff refused: payload not seen'
    w.seen = True
    w.update()
    assert w.fp.takeoff(w.t, 0.4) == \
        'takeoff refused: height 0.4 m is below 0.59 m (the payload would not leave the floor)'
    assert w.fp.takeoff(w.t, float('nan')) == 'takeoff refused: height nan m is not finite'
    high = World(max_height_m=2.0)
    assert high.fp.takeoff(high.t, 2.5) == \
        'takeoff refused: height 2.5 m is above the geofence (z <= 2 m)'
    far = World(payload=(0.47, 0.0, 0.0))
    assert far.fp.takeoff(far.t).startswith('takeoff refused: payload 0.47 m aside')
    assert w.fp.phase is Phase.IDLE and far.fp.phase is Phase.IDLE
    fresh = FlightPhases(PARAMS, cable_length_m=L)
    assert fresh.takeoff(0.0) == 'takeoff refused: vehicle not armed and in offboard'


# abort -----------------------------------------------------------------------------------------
@pytest.mark.parametrize('phase', [Phase.TAKEOFF, Phase.MISSION, Phase.LANDING])
def test_abort_descends_where_the_vehicle_is_and_lands_beside_the_payload(phase):
    """Straight down at the abort's speed; where the hanging payload comes to rest under the
    vehicle (mission, early landing) it steps aside as landing does, never onto it."""
    w = _airborne(phase)
    where = tuple(w.x)
    start = len(w.log)
    assert w.fp.abort(w.t) is None
    w.run_until(_in(Phase.LANDED))
    rows = w.log[start:]
    assert _phases(rows) == [Phase.ABORT, Phase.LANDED]
    descent = [r for r in rows if r['phase'] is Phase.ABORT and not r['cut']]
    before_aside = [r for r in descent[:next((i for i, r in enumerate(descent)
                                              if r['step'] is Step.ASIDE), len(descent))]]
    assert before_aside and all(_horizontal(r['sp'], where) < 1e-12 for r in before_aside)
    stepped_aside = any(r['step'] is Step.ASIDE for r in descent)
    assert stepped_aside is (phase is not Phase.TAKEOFF)  # takeoff: the payload lies aside
    rates = [(b['sp'][2] - a['sp'][2]) / DT for a, b in zip(descent, descent[1:])]
    assert min(rates) == pytest.approx(-PARAMS.abort_descent_speed_m_s, rel=1e-9)
    assert max(rates) <= 1e-12
    assert w.cmd.cut_thrust and w.x[2] == REST
    assert _horizontal(w.x, w.p) >= PARAMS.landing_offset_m - PARAMS.position_tolerance_m
    assert all(r['length'] < L - PARAMS.taut_tolerance_m for r in descent
               if r['step'] is Step.ASIDE and _horizontal(r['sp'], where) > 1e-9)
    assert any('-> abort (commanded)' in text for _, text in w.events)


def test_condition_timeout_aborts():
    params = FlightParams(enabled=True, condition_timeout_s=2.0)
    w = World(params)
    w.fp.takeoff(w.t)
    w.run_until(lambda w: w.fp.step is Step.LIFT)
    # the payload is stuck: the cable never comes taut
    w.p = list(w.p)
    stuck = tuple(w.p)
    w.cable = lambda: CableStatus(L - 0.1, stuck)  # type: ignore[method-assign]
    w._move_payload = lambda: None  # type: ignore[method-assign]
    w.run_until(_in(Phase.ABORT), limit_s=60.0)
    assert any(level == 'error' and 'lifting the payload not done 2 s' in text
               for level, text in w.events)
    w.run_until(_in(Phase.LANDED))


def test_leaving_offboard_in_flight_aborts():
    w = _airborne(Phase.MISSION)
    w.armed = False
    w.step()
    assert w.fp.phase is Phase.ABORT
    assert any('no longer armed and in offboard' in text for _, text in w.events)


def test_landing_from_takeoff_before_the_lift():
    w = _airborne(Phase.TAKEOFF)
    assert w.fp.land(w.t) is None
    w.run_until(_in(Phase.LANDED))
    assert w.dragged_m == 0.0
    assert _horizontal(w.x, w.p) > PARAMS.landing_offset_m - PARAMS.position_tolerance_m


def test_payload_out_of_sight_holds_the_setpoint():
    w = World()
    w.fp.takeoff(w.t)
    w.run_until(lambda w: w.fp.step is Step.OVER_PAYLOAD)
    w.seen = False
    w.step()
    held = w.cmd.setpoint_m
    w.run_for(1.0)
    assert w.cmd.setpoint_m == held and w.fp.step is Step.OVER_PAYLOAD
    w.seen = True
    w.run_until(_in(Phase.MISSION))


# parameters and the payload position -----------------------------------------------------------
def test_flight_params_defaults_and_strictness():
    assert flight_params_from_fields(Fields({}, 'f.yaml', 'flight.')) == FlightParams()
    assert set(FLIGHT_DEFAULTS) == {f for f in FlightParams.__dataclass_fields__}
    p = flight_params_from_fields(Fields({'enabled': True, 'takeoff_height_m': 2}, 'f.yaml',
                                         'flight.'), cable_length_m=L)
    assert p.enabled and p.takeoff_height_m == 2.0
    for mapping, key in [({'enable': True}, 'flight.enable'),
                         ({'enabled': 1}, 'flight.enabled'),
                         ({'climb_speed_m_s': 0.0}, 'flight.climb_speed_m_s'),
                         ({'climb_speed_m_s': 'fast'}, 'flight.climb_speed_m_s')]:
        with pytest.raises(ParamsError) as err:
            flight_params_from_fields(Fields(mapping, 'f.yaml', 'flight.'))
        assert err.value.key == key and str(err.value).startswith('f.yaml: ')
    for mapping, key in [({'slack_hover_height_m': 0.48}, 'flight.slack_hover_height_m'),
                         ({'landing_offset_m': 0.5}, 'flight.landing_offset_m'),
                         ({'slack_hover_height_m': 0.08}, 'flight.slack_hover_height_m'),
                         ({'takeoff_height_m': 0.5}, 'flight.takeoff_height_m')]:
        with pytest.raises(ParamsError) as err:
            flight_params_from_fields(Fields(mapping, 'f.yaml', 'flight.'), cable_length_m=L)
        assert err.value.key == key


@pytest.mark.parametrize('payload', [(0.3, 0.1, 0.0), (0.0, 0.0, 0.6), (-0.2, 0.4, 0.95),
                                     (0.1, -0.3, 1.0)])
def test_payload_position_inverts_the_estimators_swing(payload):
    vehicle = (0.0, 0.0, 1.0)
    swing, length = swing_from_positions(vehicle, payload)
    assert payload_position(vehicle, swing, length) == pytest.approx(payload, abs=1e-12)


def test_phase_values_are_the_wire_words():
    assert [p.value for p in Phase] == ['idle', 'takeoff', 'mission', 'landing', 'landed',
                                        'abort']


# the estimator's cable status ------------------------------------------------------------------
def _estimator():
    from fts_aerial.core.estimator import Estimator, EstimatorParams
    return Estimator(EstimatorParams(cable_length_m=L))


def test_estimator_reports_a_slack_cable_on_the_ground_without_rejecting():
    from fts_aerial.core.estimator import SwingStatus
    est = _estimator()
    vehicle, payload = (0.0, 0.0, REST), (0.3, 0.1, 0.0)
    outs = []
    for k in range(5):
        stamp = 10_000_000 * (k + 1)
        assert est.add_payload(stamp, payload)
        outs.append(est.add_quad_pose(stamp, vehicle, (1.0, 0.0, 0.0, 0.0)))
    out = outs[-1]
    assert out is not None and out.swing_status is SwingStatus.MEASURED and out.slack_cable
    assert out.cable_length_measured_m == pytest.approx(math.dist(vehicle, payload))
    assert out.payload_position_m == payload
    # the angles are the direction of gamma_p - gamma: gamma_p comes back from them
    assert payload_position(vehicle, out.floats.swing, out.cable_length_measured_m) == \
        pytest.approx(payload, abs=1e-12)
    assert out.floats.swing_rate == (0.0, 0.0)
    assert sum(est.rejections.values()) == 0


def test_estimator_slack_direction_through_pi_gives_no_rate_spike():
    # the payload passes above the vehicle's side (theta_x wraps from +pi to -pi)
    est = _estimator()
    rates = []
    for k in range(40):
        stamp = 10_000_000 * (k + 1)
        x = -0.2 + 0.01 * k
        est.add_payload(stamp, (x, 0.05, 0.25))
        out = est.add_quad_pose(stamp, (0.0, 0.0, 0.2), (1.0, 0.0, 0.0, 0.0))
        if out is not None:
            assert out.slack_cable
            rates.append(out.floats.swing_rate)
    assert rates and all(max(abs(r[0]), abs(r[1])) == 0.0 for r in rates)
    assert out.floats.swing[0] == pytest.approx(math.atan2(0.19, -0.05), abs=1e-9)


def test_estimator_taut_cable_keeps_its_rate_and_status():
    est = _estimator()
    for k in range(5):
        stamp = 10_000_000 * (k + 1)
        theta = (0.01 * k, 0.0)
        payload = payload_position((0.0, 0.0, 1.0), theta, L)
        est.add_payload(stamp, payload)
        out = est.add_quad_pose(stamp, (0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0))
    assert out is not None and not out.slack_cable
    assert out.cable_length_measured_m == pytest.approx(L)
    assert out.floats.swing_rate[0] == pytest.approx(1.0)  # 0.01 rad per 10 ms
    assert out.payload_position_m == pytest.approx(payload)


class OffsetWorld(World):
    """A vehicle that settles ``offset`` above its setpoint (an observer-less controller
    carrying the payload's weight it was not given), and a payload whose measured position
    jitters by ``jitter`` m (mocap noise)."""

    def __init__(self, offset: float, jitter: float, **kw) -> None:
        self.offset, self.jitter, self.k = offset, jitter, 0
        super().__init__(**kw)

    def cable(self):
        c = super().cable()
        if c is None:
            return None
        self.k += 1
        d = self.jitter * (1 if self.k % 2 else -1)
        p = (c.payload_position_m[0] + d, c.payload_position_m[1] - d, c.payload_position_m[2])
        return CableStatus(c.length_m, p)

    def step(self) -> None:
        if not self.cmd.cut_thrust:
            sp = self.cmd.setpoint_m
            self.cmd = self.cmd.__class__(self.cmd.phase, self.cmd.step,
                                          (sp[0], sp[1], sp[2] + self.offset),
                                          self.cmd.swing_feedback, self.cmd.cut_thrust)
        super().step()


def test_a_step_waiting_on_a_jittering_payload_still_times_out_and_a_hovering_abort_holds():
    """The vehicle hangs 0.22 m above its setpoints and the payload's position jitters by
    1 mm: 'over the payload' never completes, so after condition_timeout_s it aborts; the
    abort's step aside from the payload under it never completes either, 0.22 m above the
    floor, where a thrust cut would drop the vehicle: it holds and says so, never cuts."""
    params = FlightParams(enabled=True, condition_timeout_s=3.0)
    w = OffsetWorld(0.22, 0.001, params=params)
    assert w.fp.takeoff(w.t) is None
    w.run_until(_in(Phase.ABORT), limit_s=30.0)
    assert any('not done 3 s after the setpoint stopped' in text for _, text in w.events)
    w.run_for(15.0)
    assert w.fp.phase is Phase.ABORT and not w.cmd.cut_thrust
    assert any(text.startswith('abort: ') and 'not done' in text for _, text in w.events), \
        w.events


def test_an_abort_whose_descent_stalls_in_the_air_holds_instead_of_dropping_the_vehicle():
    """In the mission the vehicle starts to hang 0.22 m above its setpoints, the payload unseen
    (no step aside): the abort's descent stops 0.22 m above the resting height; past
    condition_timeout_s it holds there with an error, no thrust cut. Within 4 cm it would be
    standing on something, and cuts."""
    params = FlightParams(enabled=True, condition_timeout_s=3.0)
    for offset, cut in ((0.22, False), (0.03, True)):
        w = OffsetWorld(0.0, 0.0, params=params)
        assert w.fp.takeoff(w.t) is None
        w.run_until(_in(Phase.MISSION))
        w.offset, w.seen = offset, False
        assert w.fp.abort(w.t) is None
        w.run_for(25.0)
        if cut:
            assert w.fp.phase is Phase.LANDED and w.cmd.cut_thrust
            assert any('on something: thrust cut' in text for _, text in w.events)
        else:
            assert w.fp.phase is Phase.ABORT and w.fp.step is Step.DESCEND
            assert not w.cmd.cut_thrust
            assert any(level == 'error' and 'does not come down: holding' in text
                       for level, text in w.events), w.events


# the phases as data: the fence, the step functions, compiled ------------------------------------
FENCE = ((-5.0, -5.0, 0.0), (5.0, 5.0, 4.0))  # params/controller.yaml's geofence


class FencedWorld(World):
    """The phases driven through :func:`supervise_phase`, as the node and the runner drive them,
    in front of a stand-in supervisor with the geofence ``fence`` (the swing from the positions
    as the estimator measures it)."""

    def __init__(self, fence, **kw) -> None:
        from fts_aerial.core.supervisor import SupervisorParams, supervisor_memory
        self.sup = SimpleNamespace(
            params=SupervisorParams(fence_min_m=fence[0], fence_max_m=fence[1],
                                    stale_timeout_s=0.05, swing_timeout_s=0.05,
                                    descent_fraction=0.1, imu_timeout_s=0.1),
            goal=None, memory=supervisor_memory())
        self.goals: list = []
        super().__init__(**kw)

    def update(self):
        state = SimpleNamespace(position=tuple(self.x), velocity=tuple(self.v))
        swing = None
        length = None
        if self.seen:
            theta, length = swing_from_positions(tuple(self.x), tuple(self.p))
            swing = (int(round(self.t * 1e9)), theta, (0.0, 0.0))
        self.cmd = supervise_phase(self.fp, self.sup, self.t, state, swing, length, self.armed)
        self.goals.append(self.sup.goal)
        return self.cmd


def _inside(point, fence) -> bool:
    return all(lo <= v <= hi for v, lo, hi in zip(point, *fence))


def test_the_codes_are_the_enums_and_the_ramps_hypot_is_pythons():
    from fts_aerial.core.flight import _STEPS, _hypot
    assert _PHASES == tuple(Phase) and _STEPS == tuple(Step)
    assert [phase_code(p) for p in Phase] == list(range(6)) and phase_code('') == -1
    rng = random.Random(7)
    for _ in range(20000):
        x, y = (rng.uniform(-3.0, 3.0) * rng.choice([1.0, 1e-3, 1e-9, 1e-310, 1e300, 0.0])
                for _ in range(2))
        assert _hypot(x, y) == math.hypot(x, y), (x, y)
    for x, y in ((math.nan, 1.0), (math.inf, math.nan), (-0.0, 0.0)):
        assert repr(_hypot(x, y)) == repr(math.hypot(x, y))


def test_fence_check_is_the_one_decision_of_the_fence():
    lo, hi = FENCE
    assert fence_check((0.0, 0.0, 1.0), lo, hi) == FENCE_INSIDE
    assert fence_check((5.0, -5.0, 0.0), lo, hi) == FENCE_INSIDE  # the bounds belong to it
    assert fence_check((0.0, 5.000001, 1.0), lo, hi) == FENCE_OUTSIDE
    assert fence_check((0.0, 0.0, -0.1), lo, hi) == FENCE_OUTSIDE
    for bad in (math.nan, math.inf, -math.inf):
        assert fence_check((0.0, bad, 1.0), lo, hi) == FENCE_NON_FINITE
    assert fence_clamp((6.0, -7.0, 1.0), (0.0, 0.0, 1.0), lo, hi) == (5.0, -5.0, 1.0)
    assert fence_clamp((0.5, math.nan, 9.0), (1.0, 2.0, 3.0), lo, hi) == (1.0, 2.0, 3.0)


def test_supervisor_set_goal_takes_the_decision_of_fence_check(flight_scenario, monkeypatch):
    from fts_aerial.core import supervisor as supervisor_module
    from fts_aerial.core.controllers import make_controller
    from fts_aerial.core.supervisor import Supervisor, SupervisorParams
    params = SupervisorParams(fence_min_m=FENCE[0], fence_max_m=FENCE[1], stale_timeout_s=0.05,
                              swing_timeout_s=0.05, descent_fraction=0.1, imu_timeout_s=0.1)
    sup = Supervisor(make_controller('proposed', flight_scenario.vehicle,
                                     flight_scenario.gains), params)
    rng = random.Random(3)
    for _ in range(300):
        goal = tuple(rng.choice([rng.uniform(-6.0, 6.0), 5.0, 0.0, -5.0, 4.0, math.nan])
                     for _ in range(3))
        code = fence_check(goal, *FENCE)
        why = sup.set_goal(goal)
        assert (why is None) is (code == FENCE_INSIDE), (goal, why)
        if code == FENCE_NON_FINITE:
            assert why == 'non-finite coordinate'
    seen = []
    monkeypatch.setattr(supervisor_module, 'fence_check',
                        lambda *args: seen.append(args) or FENCE_OUTSIDE)
    assert 'outside the geofence' in sup.set_goal((0.0, 0.0, 1.0))
    assert seen == [((0.0, 0.0, 1.0), FENCE[0], FENCE[1])]


def test_a_phase_setpoint_outside_the_fence_is_clamped_counted_and_logged():
    """The supervisor's fence ends 0.2 m below the take-off height (the phases were told of no
    top): the climb's setpoint is clamped to the fence, a ramp still, and never reaches the
    supervisor outside it; the climb's condition then times out and the abort descends."""
    params = FlightParams(enabled=True, condition_timeout_s=2.0)
    fence = (FENCE[0], (5.0, 5.0, 1.3))
    w = FencedWorld(fence, params=params)
    assert w.fp.takeoff(w.t) is None
    w.run_until(_in(Phase.ABORT), limit_s=60.0)
    w.run_until(_in(Phase.LANDED))
    assert all(g is not None and _inside(g, fence) for g in w.goals)
    assert [r['sp'] for r in w.log] == w.goals[1:]
    assert max(g[2] for g in w.goals) == 1.3
    z = [g[2] for g in w.goals]
    assert max(abs(b - a) for a, b in zip(z, z[1:])) <= params.climb_speed_m_s * DT + 1e-12
    assert w.fp.memory.setpoint_m[2] <= 1.3  # the abort's own setpoint: from the vehicle
    fenced = w.fp.memory.setpoints_fenced
    assert fenced > 0 and w.fp.status()['flight_setpoints_fenced'] == fenced
    warnings = [text for level, text in w.events if 'outside the geofence' in text]
    assert len(warnings) == 1 and warnings[0].startswith(
        'flight phase takeoff: climbing to the take-off height: setpoint [')
    assert 'clamped to [' in warnings[0]
    assert any('setpoint back inside the geofence' in text for _, text in w.events)
    assert any(level == 'error' and 'climbing to the take-off height not done 2 s' in text
               for level, text in w.events)


def test_a_non_finite_phase_setpoint_holds_the_last_one_sent():
    w = FencedWorld(FENCE)
    held = w.cmd.setpoint_m
    w.x = [math.nan, 0.0, REST]  # a broken estimate: the idle setpoint is where it says
    w.update()
    assert w.cmd.setpoint_m == held and w.sup.goal == held
    assert any('not finite: holding' in text for _, text in w.events)
    w.x = [0.0, 0.0, REST]
    w.update()
    assert w.cmd.setpoint_m == (0.0, 0.0, REST)
    assert w.fp.memory.setpoints_fenced == 1


def test_a_sortie_inside_the_fence_is_the_sortie_without_it():
    unbounded = ((-math.inf, -math.inf, -math.inf), (math.inf, math.inf, math.inf))
    free, fenced = FencedWorld(unbounded), FencedWorld(FENCE)
    for w in (free, fenced):
        w.fp.takeoff(w.t)
        w.run_until(_in(Phase.MISSION))
        w.fp.set_goal((0.5, -0.2, 1.2))
        w.run_for(2.0)
        w.fp.land(w.t)
        w.run_until(_in(Phase.LANDED))
    assert free.log == fenced.log and free.events == fenced.events
    assert fenced.fp.memory.setpoints_fenced == 0


class StepCheckedWorld(World):
    """Every call of the wrapper held against its step function called on the memory before,
    twice with the same inputs: the steps are pure, and the wrapper's memory is theirs."""

    def __init__(self, **kw) -> None:
        self.checked = 0
        super().__init__(**kw)

    def _check(self, step, was, *args):
        once, twice = step(was, *args), step(was, *args)
        assert once == twice
        memory = once[0] if isinstance(once, tuple) and isinstance(once[0], FlightMemory) \
            else once
        assert self.fp.memory == memory
        self.checked += 1

    def update(self):
        was = self.fp.memory
        cmd = super().update()
        c = self.cable()
        self._check(flight_update_step, was, self.fp.settings, self.t, tuple(self.x),
                    tuple(self.v), 0.0 if c is None else c.length_m,
                    (0.0, 0.0, 0.0) if c is None else c.payload_position_m, c is not None,
                    self.armed, *self.fp.fence_m)
        return cmd

    def command(self, name, *args):
        was = self.fp.memory
        why = getattr(self.fp, name)(self.t, *args)
        step = {'takeoff': flight_takeoff_step, 'land': flight_land_step,
                'abort': flight_abort_step}[name]
        extra = (self.fp.settings.takeoff_height_m,) if name == 'takeoff' else ()
        self._check(step, was, self.fp.settings, self.t, *extra)
        return why


def test_the_steps_are_pure_and_the_wrapper_holds_what_they_return():
    w = StepCheckedWorld()
    assert w.command('land') is not None and w.command('takeoff') is None
    w.run_until(_in(Phase.MISSION))
    was = w.fp.memory
    assert w.fp.set_goal((0.5, -0.2, 1.2)) is None
    assert flight_goal_step(was, (0.5, -0.2, 1.2)) == (w.fp.memory, 0)
    w.run_for(2.0)
    assert w.command('abort') is None and w.command('abort') is not None
    w.run_until(_in(Phase.LANDED))
    assert w.checked > 1000
    plain = [isinstance(v, (bool, int, float)) or
             (isinstance(v, tuple) and all(isinstance(x, float) for x in v))
             for v in w.fp.memory]
    assert isinstance(w.fp.memory, FlightMemory) and all(plain)


def test_the_sequencer_is_its_steps():
    from fts_aerial.core.flight import SortieSequencer, SortiePlan, sortie_next_step
    plan = SortiePlan(mission_s=3.0, damage_after_s=1.0)
    seq = SortieSequencer(plan, damage=True, disarm=True)
    phases = ['idle'] * 3 + ['takeoff'] * 5 + ['mission'] * 40 + ['landing'] * 5 + \
        ['landed'] * 20
    for k, phase in enumerate(phases):
        t = 0.1 * k
        was = seq.memory
        action = seq.next(t, phase)
        assert seq.memory == sortie_next_step(was, seq.settings, t, phase_code(phase))[0]
        if action is not None:
            seq.result(t, action, True)
    assert seq.finished and seq.failed is None and seq.stage == 'tail'


# the same steps compiled by numba: a scripted sortie over a closed-form vehicle and payload
def _fly(s, qs, fence_min, fence_max, abort_at_s, out):
    """A sortie by the plan ``qs`` (goal (0.5, -0.2, 1.2)), aborted at ``abort_at_s`` (< 0:
    not), over :class:`World`'s vehicle and payload, in plain arithmetic (numba compiles it as
    it is): one row of ``out`` a control period; returns the rows written."""
    m = flight_memory(s)
    q = sortie_memory(qs)
    cable = s.cable_length_m
    floor, rest = s.floor_z_m, s.floor_z_m + s.vehicle_rest_height_m
    x0, x1, x2, v0, v1, v2 = 0.0, 0.0, rest, 0.0, 0.0, 0.0
    p0, p1, p2 = 0.3, 0.1, floor
    aborted = abort_at_s < 0.0
    for k in range(out.shape[0]):
        t = k * DT
        length = math.sqrt((x0 - p0) * (x0 - p0) + (x1 - p1) * (x1 - p1) + (x2 - p2) * (x2 - p2))
        m, code = flight_update_step(m, s, t, (x0, x1, x2), (v0, v1, v2), length, (p0, p1, p2),
                                     True, True, fence_min, fence_max)
        q, action = sortie_next_step(q, qs, t, m.phase)
        answer = 0
        if action == ACTION_TAKEOFF:
            m, answer = flight_takeoff_step(m, s, t, s.takeoff_height_m)
        elif action == ACTION_GOAL:
            m, answer = flight_goal_step(m, (0.5, -0.2, 1.2))
        elif action == ACTION_LAND:
            m, answer = flight_land_step(m, s, t)
        if action != ACTION_NONE:
            q = sortie_result_step(q, qs, t, action, answer == 0)
        if not aborted and t >= abort_at_s:
            m, answer = flight_abort_step(m, s, t)
            aborted = True
        cut = flight_cuts_thrust(m)
        c, sp = m.command_m, m.setpoint_m
        row = (t, float(m.phase), float(m.step), c[0], c[1], c[2], sp[0], sp[1], sp[2],
               float(code), float(action), float(answer), float(q.stage), float(q.failed),
               1.0 if cut else 0.0, 1.0 if flight_swing_feedback(m, s) else 0.0, x0, x1, x2,
               p0, p1, p2, float(m.refusals), float(m.setpoints_fenced), m.wait_since_s,
               m.aside_z_m)
        for j in range(len(row)):
            out[k, j] = row[j]
        if q.finished:
            return k + 1
        if cut:  # the vehicle: a lag behind the setpoint, on the floor with the thrust cut
            v0, v1, v2, x2 = 0.0, 0.0, 0.0, rest
        else:
            v0, v1, v2 = (c[0] - x0) / TAU, (c[1] - x1) / TAU, (c[2] - x2) / TAU
            x0, x1, x2 = x0 + v0 * DT, x1 + v1 * DT, x2 + v2 * DT
            if x2 < rest:
                x2, v2 = rest, 0.0
        d = math.sqrt((x0 - p0) * (x0 - p0) + (x1 - p1) * (x1 - p1) + (x2 - p2) * (x2 - p2))
        if d <= cable:  # slack: it falls to the floor
            p2 = min(p2, floor)
        elif x2 - cable > floor:  # taut: hanging below the vehicle
            p0, p1, p2 = x0, x1, x2 - cable
        else:  # taut and low: dragged along the floor
            dx, dy = p0 - x0, p1 - x1
            h = math.sqrt(dx * dx + dy * dy)
            r = math.sqrt(max(cable * cable - (x2 - floor) * (x2 - floor), 0.0))
            p0, p1, p2 = x0 + dx / h * r, x1 + dy / h * r, floor
    return out.shape[0]


def test_the_flight_and_sortie_steps_compile_and_fly_the_interpreted_sortie_bit_for_bit():
    """numba compiles the steps as the campaign kernel would (every ``@jitable`` registered,
    as fts_aerial/campaign/kernel.py does); the compiled sortie's every number is the
    interpreted one: a sortie from the floor, aborts in take-off and in the mission, and a
    fence below the take-off height (clamped, then the climb's timeout aborts)."""
    numba = pytest.importorskip('numba')
    from numba.extending import register_jitable
    from fts_aerial.core.flight import SortiePlan, flight_settings, sortie_settings
    from fts_aerial.core.jit import JITABLE
    for fn, inline in JITABLE:
        register_jitable(inline='always' if inline else 'never')(fn)
    compiled = numba.njit(_fly)
    qs = sortie_settings(SortiePlan(mission_s=6.0, damage_after_s=2.0), True, False, 30.0,
                         90.0, 0.5, 1.0)
    runs = {'sortie': (PARAMS, FENCE, -1.0), 'abort in takeoff': (PARAMS, FENCE, 3.0),
            'abort in mission': (PARAMS, FENCE, 10.0),
            'fence below the take-off height': (FlightParams(enabled=True,
                                                             condition_timeout_s=3.0),
                                                (FENCE[0], (5.0, 5.0, 1.3)), -1.0)}
    compile_s = None
    for name, (params, fence, abort_at_s) in runs.items():
        s = flight_settings(params, L)
        rows = []
        for fly in (_fly, compiled):
            out = np.zeros((12000, 26))
            t0 = time.perf_counter()
            n = fly(s, qs, fence[0], fence[1], abort_at_s, out)
            if fly is compiled and compile_s is None:
                compile_s = time.perf_counter() - t0
            rows.append(out[:n])
        interpreted, native = rows
        assert interpreted.shape == native.shape and np.array_equal(interpreted, native), name
        phases = [int(v) for v in interpreted[:, 1]]
        order = [p for i, p in enumerate(phases) if i == 0 or phases[i - 1] != p]
        words = [_PHASES[p].value for p in order]
        if name == 'sortie':
            # taken off from the floor in the first control period
            assert words == ['takeoff', 'mission', 'landing', 'landed'], words
            assert interpreted[0, 18] == REST and interpreted[-1, 18] == REST
            assert interpreted[-1, 13] == 0  # not failed
        else:
            assert words[-2:] == ['abort', 'landed'], (name, words)
            assert interpreted[-1, 13] != 0
        fenced = interpreted[-1, 23]
        assert bool(fenced > 0) == (name == 'fence below the take-off height'), name
    print(f'compiled the flight and sortie steps in {compile_s:.1f} s')
