"""The hybrid plant: a cable that goes slack and comes taut, a floor for payload and vehicle.

Closed forms (free fall, the jerk's impulse and energy loss, Coulomb sliding, the grounded
cable's tension), invariants (momentum through a jerk) and the taut branch against the
paper's model bit for bit.
"""

import math

import numpy as np
import pytest

from fts_aerial.core.plant import (GroundParams, Plant, PlantState, cable_tension,
                                   ground_constants, hybrid_advance, plant_constants,
                                   rk4_advance)
from fts_aerial.core.so3 import exp_so3


@pytest.fixture()
def f450():
    from fts_aerial.core.scenario import load_scenario
    return load_scenario('flight_blade_damage').vehicle


def test_taut_branch_is_the_papers_plant_bit_for_bit(f450):
    """With the cable taut and the vehicle flying, hybrid_advance is rk4_advance."""
    rng = np.random.default_rng(4)
    c = plant_constants(f450)
    for gc in (ground_constants(None), ground_constants(GroundParams(floor_z_m=-50.0))):
        st = PlantState(position=np.array([0.2, -0.1, 1.5]), velocity=rng.normal(size=3) * 0.3,
                        swing=rng.uniform(-0.3, 0.3, 2), swing_rate=rng.uniform(-1, 1, 2),
                        rotation=exp_so3(rng.uniform(-0.2, 0.2, 3)),
                        angular_velocity=rng.normal(size=3) * 0.2)
        y_ref = Plant(f450, st).hybrid_state[0]
        y, w = y_ref, (0.0,) * 8
        for _ in range(200):
            u = (f450.hover_thrust_n * rng.uniform(0.8, 1.2), *rng.normal(size=3) * 0.01,
                 *rng.normal(size=3) * 0.1, *rng.normal(size=3) * 0.001,
                 *rng.normal(size=3) * 0.05)  # F_p: a force on the payload
            dt = rng.uniform(0.0005, 0.012)
            y_ref = rk4_advance(c, y_ref, u, dt)
            y, w, events = hybrid_advance(c, gc, y, w, u, dt)
            assert events == 0 and w[0] == 0.0
            assert y == y_ref


def test_tension_closed_form(f450):
    m, g = f450.mass_payload_kg, f450.gravity_m_s2
    plant = Plant(f450, PlantState(position=np.array([0, 0, 2.0])))
    plant.step(f450.hover_thrust_n, np.zeros(3), 1e-3)
    assert plant.tension() == pytest.approx(m * g, rel=1e-9)  # hover: the payload's weight
    c = plant_constants(f450)
    # a payload whirling at Theta' with no thrust: only the centripetal term, M m/(M+m) l w^2
    y = Plant(f450, PlantState(position=np.array([0, 0, 2.0]), swing_rate=np.array([0, 2.0]))
              ).hybrid_state[0]
    mu = f450.mass_quad_kg * m / f450.total_mass_kg
    assert cable_tension(c, y, (0.0,) * 13) == pytest.approx(mu * f450.cable_length_m * 4.0)
    # a force P pulling the payload down, the vehicle in free fall: M/(M+m) P
    y0 = Plant(f450, PlantState(position=np.array([0, 0, 2.0]))).hybrid_state[0]
    pull = (0.0,) * 10 + (0.0, 0.0, -3.0)
    assert cable_tension(c, y0, pull) == pytest.approx(
        f450.mass_quad_kg / f450.total_mass_kg * 3.0, rel=1e-12)


def test_a_push_towards_the_payload_slackens_the_cable(f450):
    """Free fall plus a downward shove of the vehicle: the tension would be negative."""
    plant = Plant(f450, PlantState(position=np.array([0, 0, 5.0])))
    plant.step(0.0, np.zeros(3), 0.05, force_disturbance_world=np.array([0, 0, -10.0]))
    assert plant.cable_mode == 'slack'
    assert plant.transitions[0][1] == 'cable slack'
    # the switch is found at the end of the first 1 ms substep, which both flew together;
    # then the payload falls freely, the vehicle faster (its own weight and the shove)
    g, big_m, mt = f450.gravity_m_s2, f450.mass_quad_kg, f450.total_mass_kg
    assert plant.payload_velocity[2] == pytest.approx(-g * 0.05 - 10.0 / mt * 1e-3, rel=1e-9)
    assert plant.state.velocity[2] == pytest.approx(
        -g * 0.05 - 10.0 / mt * 1e-3 - 10.0 / big_m * 0.049, rel=1e-9)


def test_jerk_keeps_momentum_and_loses_the_relative_energy(f450):
    """Payload in free fall from the vehicle's side, vehicle held by M g: at |d| = l the jerk
    takes out s = sqrt(2 g l) along the cable: momentum kept, 1/2 M m/(M+m) s^2 lost."""
    big_m, m, l, g = (f450.mass_quad_kg, f450.mass_payload_kg, f450.cable_length_m,
                      f450.gravity_m_s2)
    start = np.array([0.0, 0.0, 5.0])
    plant = Plant(f450, PlantState(position=start), payload_position_m=start + [0, 0, -1e-6])
    assert plant.cable_mode == 'slack'
    hold = big_m * g  # the vehicle alone, hovering
    t_fall = math.sqrt(2.0 * (l - 1e-6) / g)
    steps = int(t_fall / 1e-3)
    for _ in range(steps):
        plant.step(hold, np.zeros(3), 1e-3)
    assert plant.cable_mode == 'slack'
    e0, p0 = plant.energy(), plant.momentum()
    s = -plant.payload_velocity[2]
    dt = 2e-4
    while plant.cable_mode == 'slack':
        e0, p0, s = plant.energy(), plant.momentum(), -plant.payload_velocity[2]
        plant.step(hold, np.zeros(3), dt)
    assert [w for _, w in plant.transitions] == ['cable taut']
    # the step's external impulse (the payload's weight) and the jerk's loss, to O(dt)
    np.testing.assert_allclose(plant.momentum(), p0 + [0, 0, -m * g * dt], atol=m * g * dt)
    loss = 0.5 * big_m * m / (big_m + m) * s * s
    assert s == pytest.approx(math.sqrt(2 * g * l), rel=1e-2)
    assert e0 - plant.energy() == pytest.approx(loss, rel=0.05)
    # after the jerk: the common velocity, taut, payload straight below at the cable's length
    v_common = -m * s / (big_m + m)
    assert plant.state.velocity[2] == pytest.approx(v_common, abs=0.02)
    assert plant.payload_velocity[2] == pytest.approx(v_common, abs=0.02)
    assert np.linalg.norm(plant.payload_position - plant.state.position) == pytest.approx(l)


def test_a_dropped_payload_comes_to_rest_on_the_floor(f450):
    """Vehicle hovering at 0.8 m (below the cable's length), payload let go at 0.6 m with
    0.5 m/s sideways: it lands after sqrt(2 h / g) and slides v^2 / (2 mu g) to rest."""
    ground = GroundParams(payload_friction=0.4)
    g = f450.gravity_m_s2
    plant = Plant(f450, PlantState(position=np.array([0, 0, 0.8])), ground=ground,
                  payload_position_m=[0.2, 0.0, 0.6])
    plant.reset(PlantState(position=np.array([0, 0, 0.8])),
                payload_position_m=[0.2, 0.0, 0.6], payload_velocity_m_s=[0.5, 0.0, 0.0])
    for _ in range(300):
        plant.step(f450.mass_quad_kg * g, np.zeros(3), 0.01)
    events = dict((w, t) for t, w in plant.transitions)
    assert events['payload on the floor'] == pytest.approx(math.sqrt(2 * 0.6 / g), abs=0.011)
    assert plant.cable_mode == 'resting'
    np.testing.assert_allclose(plant.payload_velocity, 0.0, atol=1e-12)
    x_land = 0.2 + 0.5 * math.sqrt(2 * 0.6 / g)
    assert plant.payload_position[0] == pytest.approx(x_land + 0.25 / (2 * 0.4 * g), abs=2e-3)
    assert plant.payload_position[2] == 0.0
    np.testing.assert_allclose(plant.state.position, [0, 0, 0.8], atol=1e-9)  # undisturbed


def test_slow_take_off_pulls_then_lifts_the_payload(f450):
    """A climb at 0.1 m/s from the floor: the cable comes taut with the payload left on the
    floor (grounded), the tension rises to the payload's weight, then it lifts off."""
    big_m, m, g, l = (f450.mass_quad_kg, f450.mass_payload_kg, f450.gravity_m_s2,  # noqa: E741
                      f450.cable_length_m)
    plant = Plant(f450, PlantState(position=np.array([0, 0, 0.1])), ground=GroundParams(),
                  payload_position_m=[0.0, 0.0, 0.0])
    assert (plant.vehicle_mode, plant.cable_mode) == ('landed', 'resting')
    integral, modes = 0.0, []
    for _ in range(1400):
        e = 0.1 - plant.state.velocity[2]
        integral += 4.0 * e * 0.01
        plant.step(big_m * (g + 3.0 * e + integral * g), np.zeros(3), 0.01)
        if not modes or modes[-1] != plant.cable_mode:
            modes.append(plant.cable_mode)
        if plant.cable_mode in ('resting', 'grounded'):
            assert plant.payload_position[2] == 0.0
            np.testing.assert_allclose(plant.payload_velocity, 0.0, atol=1e-12)
    assert modes == ['resting', 'grounded', 'taut']
    lifted = [t for t, w in plant.transitions if w == 'payload lifted off']
    taut = [t for t, w in plant.transitions if w == 'cable taut']
    assert lifted and taut and lifted[0] > taut[0]
    assert taut[0] == pytest.approx((l - 0.1) / 0.1, rel=0.05)
    assert plant.tension() == pytest.approx(m * g, rel=0.02)
    assert plant.payload_position[2] > 0.2


def test_a_taut_cable_drags_the_payload_past_the_friction_limit(f450):
    """Vehicle 0.98 m from the payload at 45 deg: the pull T sin 45 against mu (m g - T cos 45)
    -- a strong pull slides the payload towards the vehicle, a weak one does not."""
    l = f450.cable_length_m  # noqa: E741
    g = f450.gravity_m_s2
    off = l / math.sqrt(2.0)
    for thrust, slides in ((f450.mass_quad_kg * g * 1.02, False),
                           (f450.mass_quad_kg * g * 1.1, True)):
        plant = Plant(f450, PlantState(position=np.array([off, 0.0, off])),
                      ground=GroundParams(payload_friction=0.5),
                      payload_position_m=[0.0, 0.0, 0.0])
        plant.step(thrust, np.zeros(3), 1e-3)  # comes taut on the grounded payload
        for _ in range(20):
            plant.step(thrust, np.zeros(3), 5e-3)
        assert plant.cable_mode == 'grounded'
        assert bool(plant.payload_velocity[0] > 1e-3) == slides
        assert np.linalg.norm(plant.payload_position - plant.state.position) == \
            pytest.approx(l, abs=1e-9)


def test_the_vehicle_lands_or_crashes(f450):
    g = f450.gravity_m_s2
    ground = GroundParams()
    for speed, mode in ((0.4, 'landed'), (2.0, 'crashed')):
        plant = Plant(f450, PlantState(position=np.array([0, 0, 0.3]),
                                       velocity=np.array([0.0, 0.0, -speed]),
                                       rotation=exp_so3(np.array([0.05, 0.0, 0.7]))),
                      ground=ground, payload_position_m=[0.3, 0.0, 0.0])
        for _ in range(100):
            plant.step(f450.mass_quad_kg * g, np.zeros(3), 0.01)
        assert plant.vehicle_mode == mode
        st = plant.state
        assert st.position[2] == pytest.approx(ground.vehicle_contact_height_m)
        np.testing.assert_allclose(st.velocity, 0.0)
        if mode == 'landed':  # levelled at its yaw
            assert st.rotation[2, 2] == pytest.approx(1.0)
            assert math.atan2(st.rotation[1, 0], st.rotation[0, 0]) == pytest.approx(0.7,
                                                                                     abs=1e-3)
            plant.step(f450.mass_quad_kg * g * 0.99, np.zeros(3), 0.5)
            assert plant.vehicle_mode == 'landed'
            plant.step(f450.mass_quad_kg * g * 1.2, np.zeros(3), 0.5)
            assert plant.vehicle_mode == 'airborne' and plant.state.position[2] > 0.2
        else:
            plant.step(f450.mass_quad_kg * g * 3.0, np.zeros(3), 0.5)
            assert plant.crashed and plant.state.position[2] == pytest.approx(0.1)


def test_impossible_initial_states_are_refused(f450):
    ground = GroundParams()
    with pytest.raises(ValueError, match='farther than the cable'):
        Plant(f450, PlantState(position=np.array([0, 0, 0.1])), ground=ground,
              payload_position_m=[2.0, 0.0, 0.0])
    with pytest.raises(ValueError, match='below the floor'):
        Plant(f450, PlantState(position=np.array([0, 0, 0.5])), ground=ground)
    with pytest.raises(ValueError, match='standing height'):
        Plant(f450, PlantState(position=np.array([0, 0, 0.05])), ground=ground,
              payload_position_m=[0.3, 0.0, 0.0])
