"""The rough world's effects (core/effects.py): each against its closed form.

The ideal world stays the plant of (1)-(8) bit for bit; the motor lag is the exact exponential
with its two time constants; the drags are the documented forces; a force on the payload
enters (1) as its generalised force (the work it does is the energy the system gains); the
turbulence has the Dryden intensity and correlation; the imbalance's substep force carries
the exact impulse; the keys are strict. The compiled kernel flies the same effects
(test_campaign_kernel.py).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from fts_aerial.core import effects as fx
from fts_aerial.core.damage import Mixer
from fts_aerial.core.params import Fields, ParamsError
from fts_aerial.core.plant import (GroundParams, Plant, PlantState, hybrid_advance,
                                   hybrid_energy, payload_state, plant_constants,
                                   ground_constants)


@pytest.fixture(scope='module')
def f450():
    from fts_aerial.core.scenario import load_scenario
    return load_scenario('flight_blade_damage').vehicle


def _hover_speeds(vehicle, scale=1.0):
    w = scale * math.sqrt(vehicle.hover_thrust_n / (4 * vehicle.thrust_coeff))
    return (w, w, w, w)


def _world(vehicle, effects, *, state=None, ground=None, seed=0):
    plant = Plant(vehicle, state or PlantState(position=np.array([0.0, 0.0, 2.0])),
                  ground=ground)
    return fx.RotorWorld(plant, effects, seed)


def test_the_ideal_world_is_the_plant_of_the_paper_bit_for_bit(f450):
    mixer = Mixer(f450)
    mixer.set_damage(2, 0.2)
    world = _world(f450, fx.WorldEffects())
    plant = Plant(f450, PlantState(position=np.array([0.0, 0.0, 2.0])))
    rng = np.random.default_rng(1)
    t = 0.0
    for _ in range(50):
        out = mixer.apply(f450.hover_thrust_n * rng.uniform(0.9, 1.1), rng.normal(size=3) * 0.02)
        dt = rng.uniform(0.001, 0.012)
        world.advance(t, tuple(out.motor_speeds_rad_s), mixer.actual_rows, dt)
        plant.step(out.thrust_n, out.torque_nm, dt)
        t += dt
        assert world.plant.hybrid_state == plant.hybrid_state


def test_motor_lag_is_the_exact_exponential_up_and_down(f450):
    motors = fx.MotorModel(time_constant_up_s=0.0125, time_constant_down_s=0.025)
    world = _world(f450, fx.WorldEffects(motors=motors))
    w0 = world.e[0]
    rows = Mixer(f450).actual_rows
    up = tuple(1.1 * w0 for _ in range(4))
    # 12.5 ms in uneven pieces: one time constant up, wherever the substeps fall
    for dt in (0.003, 0.0047, 0.0048):
        world.advance(0.0, up, rows, dt)
    assert world.e[0] == pytest.approx(up[0] - (up[0] - w0) * math.exp(-1.0), rel=1e-12)
    w1 = world.e[0]
    down = tuple(0.8 * w0 for _ in range(4))
    world.advance(0.0125, down, rows, 0.025)
    assert world.e[0] == pytest.approx(down[0] + (w1 - down[0]) * math.exp(-1.0), rel=1e-12)
    # the thrust lags with them: the vehicle has not yet felt the full drop
    assert fx.motor_lag(100.0, 200.0, 0.01, 0.02, 0.01) == pytest.approx(200 - 100 / math.e)


def test_motor_speed_noise_is_a_gauss_markov_process_from_the_seed(f450):
    """Each rotor's own process: the stationary std, e^-1 one correlation time later, the four
    rotors independent; blocks as time goes on or one long draw give the same samples."""
    motors = fx.MotorModel(speed_noise_std_rad_s=20.0, speed_noise_time_constant_s=0.01)
    noise = fx.MotorNoise(motors, seed=3)
    samples = noise.cover(400.0)
    assert samples.shape[1] == 4
    assert samples.std(axis=0) == pytest.approx([20.0] * 4, rel=0.05)
    lag = int(round(0.01 / noise.period_s))
    for i in range(4):
        x = samples[:, i] - samples[:, i].mean()
        assert np.mean(x[:-lag] * x[lag:]) / x.var() == pytest.approx(math.exp(-1.0), abs=0.03)
    assert np.abs(np.corrcoef(samples.T) - np.eye(4)).max() < 0.05
    again = fx.MotorNoise(motors, seed=3)
    again.cover(1.0)
    assert np.array_equal(again.cover(400.0), samples)
    assert fx.motor_noise_at(samples, 0.0105) == pytest.approx(
        tuple(0.5 * (samples[10] + samples[11])), rel=1e-12)
    # without a std there is no noise, and the world is what it was
    assert fx.MotorNoise(fx.MotorModel(), seed=3).motors is None
    assert fx.effects_pack(fx.WorldEffects(motors=fx.MotorModel()), f450, None,
                           0).ec[fx.EC_MOTOR_NOISE] == 0.0


def test_motor_speed_noise_shakes_the_thrust_by_its_linearisation(f450):
    """At hover speed w each rotor's noise n moves its thrust by 2 k_T w n: the collective
    thrust's std is 2 k_T w sigma sqrt(4); the lag's own state stays noise free."""
    sigma = 10.0
    motors = fx.MotorModel(speed_noise_std_rad_s=sigma, speed_noise_time_constant_s=0.02)
    world = _world(f450, fx.WorldEffects(motors=motors), seed=4)
    speeds = _hover_speeds(f450)
    rows = Mixer(f450).actual_rows
    thrust = []
    for k in range(20000):  # 20 s of 1 ms steps
        world.advance(k * 1e-3, speeds, rows, 1e-3)
        thrust.append(world.plant.last_input[0])
        world.plant.reset(PlantState(position=np.array([0.0, 0.0, 2.0])))
    expected = 2.0 * f450.thrust_coeff * speeds[0] * sigma * 2.0
    assert np.std(thrust) == pytest.approx(expected, rel=0.1)
    assert np.mean(thrust) == pytest.approx(f450.hover_thrust_n, rel=2e-3)
    assert world.e[:4] == pytest.approx(speeds, rel=1e-9)


def _input(vehicle, effects, y, w, speeds, t=0.0, h=1e-3, ground=None, air=None):
    plant = Plant(vehicle, PlantState(position=np.array([0.0, 0.0, 2.0])), ground=ground)
    pack = fx.effects_pack(effects, vehicle, ground, 0)
    air = air if air is not None else (pack.air.cover(t + 1.0) if effects.wind else
                                       np.zeros((2, 3)))
    e = fx.effects_state(speeds)
    return fx._effects_input(plant.constants, pack.ec, air, pack.imbalance, y, w, e, speeds,
                             speeds, Mixer(vehicle).actual_rows, vehicle.arm_length_m, t, h)


def _y(vehicle, velocity=(0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0), z=2.0):
    y, w = Plant(vehicle, PlantState(position=np.array([0.0, 0.0, z]),
                                     velocity=np.array(velocity),
                                     angular_velocity=np.array(omega))).hybrid_state
    return y, w


def test_rotor_drag_and_flapping_moment_oppose_the_air_relative_velocity(f450):
    k, km = 1.75e-4, 1e-6
    effects = fx.WorldEffects(drag=fx.DragModel(k, km, 0.0))
    speeds = _hover_speeds(f450)
    y, w = _y(f450, velocity=(1.5, -0.5, 0.3))
    u, _ = _input(f450, effects, y, w, speeds)
    total = sum(speeds)
    # F = -k sum|w| v_perp, level: the in-plane part of v, none along the thrust axis
    assert u[4:7] == pytest.approx((-k * total * 1.5, k * total * 0.5, 0.0), rel=1e-12)
    # moving forward (+x) the flapping moment pitches the nose up (negative about body y)
    assert u[7:10] == pytest.approx((km * total * -0.5, -km * total * 1.5, 0.0), abs=1e-15)
    # at rest in a wind it pushes along the wind
    calm = fx.WorldEffects(drag=fx.DragModel(k, 0.0, 0.0),
                           wind=fx.WindModel(velocity_m_s=(2.0, 0.0, 0.0)))
    y0, w0 = _y(f450)
    u, _ = _input(f450, calm, y0, w0, speeds)
    assert u[4] == pytest.approx(k * total * 2.0, rel=1e-12)
    # a damaged rotor turns faster than the others: its drag differs and the hubs' drag turns
    # the vehicle about z (the in-plane forces at the hubs)
    uneven = (speeds[0] * 1.2, speeds[1], speeds[2], speeds[3])
    u, _ = _input(f450, calm, y0, w0, uneven)
    assert u[9] != 0.0


def test_axial_inflow_takes_thrust_in_a_climb_and_damps_the_roll(f450):
    kz = 7e-4
    effects = fx.WorldEffects(drag=fx.DragModel(0.0, 0.0, 0.0, kz))
    speeds = _hover_speeds(f450)
    y, w = _y(f450, velocity=(0.0, 0.0, 0.8))
    u, _ = _input(f450, effects, y, w, speeds)
    assert u[6] == pytest.approx(-kz * sum(speeds) * 0.8, rel=1e-12)
    # rolling at p: the hubs on +y climb, those on -y sink: a moment against the roll
    p = 0.5
    y, w = _y(f450, omega=(p, 0.0, 0.0))
    u, _ = _input(f450, effects, y, w, speeds)
    d = f450.arm_length_m * math.sqrt(2.0) / 2.0
    assert u[7] == pytest.approx(-kz * speeds[0] * p * 4 * d * d, rel=1e-9)
    assert abs(u[6]) < 1e-12  # the climbing and sinking hubs cancel


def test_body_and_payload_drag_are_quadratic_in_the_air_relative_velocity(f450):
    kb, ap = 0.05, 0.02
    effects = fx.WorldEffects(drag=fx.DragModel(0.0, 0.0, kb), payload_drag=fx.PayloadDrag(ap),
                              wind=fx.WindModel(velocity_m_s=(0.0, 1.0, 0.0)))
    y, w = _y(f450, velocity=(2.0, 0.0, 0.0))
    u, _ = _input(f450, effects, y, w, _hover_speeds(f450))
    rel = np.array([2.0, -1.0, 0.0])
    assert u[4:7] == pytest.approx(tuple(-kb * np.linalg.norm(rel) * rel), rel=1e-12)
    kp = 0.5 * 1.204 * ap
    assert u[10:13] == pytest.approx(tuple(-kp * np.linalg.norm(rel) * rel), rel=1e-12)


def test_a_force_on_the_payload_does_the_work_the_system_gains(f450):
    """(1) with F_p: dE/dt = f R e3 . gamma' + F_p . gamma_p' (torque-free, Omega = 0)."""
    c, gc = plant_constants(f450), ground_constants(None)
    y, w = Plant(f450, PlantState(position=np.array([0.0, 0.0, 2.0]),
                                  swing=np.array([0.3, -0.2]),
                                  swing_rate=np.array([0.5, 0.4]))).hybrid_state
    f = 0.9 * f450.hover_thrust_n
    fp = (0.4, -0.3, 0.6)
    u = (f, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0) + fp
    e0 = hybrid_energy(c, y, w)
    work = 0.0
    h = 1e-4

    def power(y, w):
        vp = payload_state(c, y, w)[1]
        return f * y[5] + sum(a * b for a, b in zip(fp, vp))  # level: R e3 = e3

    p0 = power(y, w)
    for _ in range(5000):
        y, w, _ = hybrid_advance(c, gc, y, w, u, h)
        p1 = power(y, w)
        work += 0.5 * (p0 + p1) * h
        p0 = p1
    assert w[0] == 0.0  # taut all along
    assert hybrid_energy(c, y, w) - e0 == pytest.approx(work, rel=1e-5)


def test_turbulence_has_the_dryden_intensity_and_correlation():
    sigma, length, v = (0.4, 0.3, 0.2), (2.0, 1.5, 1.0), 1.0
    wind = fx.WindModel(velocity_m_s=(1.0, 0.0, 0.0),
                        turbulence=fx.Turbulence(sigma, length, v, 'indoor'))
    air = fx.AirField(wind, seed=5)
    samples = air.cover(4000.0)
    turb = samples - np.array([1.0, 0.0, 0.0])
    assert turb.std(axis=0) == pytest.approx(sigma, rel=0.08)
    # x: first order, correlation e^-1 one time constant L / V later
    lag = int(round(length[0] / v / air.period_s))
    x = turb[:, 0] - turb[:, 0].mean()
    assert np.mean(x[:-lag] * x[lag:]) / x.var() == pytest.approx(math.exp(-1.0), abs=0.05)
    # blocks as time goes on or one long draw: the same samples
    again = fx.AirField(wind, seed=5)
    again.cover(10.0)
    assert np.array_equal(again.cover(4000.0)[:len(samples)], samples[:len(again.samples)])
    # another seed, another air
    assert not np.array_equal(fx.AirField(wind, seed=6).cover(10.0), samples[:1026 * 2][:len(
        fx.AirField(wind, seed=6).cover(10.0))])


def test_a_gust_is_one_minus_cosine_with_its_peak_at_mid_duration():
    gust = fx.Gust(start_s=2.0, duration_s=1.0, velocity_m_s=(1.0, -2.0, 0.0))
    air = fx.AirField(fx.WindModel(gusts=(gust,)), seed=0)
    s = air.cover(5.0)
    t = np.arange(len(s)) * air.period_s
    assert s[np.argmin(abs(t - 2.5))] == pytest.approx((1.0, -2.0, 0.0))
    assert np.all(s[t < 2.0] == 0.0) and np.all(s[t > 3.0 + 1e-9] == 0.0)
    assert fx.air_velocity(s, air.period_s, 2.25) == pytest.approx(
        tuple(0.5 * (1 - math.cos(0.5 * math.pi)) * np.array([1.0, -2.0, 0.0])))


def test_dryden_low_altitude_parameters():
    sigma, length = fx.dryden_parameters(7.7, 30 * 0.3048)
    h = 30.0
    assert length[2] == pytest.approx(h * 0.3048)
    assert length[0] == pytest.approx(h / (0.177 + 0.000823 * h) ** 1.2 * 0.3048)
    assert sigma[2] == pytest.approx(0.77)
    assert sigma[0] == pytest.approx(0.77 / (0.177 + 0.000823 * h) ** 0.4)


def test_ground_effect_raises_the_thrust_near_the_floor(f450):
    r = 0.127
    assert fx.ground_effect_ratio(r, r) == pytest.approx(1.0 / (1.0 - 1.0 / 16.0))
    assert fx.ground_effect_ratio(r, 0.0) == pytest.approx(1.0 / (1.0 - 0.25))  # held at R/2
    ground = GroundParams()
    effects = fx.WorldEffects(ground_effect=fx.GroundEffect(r))
    speeds = _hover_speeds(f450)
    for z, expected in ((0.2, 1.0 / (1.0 - (r / 0.8) ** 2)), (5.0, 1.0 / (1.0 - (r / 20) ** 2))):
        y, w = _y(f450, z=z)
        u, _ = _input(f450, effects, y, w, speeds, ground=ground)
        assert u[0] == pytest.approx(f450.hover_thrust_n * expected, rel=1e-9)
        assert u[3] == pytest.approx(0.0, abs=1e-9)  # the drag torques still cancel


def test_the_imbalance_force_carries_the_exact_impulse_of_the_rotating_mass(f450):
    mr, omega = 2e-4 * 0.11, 700.0
    imb = np.array([[mr, 0.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    ec = list(fx.effects_pack(fx.WorldEffects(blade_imbalance=fx.BladeImbalance(
        (1,), (2e-4,), (0.11,), (0.0,))), f450, None, 0).ec)
    y, _ = _y(f450)
    rows = Mixer(f450).actual_rows
    phase, h = 0.3, 1e-3
    out = fx._rotor_input(0, tuple(ec), imb, rows, f450.arm_length_m, y, 0.0, 0.0,
                          (0.0, 0.0, 0.0), omega, omega, phase, 0.0, h)
    spin = fx.ROTOR_SPIN[0]
    # impulse of m r w^2 (cos phi, sin phi) over phi = phase + spin w t, t in [0, h]
    p1 = phase + spin * omega * h
    impulse = (mr * omega * (math.sin(p1) - math.sin(phase)) * spin,
               mr * omega * (math.cos(phase) - math.cos(p1)) * spin)
    assert out[4] * h == pytest.approx(impulse[0], rel=1e-12)
    assert out[5] * h == pytest.approx(impulse[1], rel=1e-12)
    assert out[9] == pytest.approx(p1 % (2 * math.pi))
    # it shakes the vehicle and no more: the velocity it gives stays within the rotating
    # momentum m r w over the vehicle's mass, and it grows nothing
    imbalanced = fx.WorldEffects(blade_imbalance=fx.BladeImbalance((1,), (2e-4,), (0.11,),
                                                                   (0.0,)))
    world, ref = _world(f450, imbalanced), _world(f450, fx.WorldEffects())
    speeds = _hover_speeds(f450)
    bound = 2.0 * mr * speeds[0] / f450.mass_quad_kg
    dv = []
    for k in range(300):
        world.advance(k * 1e-3, speeds, rows, 1e-3)
        ref.advance(k * 1e-3, speeds, rows, 1e-3)
        dv.append(np.array(world.plant.state.velocity) - np.array(ref.plant.state.velocity))
    dv = np.abs(np.array(dv))
    assert 0.1 * bound < dv.max() < bound


def test_battery_sag_slows_the_motors_by_the_voltage_ratio(f450):
    battery = fx.Battery((0.0, 600.0), (16.8, 14.0))
    world = _world(f450, fx.WorldEffects(battery=battery))
    speeds = _hover_speeds(f450)
    world.advance(300.0, speeds, Mixer(f450).actual_rows, 1e-3)
    assert world.e[0] == pytest.approx(speeds[0] * (16.8 + 14.0) / 2 / 16.8, rel=1e-9)
    curve = np.array([[0.0, 1.0], [10.0, 0.9], [20.0, 0.8]])
    assert fx.battery_scale(curve, 15.0) == pytest.approx(0.85)
    assert fx.battery_scale(curve, 99.0) == pytest.approx(0.8)


def _load(mapping, ground=None):
    return fx.effects_from_fields(Fields(mapping, 'test.yaml', 'scenario.'), 0.127, ground)


def test_the_keys_are_strict_and_say_what_is_wrong():
    full = _load({
        'motors': {'time_constant_up_s': 0.02},
        'drag': {'body_drag_n_s2_m2': 0.03},
        'payload_drag': {'drag_area_m2': 0.005},
        'wind': {'velocity_m_s': [1.0, 0.0, 0.0],
                 'gusts': {'start_s': [1.0], 'duration_s': [0.5],
                           'velocity_m_s': [0.0, 2.0, 0.0]},
                 'turbulence': {'model': 'dryden', 'wind_speed_20ft_m_s': 7.7,
                                'altitude_m': 2.0}},
        'ground_effect': {},
        'blade_imbalance': {'rotor': [2], 'mass_kg': [3e-4], 'radius_m': [0.11],
                            'time_s': [1.0]},
        'battery': {'voltage_full_v': 16.8, 'voltage_empty_v': 14.0, 'endurance_s': 600.0},
    }, GroundParams())
    assert full.motors == fx.MotorModel(0.02, 0.025)
    noisy = _load({'motors': {'speed_noise_std_rad_s': 15.0, 'speed_noise_time_constant_s': 0.05}})
    assert noisy.motors == fx.MotorModel(0.0125, 0.025, 15.0, 0.05)
    assert fx.effects_mapping(noisy)['motors']['speed_noise_std_rad_s'] == 15.0
    assert full.drag == fx.DragModel(1.75e-4, 1e-6, 0.03)
    assert full.ground_effect == fx.GroundEffect(0.127)
    assert full.wind.turbulence.model == 'dryden' and full.wind.gusts[0].velocity_m_s == \
        (0.0, 2.0, 0.0)
    assert not full.ideal and _load({}).ideal
    cases = [
        ({'motors': {'tau': 0.1}}, 'scenario.motors.tau', 'unknown key'),
        ({'motors': {'speed_noise_std_rad_s': -1.0}}, 'scenario.motors.speed_noise_std_rad_s',
         '>= 0'),
        ({'wind': {'turbulence': {'model': 'storm'}}}, 'scenario.wind.turbulence.model',
         'must be one of'),
        ({'wind': {'gusts': {'start_s': [1.0], 'duration_s': [0.5], 'velocity_m_s': [1.0]}}},
         'scenario.wind.gusts.velocity_m_s', 'three numbers'),
        ({'ground_effect': {'radius': 0.1}}, 'scenario.ground_effect.radius', 'unknown key'),
        ({'blade_imbalance': {'rotor': [5], 'mass_kg': [1e-4], 'radius_m': [0.1],
                              'time_s': [0.0]}}, 'scenario.blade_imbalance.rotor[0]', '1..4'),
        ({'battery': {'curve_time_s': [0.0, 5.0, 4.0], 'curve_voltage_v': [16, 15, 14]}},
         'scenario.battery.curve_time_s', 'increasing'),
        ({'drag': {'rotor_drag_coefficient': -1.0}}, 'scenario.drag.rotor_drag_coefficient',
         '>= 0'),
    ]
    for mapping, key, why in cases:
        with pytest.raises(ParamsError) as err:
            _load(mapping)
        assert err.value.key == key and why in err.value.why, (mapping, err.value)


def test_a_scenario_overlay_flies_the_effects_in_fts_sim(tmp_path):
    """In a steady wind the FTDO's force estimate settles on the drag the wind makes."""
    from fts_aerial.core.scenario import load_scenario
    from fts_aerial.sim.runner import run_closed_loop
    overlay = tmp_path / 'windy.yaml'
    overlay.write_text("""\
/fts/plant:
  ros__parameters:
    scenario:
      drag: {rotor_drag_coefficient: 1.75e-4, rolling_moment_coefficient: 0.0,
             body_drag_n_s2_m2: 0.05}
      wind: {velocity_m_s: [1.5, 0.0, 0.0]}
      motors: {time_constant_up_s: 0.0125, time_constant_down_s: 0.025}
""")
    base = load_scenario('hover_blade_damage')
    scenario = replace(load_scenario('hover_blade_damage', [overlay]), damage=())
    assert scenario.effects.wind is not None and base.effects.ideal
    log = run_closed_loop(scenario.with_duration(8.0), 'proposed').arrays()
    veh = scenario.vehicle
    speeds = log['motor_speeds_rad_s'][-100:].sum(axis=1).mean()
    drag = 1.75e-4 * speeds * 1.5 + 0.05 * 1.5 ** 2
    assert log['force_hat_n'][-100:, 0].mean() == pytest.approx(drag, rel=0.1)
    # and it holds its place against it
    assert np.abs(log['position_m'][-100:, 0] - scenario.goal_m[0]).max() < 0.05
    assert veh.mass_quad_kg > 0


def test_the_gyro_has_its_noise_density_and_walking_bias():
    from fts_aerial.core.world import ImuModel, ImuSimulator
    model = ImuModel(gyro_noise_density=0.001, gyro_random_walk=0.0,
                     gyro_turn_on_bias_sigma_rad_s=0.01)
    rate = 100.0
    imu = ImuSimulator(model, seed=3, rate_hz=rate)
    bias = np.array(imu.bias)
    reports = np.array([imu.measure((0.1, 0.0, -0.2))[0] for _ in range(20000)])
    # white noise of std density sqrt(rate) about the true rate plus the turn-on bias
    assert reports.std(axis=0) == pytest.approx([0.001 * math.sqrt(rate)] * 3, rel=0.03)
    assert reports.mean(axis=0) == pytest.approx(np.array([0.1, 0.0, -0.2]) + bias, abs=2e-4)
    assert np.abs(bias).max() > 1e-4  # drawn, not zero
    # the bias walks: its increments over n reports have the std sigma_w sqrt(n / rate)
    walk = ImuSimulator(ImuModel(0.0, 0.01, 0.0), seed=4, rate_hz=rate)
    ends = []
    for _ in range(400):
        walk.bias = (0.0, 0.0, 0.0)
        for _ in range(100):
            walk.measure((0.0, 0.0, 0.0))
        ends.append(walk.bias)
    assert np.std(ends) == pytest.approx(0.01 * math.sqrt(100 / rate), rel=0.1)
    # the autopilot reads the same gyro at its own rate: the density over sqrt(its period)
    ap = ImuSimulator(ImuModel(0.001, 0.0, 0.0), seed=6, rate_hz=rate)
    reads = np.array([ap.autopilot_rate((0.0, 0.0, 0.0), 0.002) for _ in range(20000)])
    assert reads.std(axis=0) == pytest.approx([0.001 / math.sqrt(0.002)] * 3, rel=0.03)
    # no model: exact
    assert ImuSimulator(None, 0, rate).measure((0.1, 0.2, 0.3))[0].tolist() == [0.1, 0.2, 0.3]
    assert ImuSimulator(None, 0, rate).autopilot_rate((0.1, 0.2, 0.3), 0.002).tolist() == \
        [0.1, 0.2, 0.3]
    # the accelerometer: white noise of its density on the specific force
    acc = ImuSimulator(ImuModel(0.0, 0.0, 0.0, 0.004), seed=5, rate_hz=rate)
    forces = np.array([acc.measure((0.0, 0.0, 0.0), (0.0, 0.0, 9.8))[1] for _ in range(20000)])
    assert forces.std(axis=0) == pytest.approx([0.004 * math.sqrt(rate)] * 3, rel=0.03)
    assert forces.mean(axis=0) == pytest.approx([0.0, 0.0, 9.8], abs=1e-3)


def test_the_accelerometer_reads_the_specific_force(f450):
    """At hover on a taut cable: (M + m) g / (M + m) = g up; thrust f: f / (M + m) up; on the
    floor: g up; level free fall with no thrust: nothing."""
    world = _world(f450, fx.WorldEffects())
    rows = Mixer(f450).actual_rows
    speeds = _hover_speeds(f450)
    world.advance(0.0, speeds, rows, 1e-3)
    assert world.specific_force() == pytest.approx((0.0, 0.0, f450.gravity_m_s2), abs=1e-9)
    world.advance(1e-3, _hover_speeds(f450, 1.1), rows, 1e-3)
    assert world.specific_force()[2] == pytest.approx(
        1.21 * f450.hover_thrust_n / f450.total_mass_kg, rel=1e-9)
    world.advance(2e-3, (0.0, 0.0, 0.0, 0.0), rows, 1e-3)
    assert world.specific_force() == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    plant = Plant(f450, PlantState(position=np.array([0.0, 0.0, 0.1])), ground=GroundParams(),
                  payload_position_m=(0.5, 0.0, 0.0))
    floor = fx.RotorWorld(plant, fx.WorldEffects(), 0)
    assert floor.plant.vehicle_mode == 'landed'
    assert floor.specific_force() == pytest.approx((0.0, 0.0, f450.gravity_m_s2))


def test_the_link_delays_every_command_and_rounds_the_setpoint_to_float32():
    """With command_latency_s L the rotors get nothing for the first L: the system falls
    freely, z drops g L^2 / 2; MAVLink's float32 fields move R_sp and u by at most ~1e-7."""
    from fts_aerial.core import vec3
    from fts_aerial.core.autopilot import LinkModel, float32_setpoint
    from fts_aerial.core.scenario import load_scenario
    from fts_aerial.sim.runner import run_closed_loop
    base = load_scenario('flight_blade_damage')
    lat = 0.05
    log = run_closed_loop(replace(base, link=LinkModel(lat)).with_duration(0.2),
                          'proposed').arrays()
    t, z = log['t_s'], log['position_m'][:, 2]
    g = base.vehicle.gravity_m_s2
    k = int(np.argmin(abs(t - (t[0] + 0.04))))  # before the first command arrives
    assert z[0] - z[k] == pytest.approx(0.5 * g * (t[k] ** 2 - t[0] ** 2), rel=1e-6)
    assert log['motor_speeds_rad_s'][0].min() > 100.0  # yet commands were sent from t = 0
    r = vec3.exp_so3((0.1, -0.2, 0.3))
    r32, u32 = float32_setpoint(r, 0.123456789)
    assert max(abs(a - b) for a, b in zip(r32, r)) < 1e-6 and r32 != r
    assert abs(u32 - 0.123456789) < 1e-8 and u32 == float(np.float32(0.123456789))
