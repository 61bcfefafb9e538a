"""One world offline and live: the fault scenario (lab mocap noise, a 0.3 s dropout, a 0.2 s
payload occlusion, 1 % random frame loss) flown by fts-sim and by fts-bringup --profile sim."""

from __future__ import annotations

import json

import numpy as np
import pytest
from live_helpers import Bringup, fresh_domain

pytestmark = pytest.mark.live


def test_fault_scenario_offline_and_live_agree(tmp_path):
    from fts_aerial.sim.cli import simulate
    from fts_aerial.sim.scenario import load_scenario
    scenario = load_scenario('flight_mocap_faults')
    goal = np.array(scenario.goal_m)
    run = Bringup(['--profile', 'sim', '--scenario', 'flight_mocap_faults'], fresh_domain(),
                  tmp_path / 'live')
    offline, _ = simulate('flight_mocap_faults', ['proposed'])
    assert run.wait(timeout=180) == 0, run.output()
    live = json.loads((tmp_path / 'live' / 'metrics.json').read_text())
    off = offline[0]
    assert np.linalg.norm(np.array(off['final_position_m']) - goal) < 0.02, off
    assert np.linalg.norm(np.array(live['final_position_m']) - goal) < 0.02, live
    assert np.linalg.norm(np.subtract(live['final_position_m'], off['final_position_m'])) < 0.01
    assert abs(max(live['max_swing_deg']) - max(off['max_swing_deg'])) < 1.5, (live, off)
    # the live graph flew the same faults: the plant lost frames, the controller's failsafe
    # flew the dropout and control resumed
    logs = tmp_path / 'live' / 'logs'
    controller_log = (logs / 'controller.log').read_text()
    assert 'failsafe (level attitude, descending)' in controller_log
    assert 'control resumes' in controller_log
    assert '1 dropouts, 1 payload occlusions, frame loss 1.0%' in (logs / 'plant.log').read_text()
