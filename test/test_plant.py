"""Plant (2)-(8): closed forms and invariants."""

import math

import numpy as np
import pytest

from fts_aerial.core.plant import (Plant, PlantState, outer_loop_matrices, payload_offset,
                                   payload_offset_rate, total_energy)
from fts_aerial.core.so3 import exp_so3, rot_x


def test_hover_equilibrium(vehicle):
    start = PlantState(position=np.array([0.3, -0.2, 1.0]))
    plant = Plant(vehicle, start)
    np.testing.assert_allclose(plant.accelerations(vehicle.hover_thrust_n, np.zeros(3)),
                               np.zeros(8), atol=1e-12)
    st = plant.step(vehicle.hover_thrust_n, np.zeros(3), 2.0)
    np.testing.assert_allclose(st.position, start.position, atol=1e-9)
    np.testing.assert_allclose(st.swing, 0.0, atol=1e-9)


def test_free_fall_without_thrust(vehicle):
    plant = Plant(vehicle, PlantState(position=np.array([0, 0, 10.0])))
    st = plant.step(0.0, np.zeros(3), 1.0)
    assert st.position[2] == pytest.approx(10.0 - 0.5 * vehicle.gravity_m_s2, abs=1e-9)


def test_closed_form_solve_matches_mass_matrix(vehicle):
    """The plant's Schur-complement solve against np.linalg.solve of (1)."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        swing = rng.uniform(-1.0, 1.0, 2)
        rate = rng.uniform(-2.0, 2.0, 2)
        rot = exp_so3(rng.uniform(-0.5, 0.5, 3))
        st = PlantState(velocity=rng.normal(size=3), swing=swing, swing_rate=rate, rotation=rot,
                        angular_velocity=rng.normal(size=3))
        f, tau = rng.uniform(0, 15), rng.uniform(-0.1, 0.1, 3)
        d = rng.normal(size=3)
        acc = Plant(vehicle, st).accelerations(f, tau, force_disturbance_world=d)
        mc, vc, g = outer_loop_matrices(vehicle, swing, rate)
        u = np.concatenate([f * rot[:, 2] + d, [0.0, 0.0]])
        qdot = np.concatenate([st.velocity, rate])
        np.testing.assert_allclose(acc[:5], np.linalg.solve(mc, u - vc @ qdot - g), atol=1e-9)


def test_property_1_skew_symmetry(vehicle):
    """eta^T (1/2 dM_c/dt - V_c) eta = 0 with dM_c/dt by central differences."""
    rng = np.random.default_rng(2)
    for _ in range(20):
        swing, rate = rng.uniform(-1.2, 1.2, 2), rng.uniform(-3, 3, 2)
        h = 1e-6
        m_plus, _, _ = outer_loop_matrices(vehicle, swing + h * rate, rate)
        m_minus, _, _ = outer_loop_matrices(vehicle, swing - h * rate, rate)
        m_dot = (m_plus - m_minus) / (2 * h)
        _, vc, _ = outer_loop_matrices(vehicle, swing, rate)
        s = 0.5 * m_dot - vc
        np.testing.assert_allclose(s, -s.T, atol=1e-6)
        eta = rng.normal(size=5)
        assert abs(eta @ s @ eta) < 1e-6


def test_energy_balance_with_large_swing(vehicle):
    """E - E0 equals the work of f R e3 on an open-loop run (torque-free, tumbling body)."""
    st = PlantState(position=np.array([0, 0, 5.0]), velocity=np.array([0.3, -0.2, 0.1]),
                    swing=np.array([0.9, -0.6]), swing_rate=np.array([1.5, -2.0]),
                    rotation=rot_x(0.2), angular_velocity=np.array([0.4, -0.3, 0.2]))
    plant = Plant(vehicle, st)
    f = 0.9 * vehicle.hover_thrust_n
    e0 = total_energy(vehicle, plant.state)
    work = 0.0
    dt = 1e-3
    power_prev = f * plant.state.rotation[:, 2] @ plant.state.velocity
    for _ in range(3000):
        s = plant.step(f, np.zeros(3), dt)
        power = f * s.rotation[:, 2] @ s.velocity
        work += 0.5 * (power + power_prev) * dt
        power_prev = power
    assert abs(total_energy(vehicle, plant.state) - e0 - work) < 1e-5 * (abs(work) + 1.0)
    assert abs(work) > 1.0  # the check is not vacuous


def test_small_swing_period(vehicle):
    """Small swing with the quad free under hover thrust: the period is 2 pi sqrt(l_eff/g)
    with the effective length l M/(M+m) (the pair swings about its centre of mass)."""
    plant = Plant(vehicle, PlantState(swing=np.array([0.02, 0.0])))
    xs = []
    for _ in range(4000):
        # thrust cancels gravity of both bodies; the quad is free to move with the swing
        xs.append(plant.step(vehicle.hover_thrust_n, np.zeros(3), 1e-3).swing[0])
    xs = np.array(xs)
    crossings = np.nonzero((xs[:-1] > 0) & (xs[1:] <= 0))[0]
    period = np.mean(np.diff(crossings)) * 1e-3
    l_eff = vehicle.cable_length_m * vehicle.mass_quad_kg / vehicle.total_mass_kg
    assert period == pytest.approx(2 * math.pi * math.sqrt(l_eff / vehicle.gravity_m_s2),
                                   rel=2e-3)


def test_rotation_stays_on_so3(vehicle):
    plant = Plant(vehicle, PlantState(angular_velocity=np.array([3.0, -2.0, 5.0])))
    for _ in range(50):
        st = plant.step(vehicle.hover_thrust_n, np.array([0.01, -0.02, 0.003]), 0.02)
    np.testing.assert_allclose(st.rotation.T @ st.rotation, np.eye(3), atol=1e-12)
    assert np.linalg.det(st.rotation) == pytest.approx(1.0, abs=1e-12)


def test_payload_position(vehicle):
    plant = Plant(vehicle, PlantState(position=np.array([1, 2, 3.0]), swing=np.array([0.3, -0.2])))
    offset = np.array(payload_offset([0.3, -0.2]))
    np.testing.assert_allclose(plant.payload_position,
                               [1, 2, 3.0] + vehicle.cable_length_m * offset)
    assert np.linalg.norm(offset) == pytest.approx(1.0)


def test_payload_offset_rate_is_its_derivative():
    """p' = B(Theta) Theta', the term chi' of the FTDO and mu' of (25) are made of."""
    rng = np.random.default_rng(0)
    h = 1e-6
    for _ in range(20):
        swing, rate = rng.uniform(-1.4, 1.4, 2), rng.uniform(-2.0, 2.0, 2)
        numeric = (np.array(payload_offset(swing + h * rate))
                   - np.array(payload_offset(swing - h * rate))) / (2 * h)
        np.testing.assert_allclose(payload_offset_rate(swing, rate), numeric, atol=1e-8)


def test_bad_step_is_refused(vehicle):
    with pytest.raises(ValueError):
        Plant(vehicle).step(1.0, np.zeros(3), 0.0)
