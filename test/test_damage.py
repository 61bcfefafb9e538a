"""Blade-damage model and mixer (Remark 2)."""

import numpy as np
import pytest

from fts_aerial.core.damage import Mixer, blade_damage_coefficients, mixer_matrix


@pytest.mark.parametrize('fraction, lift_loss, torque_loss', [
    (0.3, 0.657, 0.7599), (0.2, 0.488, 0.5904), (0.1, 0.271, 0.3439)])
def test_paper_percentages(fraction, lift_loss, torque_loss):
    zeta_f, zeta_tau = blade_damage_coefficients(fraction)
    assert 1 - zeta_f == pytest.approx(lift_loss, abs=5e-5)
    assert 1 - zeta_tau == pytest.approx(torque_loss, abs=5e-5)


@pytest.mark.parametrize('bad', [-0.1, 1.0, 1.2, float('nan')])
def test_bad_fraction_is_refused(bad):
    with pytest.raises(ValueError, match='fraction'):
        blade_damage_coefficients(bad)


def test_healthy_mixer_round_trip(vehicle):
    mixer = Mixer(vehicle)
    rng = np.random.default_rng(3)
    for _ in range(50):
        f = vehicle.hover_thrust_n * rng.uniform(0.8, 1.2)
        tau = rng.uniform(-0.05, 0.05, 3) * np.array([1, 1, 0.2])
        out = mixer.apply(f, tau)
        assert not out.saturated
        assert out.thrust_n == pytest.approx(f, rel=1e-12)
        np.testing.assert_allclose(out.torque_nm, tau, atol=1e-12)
        # the speeds really produce that wrench through the Remark 2 matrix
        np.testing.assert_allclose(mixer_matrix(vehicle) @ out.motor_speeds_rad_s ** 2,
                                   [f, *tau], atol=1e-9)


def test_damage_removes_the_paper_share_of_a_rotor(vehicle):
    mixer = Mixer(vehicle)
    f = vehicle.hover_thrust_n
    healthy = mixer.apply(f, np.zeros(3))
    mixer.set_damage(1, 0.3)
    assert (mixer.zeta_f[0], mixer.zeta_tau[0]) == blade_damage_coefficients(0.3)
    damaged = mixer.apply(f, np.zeros(3))
    # same speeds, rotor 1 keeps 34.3% of its lift: total loses 0.657/4 of the hover thrust
    np.testing.assert_allclose(damaged.motor_speeds_rad_s, healthy.motor_speeds_rad_s)
    assert damaged.thrust_n == pytest.approx(f * (1 - 0.657 / 4), rel=1e-3)
    assert damaged.nominal_thrust_n == pytest.approx(f)
    # rotor 1 sits at +roll +pitch arm: losing its lift gives negative tau_1, tau_2
    assert damaged.torque_nm[0] < 0 and damaged.torque_nm[1] < 0


def test_clipping_reports_saturation_and_feasible_wrench(vehicle):
    mixer = Mixer(vehicle)
    out = mixer.apply(100.0 * vehicle.hover_thrust_n, np.zeros(3))
    assert out.saturated
    assert np.all(out.motor_speeds_rad_s <= vehicle.motor_speed_max_rad_s + 1e-9)
    f, tau = mixer.nominal_feasible(100.0 * vehicle.hover_thrust_n, np.zeros(3))
    assert f == pytest.approx(vehicle.max_thrust_n)
    assert vehicle.max_thrust_n == pytest.approx(
        4 * vehicle.thrust_coeff * vehicle.motor_speed_max_rad_s ** 2)
    with pytest.raises(ValueError):
        mixer.set_damage(5, 0.1)
