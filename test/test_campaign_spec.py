"""Campaign files, their runs and rows: strict loading, the fixed order, export round trips.

Fast and without DDS: the flights here are a few seconds of simulated time.
"""

from __future__ import annotations

import copy
import json
import math
import pickle
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import PARAMS
from fts_aerial.campaign import ROW_KEYS, export_run, fly, fly_chunk, load_campaign
from fts_aerial.campaign import rows as rows_module
from fts_aerial.campaign.rows import recovery_values
from fts_aerial.campaign.spec import PARAM_KEYS, Recovery
from fts_aerial.core.autopilot import attitude_loop_from_fields
from fts_aerial.core.estimator import estimator_params_from_mapping
from fts_aerial.core.params import (Fields, ParamsError, gains_from_mapping, load_ros_parameters,
                                    vehicle_from_mapping)
from fts_aerial.core.scenario import load_scenario, world_from_fields

SMALL = {
    'name': 'small',
    'scenario_file': str(PARAMS / 'flight_blade_damage.yaml'),
    'duration_s': 3.0,
    'controllers': ['proposed', 'ec'],
    'seeds': 2,
    'cases': {
        'a': {'time_s': 0.5, 'fraction': {'rotor_1': [0.1, 0.2]}},
        'b': {'time_s': 1.0, 'cut_m': {'rotor_2': 0.01}},
    },
    'recovery': {'window_s': 1.0},
}


def _write(tmp_path: Path, file_name: str = 'c.yaml', **changes) -> Path:
    """A campaign file: SMALL with ``changes`` (a value None deletes the key)."""
    body = copy.deepcopy(SMALL)
    for key, value in changes.items():
        if value is None:
            body.pop(key, None)
        else:
            body[key] = value
    path = tmp_path / file_name
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'campaign': body}}},
                                   sort_keys=False))
    return path


# --------------------------------------------------------------------------------------------
# enumeration


def test_damage_envelope_run_count_in_closed_form():
    c = load_campaign('damage_envelope')
    one = round(0.6 / 0.05) + 1            # 0, 0.05, ..., 0.6
    two = (round(0.45 / 0.05) + 1) ** 2    # a 10 x 10 map per rotor pair
    assert len(c.runs) == 3 * 3 * (one + 2 * two) == 1917
    assert c.scenario_seconds == 1917 * 20.0
    values = sorted({r.params['damage_fraction_1'] for r in c.runs if r.case == 'one_rotor'})
    assert values == [round(0.05 * k, 12) for k in range(13)] and values[3] == 0.15


def test_both_builtin_campaigns_fly_through_the_px4_attitude_loop():
    from fts_aerial.campaign.summary import attitude_chain
    envelope, paper = load_campaign('damage_envelope'), load_campaign('paper_experiment')
    assert envelope.base.attitude_loop is not None
    assert envelope.base.attitude_loop == paper.base.attitude_loop
    assert attitude_chain(envelope) == attitude_chain(paper) == (
        'px4: attitude and rate loops at 500 Hz, tilt limit 35 deg, hover thrust model (hover '
        'throttle 0.5)')


def test_enumeration_order_cases_controllers_grid_seeds(tmp_path):
    c = load_campaign(_write(tmp_path))
    assert [r.run_id for r in c.runs] == [
        'a/proposed/g000/s000', 'a/proposed/g000/s001', 'a/proposed/g001/s000',
        'a/proposed/g001/s001', 'a/ec/g000/s000', 'a/ec/g000/s001', 'a/ec/g001/s000',
        'a/ec/g001/s001', 'b/proposed/s000', 'b/proposed/s001', 'b/ec/s000', 'b/ec/s001']
    assert [r.index for r in c.runs] == list(range(12))
    assert [r.params['damage_fraction_1'] for r in c.runs[:4]] == [0.1, 0.1, 0.2, 0.2]
    assert [r.seed for r in c.runs[:4]] == [0, 1, 0, 1]
    assert all(list(r.params) == list(PARAM_KEYS) for r in c.runs)


def test_builtin_run_ids_stable_unique_and_ordered():
    for name, count in (('paper_experiment', 4 * 3 * 20), ('damage_envelope', 1917)):
        first, again = load_campaign(name), load_campaign(name)
        ids = [r.run_id for r in first.runs]
        assert len(ids) == len(set(ids)) == count
        assert ids == [r.run_id for r in again.runs]
        assert first.fingerprint() == again.fingerprint()
        assert [r.index for r in first.runs] == list(range(count))
        # cases in file order, then controllers in file order, the grid, the seeds
        seeds = len(first.seeds)
        assert [r.seed for r in first.runs[:seeds]] == list(first.seeds)
        blocks = [r.case for r in first.runs]
        assert sorted(set(blocks), key=blocks.index) == list(first.cases)
        per_case = count // len(first.cases) if name == 'paper_experiment' else None
        if per_case:
            assert [r.controller for r in first.runs[:per_case:seeds]] == \
                list(first.controllers)


def test_pickled_campaign_is_equal():
    c = load_campaign('paper_experiment')
    back = pickle.loads(pickle.dumps(c))
    assert back == c and back.fingerprint() == c.fingerprint()
    assert back.scenario(back.runs[7]) == c.scenario(c.runs[7])


def test_paper_cuts_are_fractions_of_the_propeller_radius():
    c = load_campaign('paper_experiment')
    radius = c.base.vehicle.propeller_radius_m
    assert radius == 0.127
    by_case = {r.case: r.params for r in c.runs}
    assert by_case['fig7a_opposite']['damage_fraction_1'] == 0.01 / radius
    assert by_case['fig7a_opposite']['damage_fraction_3'] == 0.01 / radius
    assert by_case['fig7a_opposite']['damage_fraction_2'] == 0.0
    assert [by_case['fig7b_adjacent'][f'damage_fraction_{i}'] > 0 for i in (1, 2, 3, 4)] == \
        [True, True, False, False]
    assert [by_case['fig7c_three'][f'damage_fraction_{i}'] > 0 for i in (1, 2, 3, 4)] == \
        [True, True, True, False]
    assert by_case['fig7d_one']['damage_fraction_2'] == 0.02 / radius
    assert c.base.initial_position_m == (0.0, 0.0, 1.5) and c.base.goal_m == (1.0, 1.2, 1.8)
    assert all(r.params['mocap_latency_s'] == 0.006 for r in c.runs)
    assert all(r.params['mocap_position_noise_std_m'] == 0.0005 for r in c.runs)
    assert c.base.gains.rate_hz == 100.0


def test_grids_lists_and_parameters(tmp_path):
    cases = {'g': {'time_s': {'start': 0.5, 'stop': 1.6, 'step': 0.5},
                   'fraction': {'rotor_4': {'start': 0.0, 'stop': 0.5, 'step': 0.2}}}}
    path = _write(tmp_path, cases=cases, controllers=['pd_ftdo'], seeds=[5],
                  parameters={'payload_mass_kg': [0.1, 0.2], 'mocap_latency_s': 0.004})
    c = load_campaign(path)
    points = [(r.params['damage_fraction_4'], r.params['event_time_s'],
               r.params['payload_mass_kg']) for r in c.runs]
    assert points == [(f, t, m) for f in (0.0, 0.2, 0.4) for t in (0.5, 1.0, 1.5)
                      for m in (0.1, 0.2)]
    assert c.runs[-1].run_id == 'g/pd_ftdo/g017/s005'
    assert {r.params['mocap_latency_s'] for r in c.runs} == {0.004}
    assert {r.params['cable_length_m'] for r in c.runs} == {0.98}  # the base scenario's


# --------------------------------------------------------------------------------------------
# strictness


BAD = [
    ({'colour': 'red'}, 'campaign.colour', 'unknown key'),
    ({'duration_s': None}, 'campaign.duration_s', 'missing'),
    ({'duration_s': -1.0}, 'campaign.duration_s', 'must be > 0'),
    ({'name': 'a b'}, 'campaign.name', 'must be a name'),
    ({'controllers': ['proposed', 'lqr']}, 'campaign.controllers[1]', 'must be one of'),
    ({'controllers': []}, 'campaign.controllers', 'non-empty list'),
    ({'seeds': 0}, 'campaign.seeds', '>= 1'),
    ({'seeds': [1, 1]}, 'campaign.seeds', 'twice'),
    ({'cases': {}}, 'campaign.cases', 'mapping of case names'),
    ({'cases': {'a': {'time_s': 0.5, 'fraction': {'rotor_1': {'start': 0.3, 'stop': 0.1,
                                                              'step': 0.05}}}}},
     'campaign.cases.a.fraction.rotor_1', 'empty range'),
    ({'cases': {'a': {'time_s': 0.5, 'fraction': {'rotor_1': []}}}},
     'campaign.cases.a.fraction.rotor_1', 'empty list'),
    ({'cases': {'a': {'time_s': 0.5, 'fraction': {'rotor_1': {'start': 0.0, 'stop': 0.1,
                                                              'stpe': 0.05}}}}},
     'campaign.cases.a.fraction.rotor_1.step', 'missing'),
    ({'cases': {'a': {'time_s': 0.5, 'fraction': {'rotor_1': 1.0}}}},
     'campaign.cases.a.fraction.rotor_1', 'must be < 1.0'),
    ({'cases': {'a': {'time_s': 0.5, 'fraction': {'rotor_5': 0.1}}}},
     'campaign.cases.a.fraction.rotor_1', 'at least one'),
    ({'cases': {'a': {'time_s': 3.0, 'fraction': {'rotor_1': 0.1}}}},
     'campaign.cases.a.time_s', 'must be < 3.0'),
    ({'cases': {'a': {'time_s': 0.5}}}, 'campaign.cases.a.fraction', 'at least one rotor'),
    ({'cases': {'a': {'time_s': 0.5, 'fraction': {'rotor_1': 0.1}, 'colour': 'red'}}},
     'campaign.cases.a.colour', 'unknown key'),
    ({'cases': {'a/b': {'time_s': 0.5, 'fraction': {'rotor_1': 0.1}}}},
     'campaign.cases.a/b', 'must be a name'),
    ({'cases': {'a': {'time_s': 0.5, 'fraction': 0.1}}}, 'campaign.cases.a.fraction',
     'must be a mapping'),
    ({'cases': {'a': {'time_s': 0.5, 'fraction': {'rotor_1': 0.1}, 'cut_m': {'rotor_1': 0.01}}}},
     'campaign.cases.a.cut_m', 'not both'),
    ({'cases': {'a': {'time_s': 0.5, 'cut_m': {'rotor_1': 0.2}}}},
     'campaign.cases.a.cut_m.rotor_1', 'must be < 0.127'),
    ({'parameters': {'payload_mass_kg': 4.0}}, 'campaign.parameters.payload_mass_kg',
     'less than the hover thrust'),
    ({'parameters': {'wind_m_s': 3.0}}, 'campaign.parameters.wind_m_s', 'unknown key'),
    ({'recovery': {'window_s': 5.0}}, 'campaign.recovery.window_s', 'longer than the runs'),
    ({'recovery': {'swing': 5.0}}, 'campaign.recovery.swing', 'unknown key'),
]


@pytest.mark.parametrize('changes, key, why', BAD)
def test_bad_campaign_names_file_and_key(tmp_path, changes, key, why):
    path = _write(tmp_path, 'bad.yaml', **changes)
    with pytest.raises(ParamsError) as err:
        load_campaign(path)
    assert err.value.source == str(path)
    assert err.value.key == key and why in err.value.why, str(err.value)


def test_cut_needs_a_propeller_radius(tmp_path):
    hover = str(PARAMS / 'hover_blade_damage.yaml')  # vehicle_hover.yaml gives none
    path = _write(tmp_path, scenario_file=hover)
    with pytest.raises(ParamsError, match='propeller_radius_m') as err:
        load_campaign(path)
    assert err.value.key == 'campaign.cases.b.cut_m'


def test_unknown_builtin_and_missing_file():
    with pytest.raises(ParamsError, match='built-in: damage_envelope, damage_envelope_lab, '
                       'feedback_envelope, paper_experiment, paper_experiment_ideal') as err:
        load_campaign('paper_experimant')
    assert err.value.key == '<file>' and err.value.source == 'paper_experimant'
    with pytest.raises(ParamsError, match='no such campaign file'):
        load_campaign('/nonexistent/campaign.yaml')


def test_a_broken_base_scenario_is_named(tmp_path):
    with pytest.raises(ParamsError) as err:
        load_campaign(_write(tmp_path, scenario_file='absent.yaml'))
    assert 'absent.yaml' in err.value.source


def test_vehicle_propeller_radius_is_optional_and_checked(tmp_path):
    doc = yaml.safe_load((PARAMS / 'vehicle_f450.yaml').read_text())
    vehicle = doc['/**']['ros__parameters']['vehicle']
    assert vehicle_from_mapping(vehicle).propeller_radius_m == 0.127
    assert vehicle_from_mapping({k: v for k, v in vehicle.items()
                                 if k != 'propeller_radius_m'}).propeller_radius_m is None
    with pytest.raises(ParamsError, match='would overlap') as err:
        vehicle_from_mapping({**vehicle, 'propeller_radius_m': 0.17}, 'v.yaml')
    assert err.value.key == 'vehicle.propeller_radius_m'


# --------------------------------------------------------------------------------------------
# runs as scenarios, and as scenario files


def test_scenario_matches_the_runs_params(tmp_path):
    path = _write(tmp_path, parameters={'payload_mass_kg': 0.25, 'cable_length_m': 0.7,
                                        'mocap_position_noise_std_m': 0.001,
                                        'mocap_orientation_noise_std_rad': 0.002,
                                        'mocap_latency_s': 0.006},
                  goal_m=[0.5, 0.0, 1.6])
    c = load_campaign(path)
    for run in c.runs:
        sc = c.scenario(run)
        p = run.params
        assert sc.duration_s == 3.0 and sc.goal_m == (0.5, 0.0, 1.6)
        assert sc.vehicle.mass_payload_kg == p['payload_mass_kg'] == 0.25
        assert sc.vehicle.cable_length_m == sc.estimator.cable_length_m == 0.7
        assert sc.vehicle.mass_quad_kg == c.base.vehicle.mass_quad_kg
        assert (sc.mocap.seed, sc.mocap.position_noise_std_m, sc.mocap.orientation_noise_std_rad,
                sc.mocap.latency_s) == (run.seed, 0.001, 0.002, 0.006)
        events = [(e.rotor, e.fraction, e.time_s) for e in sc.damage]
        assert events == [(i, p[f'damage_fraction_{i}'], p['event_time_s'])
                          for i in (1, 2, 3, 4) if p[f'damage_fraction_{i}'] > 0]
        assert sc.name == f'small/{run.run_id}'


def _same_flight(a, b):
    """Scenarios equal but for their names and where they were read from."""
    strip = {'name': '', 'source': '', 'vehicle_file': '', 'gains_file': '',
             'estimator_file': None, 'controller_file': None, 'path': ''}
    return replace(a, **strip) == replace(b, **strip)


def test_exported_sections_rebuild_the_run(tmp_path):
    c = load_campaign('paper_experiment')
    run = c.run('fig7c_three/pd_ftdo/s011')
    sc = c.scenario(run)
    path = export_run(c, run.run_id, tmp_path / 'run.yaml')
    params = load_ros_parameters(path)  # every section
    assert vehicle_from_mapping(params['vehicle']) == sc.vehicle
    assert gains_from_mapping(params['gains']) == sc.gains
    assert estimator_params_from_mapping(params['estimator'], sc.vehicle.cable_length_m,
                                         str(path), sc.vehicle.gravity_m_s2) == sc.estimator
    f = Fields(params['scenario'], str(path), 'scenario.')
    world = world_from_fields(f)
    assert world == sc.world
    assert f.vector('goal_m', 3) == sc.goal_m and f.number('duration_s') == sc.duration_s
    assert [f.string(k) for k in ('vehicle_file', 'gains_file', 'estimator_file')] == \
        ['run.yaml'] * 3
    assert f.string('name') == sc.name
    assert sc.attitude_loop is not None  # PX4's loop, as in the lab
    assert attitude_loop_from_fields(f.sub('attitude_loop')) == sc.attitude_loop
    f.finish()
    assert f'fts-sim {path} --controller pd_ftdo' in path.read_text()
    # each node gets only what it reads from the file (the controller refuses a scenario)
    assert set(load_ros_parameters(path, '/fts/controller')) == {'vehicle', 'gains'}
    assert set(load_ros_parameters(path, '/fts/plant')) == {'vehicle', 'scenario'}
    assert set(load_ros_parameters(path, '/fts/estimator')) == {'vehicle', 'estimator'}


def test_export_round_trip_through_load_scenario(tmp_path):
    c = load_campaign('damage_envelope')
    run = c.run('two_adjacent/ec/g057/s001')
    path = export_run(c, run.run_id, tmp_path / 'run.yaml')
    back = load_scenario(path)
    assert _same_flight(back, c.scenario(run))
    assert back.vehicle_file == back.gains_file == back.estimator_file == str(path)


def test_fts_bringup_accepts_the_exported_file(tmp_path):
    from fts_aerial.graph import check_node_parameters, plan_nodes
    c = load_campaign('paper_experiment')
    run = c.run('fig7d_one/pd_ftdo/s002')
    path = export_run(c, run.run_id, tmp_path / 'run.yaml')
    scenario = load_scenario(path)
    for profile in ('sim', 'sitl'):
        specs = plan_nodes(profile, scenario, run.controller, None, [], None, {},
                           mavlink_url='udpout:127.0.0.1:14540',
                           plant_url='udpin:127.0.0.1:14540')
        check_node_parameters(specs)  # each node's strict loader, as at its start


def test_fly_equals_fts_sim_of_the_exported_file(tmp_path):
    from fts_aerial.sim.cli import simulate
    c = load_campaign(_write(tmp_path, parameters={'mocap_latency_s': 0.006,
                                                   'mocap_position_noise_std_m': 0.0005}))
    run = c.run('b/ec/s001')
    row = fly(c, run)
    path = export_run(c, run.run_id, tmp_path / 'exported.yaml')
    load_scenario(path)
    records, _ = simulate(str(path), [run.controller])
    rec = records[0]
    for axis, value in zip('xyz', rec['final_position_m']):
        assert row[f'final_position_m_{axis}'] == pytest.approx(value, abs=1e-9)
    for axis, value in zip('xy', rec['max_swing_deg']):
        assert row[f'max_swing_deg_{axis}'] == pytest.approx(value, abs=1e-9)
    assert row['min_altitude_m'] == pytest.approx(rec['min_altitude_m'], abs=1e-9)


# --------------------------------------------------------------------------------------------
# rows


def test_row_keys_types_and_chunk(tmp_path):
    c = load_campaign(_write(tmp_path))
    runs = [c.run('a/proposed/g001/s000'), c.run('b/ec/s001')]
    rows = fly_chunk(c, runs)
    for run, row in zip(runs, rows):
        assert tuple(row) == ROW_KEYS
        assert (row['run_id'], row['case'], row['controller'], row['seed']) == \
            (run.run_id, run.case, run.controller, run.seed)
        assert all(row[k] == run.params[k] for k in PARAM_KEYS)
        assert all(isinstance(row[k], (str, int, float, bool)) for k in ROW_KEYS)
        json.dumps(row)
        assert row['diverged'] is False and row['wall_s'] > 0
        assert row['duration_s'] == pytest.approx(3.0, abs=0.02)
    again = fly(c, runs[1])
    assert {k: v for k, v in again.items() if k != 'wall_s'} == \
        {k: v for k, v in rows[1].items() if k != 'wall_s'}


def test_a_diverging_run_is_a_row(tmp_path):
    cases = {'heavy': {'time_s': 0.2, 'fraction': {'rotor_1': 0.6, 'rotor_2': 0.6}}}
    c = load_campaign(_write(tmp_path, cases=cases, controllers=['ec'], seeds=1,
                             duration_s=6.0, stop_box_m=3.0))
    row = fly(c, c.runs[0])
    assert row['diverged'] is True
    assert row['recovered'] is False and row['recovered_alt_mae'] is False
    assert row['duration_s'] < 6.0  # stopped early, at the box
    # the exported run carries the box: fts-sim stops where the row did
    from fts_aerial.sim.cli import simulate
    path = export_run(c, c.runs[0].run_id, tmp_path / 'diverged.yaml')
    assert load_scenario(path).stop_box_m == 3.0
    rec = simulate(str(path), ['ec'])[0][0]
    for axis, value in zip('xyz', rec['final_position_m']):
        assert row[f'final_position_m_{axis}'] == pytest.approx(value, abs=1e-9)
    assert rec['duration_s'] == pytest.approx(row['duration_s'], abs=1e-9)
    offsets = [abs(a - b) for a, b in zip(rec['final_position_m'], c.base.initial_position_m)]
    assert max(offsets) <= 3.1


def test_a_non_finite_state_is_a_diverged_row(tmp_path, monkeypatch):
    import fts_aerial.sim.runner as runner

    def blow_up(*args, **kwargs):
        raise FloatingPointError('plant state became non-finite')
    monkeypatch.setattr(runner, 'run_closed_loop', blow_up)
    c = load_campaign(_write(tmp_path))
    row = fly(c, c.runs[0])
    assert row['diverged'] is True and row['recovered'] is False
    assert all(math.isnan(row[k]) for k in rows_module.METRIC_COLUMNS)
    assert tuple(row) == ROW_KEYS


def test_campaign_modules_load_no_ros():
    code = ('import sys, fts_aerial.campaign.spec, fts_aerial.campaign.rows; '
            'print(sorted(m for m in sys.modules if m.split(".")[0] == "rclpy"))')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == '[]'


def test_recovery_values_closed_form():
    t = np.arange(0, 1001) * 0.01  # 10 s
    goal = np.tile([0.0, 0.0, 1.5], (t.size, 1))
    pos = goal.copy()
    pos[:, 0] = np.where(t < 5.0, 1.0, 0.05)       # 5 cm off in x over the last 5 s
    pos[:, 2] = np.where(t < 2.0, 0.8, 1.5 - 0.02)  # 0.7 m below the start, then 2 cm low
    swing = np.zeros((t.size, 2))
    swing[:, 1] = np.where(t < 5.0, 0.5, np.radians(10.0))
    v = recovery_values(t, pos, goal, swing, 1.5, 5.0)
    assert v['window_position_error_m'] == pytest.approx(math.hypot(0.05, 0.02))
    assert v['window_swing_deg'] == pytest.approx(10.0)
    assert v['altitude_drop_m'] == pytest.approx(0.7)
    assert v['window_altitude_mae_m'] == pytest.approx(0.02)
    assert rows_module.recovered(v, Recovery(), False) == (True, True)
    assert rows_module.recovered(v, Recovery(swing_deg=9.0), False) == (False, True)
    assert rows_module.recovered(v, Recovery(altitude_drop_m=0.5), False) == (False, True)
    assert rows_module.recovered(v, Recovery(altitude_mae_m=0.01), False) == (True, False)
    assert rows_module.recovered(v, Recovery(), True) == (False, False)


def test_export_keeps_the_floor_the_slack_start_and_the_sortie(tmp_path):
    """A campaign over ground_sortie: the exported run has its floor, its payload on the floor
    and its sortie (fts-sim flies it the same)."""
    from conftest import sortie_campaign_spec
    spec = sortie_campaign_spec(tmp_path)
    c = load_campaign(spec)
    run = c.runs[0]
    back = load_scenario(export_run(c, run.run_id, tmp_path / 'run.yaml'))
    original = c.scenario(run)
    assert original.ground is not None and original.sortie is not None
    assert _same_flight(back, original)


# --------------------------------------------------------------------------------------------
# the vehicle as built, and the lab's world, through a campaign


SPREAD = {'relative': {'mass_quad_kg': 0.05, 'inertia_kg_m2': 0.1, 'thrust_coeff': 0.05,
                       'cable_length_m': 0.02},
          'com_offset_m': 0.004}


def test_vehicle_spread_draws_one_vehicle_per_seed_and_records_it(tmp_path):
    c = load_campaign(_write(tmp_path, vehicle_spread=SPREAD, seeds=3))
    nominal = c.base.vehicle
    by_seed: dict = {}
    for run in c.runs:
        truth = tuple(run.params[k] for k in c.runs[0].params if k.startswith('true_'))
        by_seed.setdefault(run.seed, set()).add(truth)
    # the same vehicle in every case and controller of a seed, another in each seed
    assert all(len(v) == 1 for v in by_seed.values()) and \
        len({next(iter(v)) for v in by_seed.values()}) == 3
    run = c.runs[0]
    sc = c.scenario(run)
    p = run.params
    assert sc.vehicle == replace(nominal, mass_payload_kg=p['payload_mass_kg'],
                                 cable_length_m=p['cable_length_m'])  # the controllers' model
    assert sc.true_vehicle.mass_quad_kg == p['true_mass_quad_kg'] != nominal.mass_quad_kg
    assert sc.true_vehicle.inertia_kg_m2[1][1] == p['true_inertia_yy_kg_m2']
    assert sc.true_vehicle.torque_coeff == nominal.torque_coeff  # not spread
    assert sc.com_offset_m == (p['true_com_offset_x_m'], p['true_com_offset_y_m']) != (0, 0)
    # within 3 sigma of the file's value
    for run in c.runs:
        assert abs(run.params['true_mass_quad_kg'] / nominal.mass_quad_kg - 1) <= 0.15 + 1e-12
    # without a spread the truth columns are the file's values and the plant flies the file's
    plain = load_campaign(_write(tmp_path, file_name='plain.yaml'))
    assert plain.runs[0].params['true_mass_quad_kg'] == nominal.mass_quad_kg
    assert plain.scenario(plain.runs[0]).true_vehicle is None
    with pytest.raises(ParamsError) as err:
        load_campaign(_write(tmp_path, file_name='bad.yaml',
                             vehicle_spread={'relative': {'wingspan': 0.1}}))
    assert err.value.key == 'campaign.vehicle_spread.relative.wingspan'


def test_a_run_of_the_lab_world_with_spread_exports_and_flies_as_its_row(tmp_path):
    """The export carries the effects, the gyro and the true vehicle: fts-sim of the file is
    the campaign's row."""
    from fts_aerial.sim.cli import simulate
    c = load_campaign(_write(tmp_path, vehicle_spread=SPREAD,
                             params_files=[str(PARAMS / 'world_lab_f450.yaml')]))
    run = c.run('b/proposed/s001')
    sc = c.scenario(run)
    assert sc.effects.motors is not None and sc.imu is not None and sc.true_vehicle is not None
    row = fly(c, run)
    path = export_run(c, run.run_id, tmp_path / 'exported.yaml')
    back = load_scenario(path)
    assert _same_flight(back, sc)
    records, _ = simulate(str(path), [run.controller])
    for axis, value in zip('xyz', records[0]['final_position_m']):
        assert row[f'final_position_m_{axis}'] == pytest.approx(value, abs=1e-9)
    # and the truth differs from the model: the same run on the file's vehicle lands elsewhere
    nominal = fly(load_campaign(_write(tmp_path, file_name='nominal.yaml', params_files=[
        str(PARAMS / 'world_lab_f450.yaml')])), run)
    assert any(abs(nominal[f'final_position_m_{a}'] - row[f'final_position_m_{a}']) > 1e-6
               for a in 'xyz')


def test_the_feedback_envelope_campaign_and_its_summary():
    """feedback_envelope: both estimators over mocap rate x latency; the summary's feedback
    grid and, per latency, the slowest rate recovered in every seed (closed form on rows
    made up to recover above a rate that falls with the latency)."""
    from fts_aerial.campaign.summary import summarize
    c = load_campaign('feedback_envelope')
    assert c.estimators == ('alpha_beta', 'fusing')
    assert len(c.runs) == 2 * 2 * 2 * 5 * 4 * 5
    rates = {r.params['mocap_rate_hz'] for r in c.runs}
    assert rates == {100.0, 60.0, 30.0, 20.0, 10.0}
    run = next(r for r in c.runs if r.estimator == 'fusing' and r.params['mocap_rate_hz'] == 30.0
               and r.params['mocap_latency_s'] == 0.04)
    sc = c.scenario(run)
    assert (sc.estimator.kind, sc.mocap.rate_hz, sc.mocap.latency_s) == ('fusing', 30.0, 0.04)
    assert sc.attitude_loop is not None and sc.mocap.position_noise_std_m == 0.0005
    # made-up rows: at latency L recovered at rates >= 20 Hz + 250 L
    rows = []
    for r in c.runs:
        p = r.params
        ok = p['mocap_rate_hz'] >= 20.0 + 250.0 * p['mocap_latency_s']
        rows.append({'run_id': r.run_id, 'case': r.case, 'controller': r.controller,
                     'estimator': r.estimator, 'seed': r.seed, **p,
                     'max_swing_deg_x': 5.0, 'max_swing_deg_y': 7.0,
                     'steady_state_error_m_x': 0.03, 'steady_state_error_m_y': 0.04,
                     'steady_state_error_m_z': 0.0, 'recovered': ok, 'recovered_alt_mae': ok,
                     'diverged': False, 'wall_s': 1.0})
    summary = summarize(c, rows, scenario_s=1.0, wall_s=1.0, engine='local', workers=1)
    group = summary['cases']['fig7d_one']['pd_ftdo/fusing']
    assert group['slowest_rate_recovered_every_seed'] == {'6': 30.0, '20': 30.0, '40': 30.0,
                                                          '80': 60.0}
    cell = next(x for x in group['feedback'] if x['mocap_rate_hz'] == 10.0)
    assert cell['recovered_fraction'] == 0.0 and cell['runs'] == 5
    assert cell['median_max_swing_deg'] == 7.0
    assert cell['median_steady_state_error_m'] == pytest.approx(0.05)
    with pytest.raises(ParamsError, match='estimators'):
        _campaign_with(c, 'estimators: [alpha_beta, kalman]')


def _campaign_with(c, line):
    """feedback_envelope's file with its ``estimators`` line replaced, loaded."""
    import tempfile
    text = Path(c.source.split(' + ')[0]).read_text()
    text = re.sub(r'estimators: \[.*\]', line, text)
    text = text.replace('../', str(Path(c.source.split(' + ')[0]).parent.parent) + '/')
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / 'feedback.yaml'
        path.write_text(text)
        return load_campaign(path)
