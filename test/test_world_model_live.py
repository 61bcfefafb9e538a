"""One world offline and live: the fault scenario (lab mocap noise, a 0.3 s dropout, a 0.2 s
payload occlusion, 1 % random frame loss) flown by fts-sim and by fts-bringup --profile sim (the
session's shared ``fault_flight``), and what its bag holds."""

from __future__ import annotations

import json

import numpy as np
import pytest
from live_helpers import LOCKSTEP_TOLERANCE, assert_bag_finite, lockstep_vs_offline

from fts_aerial.analysis.cli import analyze_bag
from fts_aerial.bag.reader import BagReader

pytestmark = pytest.mark.live


def test_fault_scenario_offline_and_live_agree(fault_flight):
    """In lockstep the live graph flies the faults fts-sim flies: the same noise, the same
    frames lost, every command at the same instant within the sums' rounding."""
    from fts_aerial.sim.cli import simulate
    from fts_aerial.core.scenario import load_scenario
    scenario = load_scenario('flight_mocap_faults')
    goal = np.array(scenario.goal_m)
    offline, _ = simulate('flight_mocap_faults', ['proposed'])
    assert fault_flight.code == 0, fault_flight.output
    live = json.loads((fault_flight.folder / 'metrics.json').read_text())
    off = offline[0]
    assert np.linalg.norm(np.array(off['final_position_m']) - goal) < 0.02, off
    assert np.linalg.norm(np.array(live['final_position_m']) - goal) < 0.02, live
    same = lockstep_vs_offline(fault_flight.bag, 'flight_mocap_faults', [],
                               scenario.duration_s)
    assert same['commands'] == same['rows'] and same['same_instants'], same
    # the truth of every frame captured at a control instant (none in the dropout's)
    assert same['truth_matched'] > 0.9 * same['rows'], same
    assert max(same['thrust_n'], same['torque_nm'], same['position_m'],
               same['state_m']) < LOCKSTEP_TOLERANCE, same
    assert live['final_position_m'] == pytest.approx(off['final_position_m'], abs=1e-9)
    # the live graph flew the same faults: the plant lost frames, the controller's failsafe
    # flew the dropout and control resumed
    logs = fault_flight.folder / 'logs'
    controller_log = (logs / 'controller.log').read_text()
    assert 'failsafe (level attitude, descending)' in controller_log
    assert 'control resumes' in controller_log
    assert '1 dropouts, 1 payload occlusions, frame loss 1.0%' in (logs / 'plant.log').read_text()


def test_the_noisy_flights_bag_is_whole_finite_and_gives_the_summary_again(fault_flight):
    """Through lab noise and the faults: swing < 10 deg; the recorder lost nothing, the bag is
    finalised, holds only finite numbers, and alone reproduces bringup's summary."""
    assert fault_flight.code == 0, fault_flight.output
    record = json.loads((fault_flight.folder / 'metrics.json').read_text())
    assert max(record['max_swing_deg']) < 10.0, record
    again, _ = analyze_bag(fault_flight.bag)
    assert again == record
    assert BagReader(fault_flight.bag).open().finalised
    assert_bag_finite(fault_flight.bag)
    assert 'LOST' not in fault_flight.output  # the recorder's count: every message written


def test_the_lab_world_flies_live_as_offline(tmp_path):
    """params/world_lab_f450.yaml (motors, drags, indoor turbulence, lab mocap, PX4's loop) over
    the F450's flight with a cut rotor: the sitl graph (the plant node behind the emulated PX4)
    flies the same effects as fts-sim with its attitude loop, from the same seed."""
    from live_helpers import Bringup, fresh_domain, loaded_host_preflight
    from fts_aerial.sim.cli import simulate
    from fts_aerial.core.scenario import load_scenario
    from conftest import ROOT
    world = str(ROOT / 'params' / 'world_lab_f450.yaml')
    goal = np.array(load_scenario('flight_blade_damage').goal_m)
    offline, _ = simulate('flight_blade_damage', ['proposed'], duration=10.0, overlays=[world])
    # the pre-flight check's lab thresholds have tests of their own: on a loaded host a
    # stall's stale-state failsafe command would stop this flight before it starts
    run = Bringup(['--profile', 'sitl', '--scenario', 'flight_blade_damage', '--duration', '10',
                   '--params', world, str(loaded_host_preflight(tmp_path))], fresh_domain(),
                  tmp_path / 'live')
    assert run.wait(timeout=180) == 0, run.output()
    assert 'world: motors, drag, payload_drag, wind, ground_effect;' in \
        (tmp_path / 'live' / 'logs' / 'plant.log').read_text()
    live = json.loads((tmp_path / 'live' / 'metrics.json').read_text())
    off = offline[0]
    # the lab's turbulence (0.8 m/s) keeps the vehicle within a few centimetres of the goal
    # (Table II's steady-state errors, 1-2 cm per axis); both flights meet the same air
    assert np.linalg.norm(np.array(off['final_position_m']) - goal) < 0.06, off
    assert np.linalg.norm(np.array(live['final_position_m']) - goal) < 0.06, live
    assert np.linalg.norm(np.subtract(live['final_position_m'], off['final_position_m'])) < 0.01
    assert abs(max(live['max_swing_deg']) - max(off['max_swing_deg'])) < 1.5, (live, off)
