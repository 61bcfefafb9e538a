"""The floor of every world: a falling vehicle crashes on it and stops there (issue 25).

A scenario without a ``ground`` mapping flies over the default floor (z = 0). A vehicle that
comes down on it too fast or too tilted ends its flight there as a crash, with the instant and
the impact speed (total and downwards) in the metrics, fts-sim's table and JSON, a bag of
fts-sim, the campaign's rows and the live plant's world (:meth:`WorldRun.crash`, what its
/diagnostics report). The closed forms: a free fall onto the floor, and the falling vehicle of
the issue against the logged velocity extrapolated to the floor. Nothing changes where
nothing touches the floor. The compiled kernel's crash is in test_campaign_kernel.py.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fts_aerial.core.metrics import DamageMark, compute_metrics
from fts_aerial.core.plant import GroundParams, Plant, PlantState
from fts_aerial.core.scenario import load_scenario
from fts_aerial.sim.runner import run_closed_loop

from conftest import PARAMS

#: issue 25's falling vehicle: a hover at [0, 0, 1.5] m, rotor 2 cut by half at 5 s
FALLING = PARAMS / 'hover_rotor2_half_cut.yaml'
LAB = PARAMS / 'world_lab_f450.yaml'


def _record(scenario, log):
    from fts_aerial.analysis.series import series_from_log
    marks = [DamageMark(d.time_s, d.rotor, d.fraction) for d in scenario.damage]
    return compute_metrics(series_from_log(log, marks).flight(), scenario=scenario.name,
                           controller=log.controller)


def _scenario_files() -> list[Path]:
    import yaml
    out = []
    for path in sorted(PARAMS.glob('*.yaml')):
        doc = yaml.safe_load(path.read_text()) or {}
        if any('scenario' in (s.get('ros__parameters') or {}) and
               'name' in s['ros__parameters']['scenario'] for s in doc.values()):
            out.append(path)
    return out


def test_every_world_has_a_floor_and_every_shipped_scenario_starts_above_it():
    """The default floor (z = 0) where a scenario names none; the sortie keeps its own."""
    from fts_aerial.core.params import Fields, load_ros_parameters
    from fts_aerial.core.scenario import world_from_fields
    files = _scenario_files()
    assert {p.stem for p in files} >= {'hover_blade_damage', 'flight_blade_damage',
                                       'flight_mocap_faults', 'ground_sortie'}
    for path in files:
        named = 'ground:' in path.read_text()
        sc = load_scenario(path)  # refuses a vehicle or a hanging payload below the floor
        assert sc.ground is not None and sc.world.ground == sc.ground, path.name
        if not named:
            assert sc.ground == GroundParams(), path.name
        p = sc.world.plant(sc.plant_vehicle)
        assert p.payload_position[2] >= sc.ground.floor_z_m, path.name
        assert p.state.position[2] >= sc.ground.floor_z_m + sc.ground.vehicle_contact_height_m
    # the live plant node reads its world through world_from_fields: the same floor
    mapping = load_ros_parameters(PARAMS / 'flight_blade_damage.yaml')['scenario']
    assert 'ground' not in mapping
    spec = world_from_fields(Fields(mapping, 'flight_blade_damage.yaml', 'scenario.'))
    assert spec.ground == GroundParams()


def test_a_vehicle_dropped_onto_the_floor_crashes_at_the_free_fall_speed():
    """The live plant's world (WorldRun, what the plant node flies) with the rotors stopped.

    From 1.5 m the vehicle and its payload fall together; the payload lands at z = 0 (the
    cable goes slack), the vehicle falls on to its contact height h = 0.1 m: it meets the
    floor at t = sqrt(2 (1.5 - h) / g) with the speed g t, straight down. The touchdown is
    found at the end of the 1 ms substep that crossed h: t and the speed are late by at most
    1 ms and g x 1 ms.
    """
    from fts_aerial.core.world_loop import STATUS_CRASHED, STATUS_OK, WorldRun
    sc = load_scenario('flight_blade_damage')
    assert sc.effects.ideal and sc.initial_position_m[2] == 1.5
    g, h = sc.vehicle.gravity_m_s2, sc.ground.vehicle_contact_height_m
    run = WorldRun(sc.vehicle, sc.world)
    run.take_off()  # no command ever comes: the rotors stay at rest
    assert run.crash() is None
    while run.status == STATUS_OK and run.t_ns < 2_000_000_000:
        run.end()
        run.advance(run.next_ns())
        run.begin()
    assert run.status == STATUS_CRASHED
    crash = run.crash()
    t_fall = math.sqrt(2.0 * (1.5 - h) / g)
    assert t_fall - 1e-9 <= crash.time_s <= t_fall + 1e-3 + 1e-9
    assert crash.time_s == pytest.approx(math.ceil(t_fall / 1e-3) * 1e-3, abs=1e-9)
    assert crash.vertical_speed_m_s == pytest.approx(g * crash.time_s, rel=1e-9)
    assert crash.speed_m_s == pytest.approx(crash.vertical_speed_m_s, abs=1e-9)
    assert g * t_fall <= crash.speed_m_s <= g * (t_fall + 1e-3)
    # it stays where it hit: on its gear, at rest, and the world is not flown further
    y = run.memory.y
    assert y[2] == pytest.approx(h) and y[3:6] == (0.0, 0.0, 0.0)
    assert run.crash().values() == {'crash_time_s': crash.time_s,
                                    'impact_speed_m_s': crash.speed_m_s,
                                    'impact_vertical_speed_m_s': crash.vertical_speed_m_s}


def test_a_gentle_touchdown_stays_a_landing_and_records_its_speed():
    f450 = load_scenario('flight_blade_damage').vehicle
    g = f450.gravity_m_s2
    plant = Plant(f450, PlantState(position=np.array([0.0, 0.0, 0.3]),
                                   velocity=np.array([0.1, 0.0, -0.4])),
                  ground=GroundParams(), payload_position_m=[0.3, 0.0, 0.0])
    assert np.array_equal(plant.touchdown_velocity, np.zeros(3))
    while plant.vehicle_mode == 'airborne':  # the vehicle alone holds its weight: no accel.
        plant.step(f450.mass_quad_kg * g, np.zeros(3), 0.01)
    assert plant.vehicle_mode == 'landed' and not plant.crashed
    np.testing.assert_allclose(plant.touchdown_velocity, [0.1, 0.0, -0.4], atol=1e-9)
    np.testing.assert_allclose(plant.state.velocity, 0.0)


def test_the_falling_vehicle_of_issue_25_crashes_on_the_floor_and_stops_there(tmp_path,
                                                                              capsys):
    """fts-sim flight_blade_damage --params world_lab_f450.yaml hover_rotor2_half_cut.yaml.

    It used to fall to z = -112 m. Now every controller's run ends on the floor as a crash:
    in the JSON (``crashed``, ``crash_time_s``, the impact speeds) and in the printed table.
    The crash's instant and speed agree with the logged truth of the last command before it,
    extrapolated at its acceleration (from the last two rows) down to the contact height.
    """
    from fts_aerial.sim.cli import main
    out = tmp_path / 'falling.json'
    assert main(['flight_blade_damage', '--controller', 'all', '--params', str(LAB),
                 str(FALLING), '--json', str(out)]) == 0
    printed = capsys.readouterr().out
    records = json.loads(out.read_text())
    assert [r['controller'] for r in records] == ['proposed', 'pd_ftdo', 'ec']
    assert 'Crashed into the floor' in printed
    for r in records:
        assert r['crashed'] is True
        assert 5.0 < r['crash_time_s'] < 6.5
        assert r['impact_speed_m_s'] > 1.0 and r['impact_vertical_speed_m_s'] > 1.0
        assert r['min_altitude_m'] >= 0.1 - 1e-9  # it never went below its gear's height
        assert r['final_position_m'][2] >= 0.1 - 1e-9
        assert r['duration_s'] <= r['crash_time_s']
        assert f'{r["crash_time_s"]:8.3f} {r["impact_speed_m_s"]:12.2f}' in printed
    # the independent check, on the proposed method's log
    sc = load_scenario('flight_blade_damage', [LAB, FALLING])
    log = run_closed_loop(sc, 'proposed')
    assert log.crashed and log.diverged
    rec = _record(sc, log)
    assert {k: rec[k] for k in ('crash_time_s', 'impact_speed_m_s')} == \
        {k: records[0][k] for k in ('crash_time_s', 'impact_speed_m_s')}
    a = log.arrays()
    assert a['payload_position_m'][:, 2].min() >= -1e-12  # the payload lay on the floor
    t, z, v = a['t_s'], a['position_m'][:, 2], a['velocity_m_s']
    acc = (v[-1] - v[-2]) / (t[-1] - t[-2])
    contact = sc.ground.floor_z_m + sc.ground.vehicle_contact_height_m
    # z[-1] + v_z tau + a_z tau^2 / 2 = contact, the first root
    qa, qb, qc = 0.5 * acc[2], v[-1, 2], z[-1] - contact
    tau = (-qb - math.sqrt(qb * qb - 4.0 * qa * qc)) / (2.0 * qa)
    assert 0.0 < tau <= t[-1] - t[-2] + 1e-3  # it hit before the next command
    v_hit = v[-1] + acc * tau
    # found at the end of the 1 ms substep that crossed the contact height
    assert -2e-4 <= log.crash.time_s - (t[-1] + tau) <= 1.2e-3
    assert log.crash.speed_m_s == pytest.approx(np.linalg.norm(v_hit), abs=0.02)
    assert log.crash.vertical_speed_m_s == pytest.approx(-v_hit[2], abs=0.02)


def test_in_free_space_it_would_fall_through_and_the_floor_changes_nothing_before_contact():
    """The same fall in the ideal world, over the floor and (only in code) in free space: the
    same rows, bit for bit, until the payload reaches the floor; then the free one falls on
    through z = 0 (the defect), the other crashes. A flight that never comes near the floor is
    the same flight over it."""
    sc = load_scenario('flight_blade_damage', [FALLING]).with_duration(8.0)
    floor = run_closed_loop(sc, 'proposed')
    free = run_closed_loop(replace(sc, ground=None), 'proposed')
    assert floor.crashed and not free.crashed and not free.diverged
    touch = next(t for t, _, text in floor.events if text == 'plant: payload on the floor')
    a, b = floor.arrays(), free.arrays()
    n = int(np.searchsorted(a['stamp_ns'], touch))  # the rows before the advance it came in
    assert 400 < n < len(a['t_s'])
    for key in ('stamp_ns', 'position_m', 'velocity_m_s', 'swing_rad', 'motor_speeds_rad_s'):
        assert np.array_equal(a[key][:n], b[key][:n]), key
    assert b['position_m'][:, 2].min() < -10.0
    assert a['position_m'][:, 2].min() >= 0.1 - 1e-9
    # the paper's flight, far from the floor: the same over it as in free space
    paper = load_scenario('flight_blade_damage').with_duration(6.0)
    over, away = run_closed_loop(paper, 'pd_ftdo').arrays(), \
        run_closed_loop(replace(paper, ground=None), 'pd_ftdo').arrays()
    for key in ('position_m', 'swing_rad', 'force_hat_n'):
        assert np.array_equal(over[key], away[key]), key


def test_in_the_lab_world_the_floor_acts_only_through_its_ground_effect():
    """The lab world's ``ground_effect`` now acts near every world's floor: at a hover of 1.5 m
    it adds 1 / (1 - (R / 4 z)^2) - 1 = 0.04 % thrust, which moves the flight by well under a
    millimetre; without it, the flight over the floor is the flight in free space."""
    from fts_aerial.core.effects import ground_effect_ratio
    sc = load_scenario('flight_blade_damage', [LAB]).with_duration(6.0)
    assert sc.effects.ground_effect is not None
    assert ground_effect_ratio(0.127, 1.5) - 1.0 == pytest.approx(4.5e-4, rel=0.01)
    no_ge = replace(sc, effects=replace(sc.effects, ground_effect=None))
    over = run_closed_loop(no_ge, 'proposed').arrays()
    away = run_closed_loop(replace(no_ge, ground=None), 'proposed').arrays()
    assert np.array_equal(over['position_m'], away['position_m'])
    near = run_closed_loop(sc, 'proposed').arrays()
    gap = np.abs(near['position_m'] - over['position_m']).max()
    assert 0.0 < gap < 1e-3


def test_fts_analyze_reads_the_crash_of_an_fts_sim_bag(tmp_path):
    from fts_aerial.analysis.series import series_from_bag
    from fts_aerial.sim.bag import write_sim_bag
    sc = load_scenario('flight_blade_damage', [FALLING]).with_duration(7.0)
    log = run_closed_loop(sc, 'ec', keep_mocap=True)
    assert log.crashed
    path = tmp_path / 'crash.mcap'
    write_sim_bag(path, log, sc)
    series = series_from_bag(path)
    assert series.crash == log.crash
    rec = compute_metrics(series.flight(), scenario=sc.name, controller='ec')
    own = _record(sc, log)
    for key in ('crashed', 'crash_time_s', 'impact_speed_m_s', 'impact_vertical_speed_m_s',
                'min_altitude_m'):
        assert rec[key] == own[key], key


def test_a_campaign_row_of_a_crash_says_so_with_the_impact(tmp_path):
    """The scalar runner's row (the compiled kernel's is held to it in
    test_campaign_kernel.py): ``crashed`` beside ``diverged``, the crash's instant and impact
    speeds as columns, NaN for the run that does not crash."""
    from fts_aerial.campaign.rows import METRIC_COLUMNS, ROW_KEYS, fly
    from fts_aerial.campaign.spec import load_campaign
    spec = tmp_path / 'falls.yaml'
    spec.write_text(f"""/**:
  ros__parameters:
    campaign:
      name: falls
      scenario_file: {PARAMS / 'flight_blade_damage.yaml'}
      duration_s: 8.0
      initial_position_m: [0.0, 0.0, 1.5]
      goal_m: [0.0, 0.0, 1.5]
      controllers: [proposed]
      seeds: 1
      cases:
        cut:
          time_s: 5.0
          fraction:
            rotor_2: [0.1, 0.5]
""")
    campaign = load_campaign(spec)
    assert {'crashed', 'crash_time_s', 'impact_speed_m_s', 'impact_vertical_speed_m_s'} <= \
        set(ROW_KEYS)
    assert 'crashed' not in METRIC_COLUMNS
    kept, fell = (fly(campaign, run) for run in campaign.runs)
    assert kept['crashed'] is False and kept['diverged'] is False
    assert all(math.isnan(kept[k]) for k in ('crash_time_s', 'impact_speed_m_s',
                                             'impact_vertical_speed_m_s'))
    assert fell['crashed'] is True and fell['diverged'] is True and not fell['recovered']
    log = run_closed_loop(campaign.scenario(campaign.runs[1]), 'proposed')
    assert fell['crash_time_s'] == log.crash.time_s
    assert fell['impact_speed_m_s'] == log.crash.speed_m_s
    assert fell['impact_vertical_speed_m_s'] == log.crash.vertical_speed_m_s
    assert fell['min_altitude_m'] >= 0.1 - 1e-9
