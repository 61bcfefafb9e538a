"""FTDO (9)-(16): finite-time convergence on constant and step disturbances."""

import numpy as np
import pytest

from fts_aerial.core import vec3
from fts_aerial.core.ftdo import FiniteTimeObserver, Ftdo
from fts_aerial.core.params import Switching
from fts_aerial.core.plant import Plant, PlantState


def _observer(switching='tanh'):
    return FiniteTimeObserver(c_alpha=(5.0, 5.0, 5.0), c_beta=(5.0, 5.0, 5.0), alpha=0.5,
                              beta=2.0, eta_kappa=(15.0, 15.0, 15.0), switching=switching,
                              switching_gain=10.0)


def _simulate(observer, disturbance, dt=0.01, steps=300, input_accel=None):
    """Double integrator v' = a + d(t) observed at rate 1/dt; returns the estimates."""
    v = np.zeros(3)
    out = []
    for k in range(steps):
        t = k * dt
        a = np.zeros(3) if input_accel is None else input_accel(t)
        out.append(observer.step(vec3.vec(v), dt))
        observer.set_input(a)
        v = v + dt * (a + disturbance(t))  # exact for piecewise-constant a + d
    return np.array(out)


@pytest.mark.parametrize('switching', [Switching.SGN, 'tanh'])
def test_constant_disturbance_converges_in_finite_time(switching):
    d = np.array([2.0, -1.0, 0.5])
    est = _simulate(_observer(switching), lambda t: d,
                    input_accel=lambda t: np.array([np.sin(t), 0.0, -1.0]))
    # rate-limited phase: |d| / (eta + kappa) = 0.13 s, then the sliding phase
    settled = np.nonzero(np.all(np.abs(est - d) < 1e-3 * np.abs(d), axis=1))[0]
    assert settled.size and settled[0] * 0.01 < 0.5
    np.testing.assert_allclose(est[-100:], np.tile(d, (100, 1)), rtol=1e-6)


def test_step_disturbance_is_tracked_after_the_step():
    def d(t):
        return np.array([0.0, 0.0, -3.0]) if t >= 1.0 else np.zeros(3)
    est = _simulate(_observer(), d, steps=400)
    assert np.allclose(est[:100], 0.0, atol=1e-9)  # nothing invented before the step
    after = est[100:, 2]
    # the estimate cannot move faster than (eta + kappa) = 15 per second
    assert np.all(np.abs(np.diff(after)) <= 15.0 * 0.01 + 1e-12)
    first_ok = np.nonzero(np.abs(after + 3.0) < 0.03)[0][0] * 0.01
    assert 0.19 <= first_ok < 0.6
    np.testing.assert_allclose(after[-50:], -3.0, rtol=1e-6)


def test_rotational_loop_estimates_torque_on_the_plant(vehicle, hover_scenario):
    """A constant body torque on the real plant: tau_dis_hat (15) converges to it."""
    obs = Ftdo(vehicle, hover_scenario.gains.observer)
    plant = Plant(vehicle, PlantState(position=np.array([0, 0, 5.0])))
    tau_dis = np.array([0.02, -0.01, 0.005])
    f = vehicle.hover_thrust_n
    for _ in range(200):
        st = plant.state
        a_hat, tau_hat = _observe(obs, st)
        tau_cmd = -np.array(tau_hat)  # cancel what is estimated, so the body stays near level
        obs.set_input(f, tau_cmd, st.rotation, st.angular_velocity)
        plant.step(f, tau_cmd, 0.01, torque_disturbance_body=tau_dis)
    np.testing.assert_allclose(tau_hat, tau_dis, rtol=2e-3, atol=2e-5)


def test_translational_loop_estimates_a_force_with_swing(vehicle, hover_scenario):
    """A constant world force with the payload swinging: (M+m) a_dis_hat -> the force."""
    obs = Ftdo(vehicle, hover_scenario.gains.observer, velocity_is_interval_mean=False)
    plant = Plant(vehicle, PlantState(position=np.array([0, 0, 5.0]), swing=np.array([0.3, 0.1])))
    force = np.array([0.1, -0.05, -1.0])
    f = vehicle.hover_thrust_n
    for _ in range(400):
        st = plant.state
        a_hat, _ = _observe(obs, st)
        obs.set_input(f, np.zeros(3), st.rotation, st.angular_velocity)
        plant.step(f, np.zeros(3), 0.01, force_disturbance_world=force)
    np.testing.assert_allclose(vehicle.total_mass_kg * np.array(a_hat), force, atol=2e-3)


def _observe(obs, state, dt=0.01):
    return obs.step(vec3.vec(state.velocity), state.swing.tolist(), state.swing_rate.tolist(),
                    vec3.vec(state.angular_velocity), dt)


def test_switching_is_a_mode_named_as_in_the_parameter_files():
    obs = _observer('sgn')
    assert obs.switching is Switching.SGN
    assert obs.switching == 'sgn' and f'{obs.switching}' == 'sgn'
    with pytest.raises(ValueError, match='sign'):
        _observer('sign')


def test_resync_keeps_the_estimate_across_a_gap():
    """After a gap in the samples the integrators restart but the estimated disturbance stays:
    no second transient."""
    obs = _observer()
    d = np.array([0.0, 0.0, -2.0])
    est = _simulate(obs, lambda t: d, steps=200)
    np.testing.assert_allclose(est[-1], d, rtol=1e-6)
    obs.resync()
    v = np.array([0.3, -0.1, 0.5])  # the rate after the gap, unrelated to the last sample
    first = obs.step(vec3.vec(v), 0.01)
    np.testing.assert_allclose(first, d, rtol=1e-6)
    obs.set_input(np.zeros(3))
    after = obs.step(vec3.vec(v + 0.01 * d), 0.01)
    np.testing.assert_allclose(after, d, rtol=1e-3)
