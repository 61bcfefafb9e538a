"""One contract for the three controllers (style: rotorpy test_controllers.py)."""

import numpy as np
import pytest

from fts_aerial.core.controllers import CONTROLLERS, ControlOutput, desired_rotation, \
    make_controller
from fts_aerial.core.damage import mixer_matrix
from fts_aerial.core.plant import PlantState
from fts_aerial.core.so3 import exp_so3


def _random_state(rng, swing_max_rad, tilt_max_rad):
    """A PlantState of normal-distributed position, velocities and rates, bounded swing/tilt."""
    return PlantState(position=rng.normal(size=3), velocity=rng.normal(size=3),
                      swing=rng.uniform(-swing_max_rad, swing_max_rad, 2),
                      swing_rate=rng.normal(size=2),
                      rotation=exp_so3(rng.uniform(-tilt_max_rad, tilt_max_rad, 3)),
                      angular_velocity=rng.normal(size=3))


@pytest.fixture(params=sorted(CONTROLLERS))
def controller(request, hover_scenario):
    return make_controller(request.param, hover_scenario.vehicle, hover_scenario.gains)


def test_contract_on_random_states(controller, vehicle):
    rng = np.random.default_rng(7)
    for _ in range(100):
        st = _random_state(rng, swing_max_rad=0.5, tilt_max_rad=0.4)
        out = controller.update(st, rng.normal(size=3), 0.01)
        assert isinstance(out, ControlOutput)
        assert np.isfinite(out.thrust_n) and out.thrust_n >= 0.0
        for arr, shape in [(out.torque_nm, (3,)), (out.rotation_desired, (3, 3)),
                           (out.angular_velocity_desired, (3,)), (out.virtual_goal_m, (3,)),
                           (out.force_disturbance_hat_n, (3,)),
                           (out.torque_disturbance_hat_nm, (3,)), (out.f_gamma_n, (3,))]:
            assert arr.shape == shape and np.all(np.isfinite(arr))
        np.testing.assert_allclose(out.rotation_desired.T @ out.rotation_desired, np.eye(3),
                                   atol=1e-12)
        assert out.is_finite()
        # (36): the wrench is one the nominal rotors can produce, i.e. the speeds that give it
        # lie within the motor limits and give it back exactly
        speeds, saturated = controller.mixer.speeds_for(out.thrust_n, out.torque_nm)
        assert not saturated, (out.thrust_n, out.torque_nm)
        np.testing.assert_allclose(mixer_matrix(vehicle) @ speeds ** 2,
                                   [out.thrust_n, *out.torque_nm], rtol=1e-9, atol=1e-12)


def test_speeds_for_clips_exactly_the_wrenches_beyond_the_motor_limits(vehicle):
    """Saturated is set exactly when the unclipped inverse of Remark 2 leaves the limits; the
    speeds are the clipped ones, and reproduce the wrench only when nothing was clipped."""
    from fts_aerial.core.damage import Mixer
    mixer, m = Mixer(vehicle), mixer_matrix(vehicle)
    lo, hi = vehicle.motor_speed_min_rad_s ** 2, vehicle.motor_speed_max_rad_s ** 2
    rng = np.random.default_rng(3)
    seen = {True: 0, False: 0}
    for _ in range(400):
        wrench = np.array([vehicle.hover_thrust_n * rng.uniform(0.0, 2.5),
                           *rng.normal(scale=0.3, size=2), rng.normal(scale=0.05)])
        squares = np.linalg.solve(m, wrench)  # unclipped (may be negative)
        beyond = bool(np.any(squares > hi * (1 + 1e-6)) or np.any(squares < lo - 1e-6 * hi))
        if not beyond and (np.any(squares > hi * (1 - 1e-6)) or np.any(squares < lo + 1e-6 * hi)):
            continue  # too close to a limit to tell from rounding
        speeds, saturated = mixer.speeds_for(wrench[0], wrench[1:])
        assert saturated == beyond, (wrench, squares)
        np.testing.assert_allclose(speeds ** 2, np.clip(squares, lo, hi), rtol=1e-9)
        reproduced = np.allclose(m @ speeds ** 2, wrench, rtol=1e-9, atol=1e-9)
        assert reproduced == (not saturated), (wrench, m @ speeds ** 2)
        seen[saturated] += 1
    assert seen[True] > 50 and seen[False] > 50, seen  # both kinds were tried


def test_at_the_goal_it_hovers(controller, vehicle):
    goal = np.array([0.5, 0.3, 1.5])
    st = PlantState(position=goal)
    for _ in range(5):
        out = controller.update(st, goal, 0.01)
    # (the observer sees no disturbance: at most rounding-level estimates)
    assert out.thrust_n == pytest.approx(vehicle.hover_thrust_n, rel=1e-6)
    np.testing.assert_allclose(out.torque_nm, 0.0, atol=1e-9)
    np.testing.assert_allclose(out.rotation_desired, np.eye(3), atol=1e-7)


def test_position_error_tilts_towards_the_goal(controller):
    out = controller.update(PlantState(), np.array([1.0, 0.0, 0.0]), 0.01)
    assert out.rotation_desired[0, 2] > 0.0  # thrust axis leans to +x


def test_desired_rotation_columns():
    f = np.array([0.5, -0.2, 7.0])
    rd = desired_rotation(f, 0.3)
    np.testing.assert_allclose(rd[:, 2], f / np.linalg.norm(f))
    assert rd[:, 1] @ np.array([np.cos(0.3), np.sin(0.3), 0.0]) == pytest.approx(0.0, abs=1e-12)
    assert np.linalg.det(rd) == pytest.approx(1.0)


def test_unknown_controller_is_named(hover_scenario):
    with pytest.raises(ValueError, match='nope'):
        make_controller('nope', hover_scenario.vehicle, hover_scenario.gains)


def test_so3_log_exp_round_trip():
    from fts_aerial.core.so3 import exp_so3, log_so3, quat_to_rot, rot_to_quat
    rng = np.random.default_rng(11)
    for w in [*rng.uniform(-2, 2, (50, 3)), np.array([np.pi - 1e-6, 0, 0]), np.zeros(3)]:
        r = exp_so3(w)
        np.testing.assert_allclose(log_so3(r), w, atol=1e-6)
        np.testing.assert_allclose(quat_to_rot(rot_to_quat(r)), r, atol=1e-12)


def test_autopilot_holds_attitude_with_a_damaged_rotor(flight_scenario):
    """The plant's PX4-style attitude controller (MAVLink mode): the rate integral absorbs the
    damage torque and the attitude error falls below 0.1 deg within 3 s."""
    from fts_aerial.core.autopilot import AttitudeRateController
    from fts_aerial.core.damage import Mixer
    from fts_aerial.core.plant import Plant
    from fts_aerial.core.so3 import log_so3, rot_x, rot_z
    veh = flight_scenario.vehicle
    ap = AttitudeRateController(veh.inertia)
    plant = Plant(veh, PlantState(position=np.array([0, 0, 5.0])))
    mixer = Mixer(veh)
    mixer.set_damage(2, 0.1)
    target = rot_z(0.3) @ rot_x(0.1)
    for _ in range(1500):
        st = plant.state
        out = mixer.apply(veh.hover_thrust_n, ap.torque(st.rotation, st.angular_velocity, target,
                                                        np.zeros(3), 0.002))
        plant.step(out.thrust_n, out.torque_nm, 0.002)
    err = np.degrees(np.linalg.norm(log_so3(plant.state.rotation.T @ target)))
    assert err < 0.1


def test_control_output_finiteness_names_every_wire_field():
    import dataclasses
    good = ControlOutput(7.0, np.zeros(3), np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3),
                         np.zeros(3), np.zeros(3))
    assert good.is_finite()
    for name in ('thrust_n', 'torque_nm', 'rotation_desired', 'angular_velocity_desired',
                 'virtual_goal_m', 'force_disturbance_hat_n', 'torque_disturbance_hat_nm'):
        value = getattr(good, name)
        bad = float('nan') if name == 'thrust_n' else np.full_like(value, np.nan)
        assert not dataclasses.replace(good, **{name: bad}).is_finite(), name


def test_float_step_is_the_matrix_form_of_24_35_36_37(hover_scenario):
    """The first step of ``proposed`` (xi = 0, Omega_d = 0) recomputed with numpy matrices."""
    veh, gains = hover_scenario.vehicle, hover_scenario.gains
    rng = np.random.default_rng(11)
    mass, j = veh.total_mass_kg, veh.inertia
    for _ in range(20):
        ctrl = make_controller('proposed', veh, gains)
        st = _random_state(rng, swing_max_rad=0.4, tilt_max_rad=0.3)
        goal = rng.normal(size=3)
        out = ctrl.update(st, goal, 0.01)
        (tx, ty), (dx, dy) = st.swing, st.swing_rate
        mu = gains.vartheta * np.array([np.sin(tx) * np.cos(ty), np.sin(ty),
                                        1.0 - np.cos(tx) * np.cos(ty)])
        mu_dot = gains.vartheta * np.array([
            dx * np.cos(tx) * np.cos(ty) - dy * np.sin(tx) * np.sin(ty), dy * np.cos(ty),
            dx * np.sin(tx) * np.cos(ty) + dy * np.cos(tx) * np.sin(ty)])
        f_gamma = (-np.asarray(gains.kp) * np.tanh(st.position - goal - mu)
                   - np.asarray(gains.kd) * np.tanh(st.velocity - mu_dot)
                   + mass * veh.gravity_m_s2 * np.array([0.0, 0.0, 1.0]))  # (35), xi = 0
        np.testing.assert_allclose(out.f_gamma_n, f_gamma, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out.virtual_goal_m, goal + mu, atol=1e-14)
        r_d = desired_rotation(f_gamma, gains.yaw_desired_rad)
        np.testing.assert_allclose(out.rotation_desired, r_d, atol=1e-14)
        r, omega = st.rotation, st.angular_velocity
        e_r = 0.5 * np.array([1.0, 1.0, 1.0]) * _vee(r_d.T @ r - r.T @ r_d)
        tau = -gains.k_r * e_r - gains.k_omega * omega + np.cross(omega, j @ omega)  # (37)
        thrust, tau = ctrl.mixer.nominal_feasible(max(f_gamma @ r[:, 2], 0.0), tau)  # (36)
        assert out.thrust_n == pytest.approx(thrust, rel=1e-12)
        np.testing.assert_allclose(out.torque_nm, tau, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(out.angular_velocity_desired, 0.0)


def _vee(s):
    return np.array([s[2, 1], s[0, 2], s[1, 0]])


def test_step_on_floats_equals_update_on_arrays(controller):
    """The live nodes' float interface and the arrays' one are the same controller."""
    twin = make_controller(controller.name, controller.vehicle, controller.gains)
    rng = np.random.default_rng(5)
    for _ in range(50):
        st = _random_state(rng, swing_max_rad=0.5, tilt_max_rad=0.4)
        goal = rng.normal(size=3)
        out = controller.update(st, goal, 0.01)
        step = twin.step(tuple(st.position), tuple(st.velocity),
                         tuple(st.rotation.ravel()), tuple(st.angular_velocity),
                         tuple(st.swing), tuple(st.swing_rate), tuple(goal), 0.01)
        assert step.is_finite()
        back = step.output()
        for name in ControlOutput.__dataclass_fields__:
            np.testing.assert_array_equal(getattr(back, name), getattr(out, name), err_msg=name)
