"""The world model (core/world.py) and the offline runner flying it: mocap noise, losses and
occlusions as the scenario says, the true disturbance in closed form, the failsafe through a
dropout. No DDS."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fts_aerial.core.damage import Mixer
from fts_aerial.core.params import Fields, ParamsError
from fts_aerial.core.timing import NS
from fts_aerial.core.world import (DamageEvent, DamageSchedule, MocapModel, MocapSimulator,
                                   mocap_model_from_fields, true_disturbance)
from fts_aerial.sim.runner import run_closed_loop
from fts_aerial.core.scenario import load_scenario

EYE = np.eye(3)


def _frames(model: MocapModel, n: int):
    sim = MocapSimulator(model)
    return [sim.capture(k * model.period_ns, k * model.period_ns, np.zeros(3), EYE,
                        np.array([0.0, 0.0, -1.0])) for k in range(n)], sim


def test_same_seed_same_frames_and_the_noise_has_its_std():
    model = MocapModel(position_noise_std_m=0.002, orientation_noise_std_rad=0.01, seed=3)
    a, _ = _frames(model, 3000)
    b, _ = _frames(model, 3000)
    for fa, fb in zip(a, b):
        np.testing.assert_array_equal(fa.quad_position_m, fb.quad_position_m)
        np.testing.assert_array_equal(fa.quad_quaternion_wxyz, fb.quad_quaternion_wxyz)
    quad = np.array([f.quad_position_m for f in a])
    payload = np.array([f.payload_position_m for f in a])
    assert np.allclose(quad.std(axis=0), 0.002, rtol=0.1)
    assert np.allclose((payload - [0, 0, -1]).std(axis=0), 0.002, rtol=0.1)
    # rotation-vector noise: small angles, |v| = 2 |q_xyz|
    rotvec = 2.0 * np.array([f.quad_quaternion_wxyz[1:] for f in a])
    assert np.allclose(rotvec.std(axis=0), 0.01, rtol=0.1)
    c, _ = _frames(MocapModel(position_noise_std_m=0.002, seed=4), 10)
    assert not np.array_equal(c[5].quad_position_m, a[5].quad_position_m)


def test_dropout_windows_occlusions_and_random_loss():
    model = MocapModel(rate_hz=100.0, dropouts_s=((1.0, 1.3),), payload_occlusions_s=((2.0, 2.2),),
                       dropout_probability=0.2, seed=1)
    frames, sim = _frames(model, 1000)  # 10 s
    t = np.arange(1000) * 0.01
    in_dropout = (t >= 1.0 - 1e-9) & (t < 1.3 - 1e-9)
    assert all(frames[k] is None for k in np.flatnonzero(in_dropout))
    outside = [f for k, f in enumerate(frames) if not in_dropout[k]]
    lost = sum(f is None for f in outside) / len(outside)
    assert 0.15 < lost < 0.25  # 20 % at random, binomial n = 970
    occluded = [f for k, f in enumerate(frames) if 2.0 - 1e-9 <= t[k] < 2.2 - 1e-9 and f]
    assert occluded and all(f.payload_position_m is None for f in occluded)
    assert all(f.payload_position_m is not None for k, f in enumerate(frames)
               if f is not None and not 2.0 - 1e-9 <= t[k] < 2.2 - 1e-9)
    assert sim.frames_lost == sum(f is None for f in frames)


def test_true_disturbance_is_the_lost_lift_along_the_thrust_axis(vehicle):
    mixer = Mixer(vehicle)
    hover = vehicle.hover_thrust_n
    healthy = mixer.apply(hover, np.zeros(3))
    f, tau = true_disturbance(healthy, EYE)
    np.testing.assert_allclose(f, 0.0, atol=1e-12)
    np.testing.assert_allclose(tau, 0.0, atol=1e-12)
    mixer.set_damage(1, 0.3)
    out = mixer.apply(hover, np.zeros(3))
    rot = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # 90 deg about x: R e3 = -y
    f, tau = true_disturbance(out, rot)
    # four equal speeds at hover; rotor 1 keeps zeta_f = 0.7^3 of its quarter of the lift
    lost = (0.7 ** 3 - 1.0) * hover / 4.0
    np.testing.assert_allclose(f, [0.0, -lost, 0.0], atol=1e-9)
    assert np.linalg.norm(tau) > 0.0


def test_damage_schedule_hands_out_events_once_in_order():
    sched = DamageSchedule([DamageEvent(2.0, 3, 0.1), DamageEvent(1.0, 1, 0.3)])
    assert sched.next_ns() == NS
    assert sched.due(NS - 1) == []
    assert [e.rotor for e in sched.due(5 * NS)] == [1, 3]
    assert sched.due(10 * NS) == [] and sched.next_ns() is None


@pytest.mark.parametrize('key, value, named', [
    ('dropouts_s', [1.0], 'scenario.mocap.dropouts_s'),
    ('dropouts_s', [2.0, 1.0], 'scenario.mocap.dropouts_s[0]'),
    ('payload_occlusions_s', 'soon', 'scenario.mocap.payload_occlusions_s'),
    ('dropout_probability', 1.5, 'scenario.mocap.dropout_probability'),
    ('latency', 0.0, 'scenario.mocap.latency'),
])
def test_bad_mocap_keys_are_refused_by_name(key, value, named):
    mapping = {'rate_hz': 100.0, 'position_noise_std_m': 0.0, 'orientation_noise_std_rad': 0.0,
               'latency_s': 0.0, 'seed': 0, key: value}
    with pytest.raises(ParamsError) as err:
        mocap_model_from_fields(Fields(mapping, 'x.yaml', 'scenario.mocap.'))
    assert err.value.key == named and err.value.source == 'x.yaml'


def test_rotor_zero_is_refused_offline_as_live(tmp_path):
    text = (PARAMS_DIR / 'flight_blade_damage.yaml').read_text()
    text = text.replace('rotor: [2]', 'rotor: [0]')
    path = tmp_path / 'bad.yaml'
    path.write_text(text.replace('vehicle_file: ', f'vehicle_file: {PARAMS_DIR}/')
                    .replace('gains_file: ', f'gains_file: {PARAMS_DIR}/'))
    with pytest.raises(ParamsError) as err:
        load_scenario(path)
    assert err.value.key == 'scenario.damage.rotor[0]'


def test_offline_runner_flies_the_failsafe_through_a_dropout_and_recovers():
    scenario = load_scenario('flight_mocap_faults')
    log = run_closed_loop(scenario, 'proposed')
    a = log.arrays()
    t, failsafe = a['t_s'], a['failsafe']
    stale = scenario.supervisor.stale_timeout_s
    # failsafe commands only inside the 6.0-6.3 s dropout, from the stale timeout on
    assert failsafe.any()
    assert t[failsafe].min() >= 6.0 + stale - 0.011 and t[failsafe].max() <= 6.3 + 0.011
    # level attitude at the current yaw while in failsafe
    r_d = a['rotation_desired'][failsafe]
    np.testing.assert_allclose(r_d[:, 2, 2], 1.0, atol=1e-9)
    assert any(level == 'info' and 'control resumes' in text for _, level, text in log.events)
    assert log.frames_lost > 30  # the window's 30 frames plus the random 1 %
    assert np.linalg.norm(a['position_m'][-1] - np.array(scenario.goal_m)) < 0.02


PARAMS_DIR = __import__('pathlib').Path(__file__).resolve().parents[1] / 'params'


def test_a_run_that_leaves_the_box_stops_early_as_diverged(hover_scenario):
    # ec cannot hold altitude after the 30 % cut (docs/design.md section 5): in free space (no
    # floor, as a world can be only in code since every scenario's has one) it sinks 55 m
    space = replace(hover_scenario, ground=None)
    boxed = replace(space, stop_box_m=20.0)
    log = run_closed_loop(boxed, 'ec')
    a = log.arrays()
    assert log.diverged and not log.crashed and a['t_s'][-1] < hover_scenario.duration_s - 1.0
    assert np.abs(a['position_m'][-1] - hover_scenario.initial_position_m).max() <= 20.5
    assert not run_closed_loop(boxed, 'proposed').diverged
    # without a box it flies on past it
    free = run_closed_loop(space.with_duration(a['t_s'][-1] + 1.0), 'ec')
    assert not free.diverged
    assert np.abs(free.arrays()['position_m'][-1] - hover_scenario.initial_position_m).max() > 20
    # over its floor it sinks slowly enough to land on it, and stays there: not a crash
    floor = run_closed_loop(hover_scenario, 'ec')
    z = floor.arrays()['position_m'][:, 2]
    assert not floor.diverged and floor.crash is None
    assert z[-1] == pytest.approx(hover_scenario.ground.vehicle_contact_height_m)
    assert z.min() >= hover_scenario.ground.vehicle_contact_height_m - 1e-9
    assert 'plant: vehicle landed' in [text for _, _, text in floor.events]


def test_observer_convergence_of_two_rotors_cut_at_one_instant(tmp_path):
    from dataclasses import replace

    from fts_aerial.analysis.series import series_from_log
    from fts_aerial.core.metrics import DamageMark, observer_convergence
    scenario = load_scenario('flight_blade_damage')
    scenario = replace(scenario, duration_s=6.0,
                       damage=(DamageEvent(2.0, 1, 0.1), DamageEvent(2.0, 3, 0.1)))
    log = run_closed_loop(scenario, 'proposed')
    marks = [DamageMark(d.time_s, d.rotor, d.fraction) for d in scenario.damage]
    conv = observer_convergence(series_from_log(log, marks))
    assert [c['rotor'] for c in conv] == [1, 3]
    assert conv[0]['thrust_s'] == conv[1]['thrust_s'] and conv[0]['thrust_s'] is not None
