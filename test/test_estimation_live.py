"""Slow, late feedback live: 30 Hz mocap 40 ms late, the fusing estimator, through the sim graph.

``fts-bringup --scenario flight_blade_damage --params params/mocap_30hz.yaml``: the plant
publishes its IMU at 100 Hz and the frames at 30 Hz 40 ms after their capture; the estimator
publishes a state per IMU report, stamped at the report's own time (not at a frame's), with
the covariance in the odometry; the flight lands where fts-sim flies the same overlay.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from live_helpers import (LOCKSTEP_TOLERANCE, Bringup, fresh_domain, loaded_host_preflight,
                          lockstep_vs_offline)

from fts_aerial.bag.reader import BagReader
from msg_adapters import ros

pytestmark = pytest.mark.live


def test_on_30_hz_mocap_the_states_come_at_the_imu_rate_and_the_flight_lands_as_offline(
        tmp_path):
    from conftest import ROOT

    from fts_aerial.core.scenario import load_scenario
    from fts_aerial.sim.cli import simulate
    overlay = str(ROOT / 'params' / 'mocap_30hz.yaml')
    scenario = load_scenario('flight_blade_damage', [overlay])
    assert scenario.estimator.kind == 'fusing' and scenario.mocap.rate_hz == 30.0
    goal = np.array(scenario.goal_m)
    offline, _ = simulate('flight_blade_damage', ['proposed'], duration=10.0,
                          overlays=[overlay])
    run = Bringup(['--scenario', 'flight_blade_damage', '--duration', '10', '--params',
                   overlay, str(loaded_host_preflight(tmp_path))], fresh_domain(),
                  tmp_path / 'live')
    assert run.wait(timeout=180) == 0, run.output()
    live = json.loads((tmp_path / 'live' / 'metrics.json').read_text())
    off = offline[0]
    assert np.linalg.norm(np.array(off['final_position_m']) - goal) < 0.02, off
    assert np.linalg.norm(np.array(live['final_position_m']) - goal) < 0.02, live
    # in lockstep the live flight is fts-sim's: every command at the same instant, the same
    # within the sums' rounding, and so is the ground truth
    same = lockstep_vs_offline(tmp_path / 'live' / 'run.mcap', 'flight_blade_damage', [overlay],
                               10.0)
    assert same['commands'] == same['rows'] == 1001 and same['same_instants'], same
    # the states each command used (the 30 Hz frames' truth falls between the control rows)
    assert same['states_matched'] >= 1000, same
    assert max(same['thrust_n'], same['torque_nm'], same['state_m']) < LOCKSTEP_TOLERANCE, same
    # (the metrics' swing: the bag's truth at the 30 Hz frames, fts-sim's at every row)
    assert abs(max(live['max_swing_deg']) - max(off['max_swing_deg'])) < 0.05, (live, off)
    with BagReader(tmp_path / 'live' / 'run.mcap') as bag:
        odom = [m.message for m in bag.messages(['/fts/state/odom'])]
        quad = [ros.time_to_ns(m.message.header.stamp) for m in bag.messages(
            ['/mocap/quad/pose'])]
        imu = [ros.time_to_ns(m.message.header.stamp) for m in bag.messages(['/fts/imu'])]
        first_cmd = min(ros.time_to_ns(m.message.header.stamp) for m in bag.messages(
            ['/fts/cmd']))
        diags = [st for m in bag.messages(['/diagnostics']) for st in m.message.status]
    states = [ros.time_to_ns(m.header.stamp) for m in odom]
    assert len(quad) > 200 and len(states) > 3 * len(quad) - 30
    # the frames on the 30 Hz grid of their capture, the states on the IMU's 10 ms, each
    # stamped with its IMU report (simulated time: exactly)
    # (in flight: the rest's grid before it starts where the vehicle was first seen, as in
    # fts-sim)
    period = round(1e9 / 30)
    flying_quad = [s for s in quad if s >= first_cmd]
    assert set(np.diff(flying_quad)) <= {period - 1, period, period + 1}, set(np.diff(quad))
    assert set(np.diff(states)) == {10_000_000}, set(np.diff(states))
    # at their own time: in flight one state per IMU report, none at a frame's stamp (the
    # alpha-beta way); the rest's first reports can precede the recorder's match
    flying, reports = [s for s in states if s >= first_cmd], [s for s in imu if s >= first_cmd]
    assert set(flying) <= set(reports) and len(flying) >= len(reports) - 1, \
        (len(flying), len(reports))
    # the odometry carries the fused covariance: once settled, the position's within a few
    # millimetres, growing over the IMU reports between frames and falling at each frame
    cov = np.array([m.pose.covariance[0] for m in odom[200:]])
    assert (cov > 0).all() and np.sqrt(cov).max() < 0.005
    grows = np.diff(cov) > 0
    assert 0.55 < grows.mean() < 0.8  # two reports in three between the frames
    # and its health says how: fusing, frames fused late but none too old, states at 100 Hz
    last = [{kv.key: kv.value for kv in st.values} for st in diags if 'estimator' in st.name][-1]
    assert last['estimator_kind'] == 'fusing', last
    assert int(last['frames_fused']) > 200 and int(last['dropped_too_old']) == 0, last
    assert int(last['gated_position']) == 0, last  # a clean world: no fix taken for an outlier
    assert float(last['state_rate_hz']) == pytest.approx(100.0, abs=0.5), last  # of sim time
