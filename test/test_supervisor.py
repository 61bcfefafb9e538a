"""The controller's supervision (core/supervisor.py) without DDS: goals, hold, decimation,
take-over, the stale-state failsafe and the resync that keeps the disturbance estimate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fts_aerial.core import vec3
from fts_aerial.core.controllers import make_controller
from fts_aerial.core.plant import StateFloats
from fts_aerial.core.supervisor import Mode, Supervisor, SupervisorParams

PARAMS = SupervisorParams(fence_min_m=(-5.0, -5.0, 0.0), fence_max_m=(5.0, 5.0, 4.0),
                          stale_timeout_s=0.05, swing_timeout_s=0.25, descent_fraction=0.05,
                          imu_timeout_s=0.1)
IDENTITY = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


def _state(position=(0.0, 0.0, 1.5)) -> StateFloats:
    return StateFloats(position=tuple(position), velocity=vec3.ZERO, swing=(0.0, 0.0),
                       swing_rate=(0.0, 0.0), rotation=IDENTITY, angular_velocity=vec3.ZERO)


@pytest.fixture
def sup(flight_scenario):
    events = []
    s = Supervisor(make_controller('proposed', flight_scenario.vehicle, flight_scenario.gains),
                   PARAMS, on_event=lambda level, text: events.append((level, text)))
    s.events = events
    return s


@pytest.mark.parametrize('goal, frame, why', [
    ((0.0, math.nan, 1.0), 'world', 'non-finite'),
    ((0.0, 0.0, 1.0), 'map', "frame 'map'"),
    ((6.0, 0.0, 1.0), 'world', 'geofence'),
    ((0.0, 0.0, -0.1), 'world', 'geofence'),
])
def test_bad_goals_are_refused_with_the_reason(sup, goal, frame, why):
    assert why in sup.set_goal(goal, frame)
    assert sup.goal is None and sup.goals_rejected == 1
    assert sup.events[-1][0] == 'warning'
    assert sup.set_goal((1.0, 1.0, 1.0)) is None and sup.goal == (1.0, 1.0, 1.0)


def test_holds_the_take_over_position_until_a_goal(sup):
    out = sup.on_state(0.0, 0, _state((0.3, -0.2, 1.1)))
    assert sup.mode is Mode.HOLD
    np.testing.assert_allclose(out.virtual_goal_m, (0.3, -0.2, 1.1), atol=1e-9)
    sup.set_goal((1.0, 1.0, 2.0))
    out = sup.on_state(0.01, 10_000_000, _state((0.3, -0.2, 1.1)))
    assert sup.mode is Mode.GOAL
    assert out.thrust_n > sup.core.vehicle.hover_thrust_n  # climbing towards z = 2


def test_decimates_states_faster_than_the_control_rate(sup):
    outs = [sup.on_state(k * 0.004, k * 4_000_000, _state()) for k in range(20)]  # 250 Hz
    assert [o is not None for o in outs] == [True, False] * 10
    assert sup.states_skipped == 10


def test_takes_over_only_once_something_applies_the_commands(sup):
    assert sup.on_state(0.0, 0, _state(), consumers=False) is None
    assert sup.on_state(0.01, 10_000_000, _state(), consumers=False) is None
    assert sum('nothing that applies' in t for _, t in sup.events) == 1
    assert sup.on_state(0.02, 20_000_000, _state()) is not None


def test_waits_for_a_goal_up_to_goal_wait(flight_scenario):
    from dataclasses import replace
    s = Supervisor(make_controller('proposed', flight_scenario.vehicle, flight_scenario.gains),
                   replace(PARAMS, goal_wait_s=1.0))
    assert s.on_state(0.0, 0, _state()) is None
    assert s.on_state(0.5, 500_000_000, _state()) is None
    assert s.on_state(1.0, 1_000_000_000, _state()) is not None  # time is up: hold
    assert s.mode is Mode.HOLD


def test_failsafe_levels_at_the_current_yaw_descending_once_per_period(sup):
    veh = sup.core.vehicle
    sup.set_goal((0.0, 0.0, 1.5))
    t = 0.0
    for k in range(100):  # 1 s of hover at the goal
        t = k * 0.01
        sup.on_imu(t, vec3.ZERO, (1.0, 0.0, 0.0, 0.0))
        sup.on_state(t, k * 10_000_000, _state())
    assert sup.on_tick(t + 0.04) is None  # not stale yet
    yaw = 0.4
    quat = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    sup.on_imu(t + 0.06, vec3.ZERO, quat)
    out = sup.on_tick(t + 0.06)
    assert sup.mode is Mode.FAILSAFE and out is not None
    r_d = vec3.matrix(out.rotation_desired)
    np.testing.assert_allclose(r_d[:, 2], [0, 0, 1], atol=1e-12)  # level
    assert math.isclose(math.atan2(r_d[1, 0], r_d[0, 0]), yaw, abs_tol=1e-9)  # at the yaw
    hover = veh.hover_thrust_n - sup.last_out.force_disturbance_hat_n[2]
    assert out.thrust_n == pytest.approx(hover * (1 - PARAMS.descent_fraction), rel=1e-6)
    assert sup.on_tick(t + 0.065) is None  # once per control period
    assert sup.on_tick(t + 0.0705) is not None
    # the IMU goes quiet too: nothing is commanded, the vehicle's own failsafe takes over
    assert sup.on_tick(t + 0.06 + PARAMS.imu_timeout_s + 0.02) is None
    assert sup.mode is Mode.SILENT


def test_resync_after_a_gap_keeps_the_disturbance_estimate(flight_scenario):
    from fts_aerial.core.damage import Mixer
    from fts_aerial.core.plant import Plant
    from fts_aerial.sim.runner import initial_state
    veh = flight_scenario.vehicle
    sup = Supervisor(make_controller('proposed', veh, flight_scenario.gains), PARAMS)
    sup.set_goal(flight_scenario.initial_position_m)
    plant, mixer = Plant(veh, initial_state(flight_scenario)), Mixer(veh)
    mixer.set_damage(1, 0.3)

    def fly(k0: int, n: int):
        out = None
        for k in range(k0, k0 + n):
            st = plant.state
            fl = StateFloats(vec3.vec(st.position), vec3.vec(st.velocity), tuple(st.swing),
                             tuple(st.swing_rate), vec3.mat(st.rotation),
                             vec3.vec(st.angular_velocity))
            out = sup.on_state(k * 0.01, k * 10_000_000, fl) or out
            rotor = mixer.apply(out.thrust_n, np.array(out.torque_nm))
            plant.step(rotor.thrust_n, rotor.torque_nm, 0.01)
        return out
    before = fly(0, 300)
    lost = veh.hover_thrust_n * (1 - 0.7 ** 3) / 4  # about a quarter of the lift of rotor 1
    assert before.force_disturbance_hat_n[2] < -0.5 * lost  # the observer has found it
    after = fly(310, 1)  # 100 ms later: a gap longer than the stale timeout
    kept = pytest.approx(before.force_disturbance_hat_n[2], abs=0.2 * lost)
    assert after.force_disturbance_hat_n[2] == kept
