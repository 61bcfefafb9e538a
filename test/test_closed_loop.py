"""The paper's Sec. IV-A figures, reproduced offline (noise-free, tanh(10 s) switching)."""

import numpy as np
import pytest

from conftest import run_metrics


def _conv_ok(record, limit=1.5):
    for event in record['observer_convergence_s']:
        assert event['thrust_s'] is not None and event['thrust_s'] < limit, event
        for t in event['torque_s']:
            assert t is not None and t < limit, event


def test_hover_blade_damage(hover_scenario):
    prop, log = run_metrics(hover_scenario, 'proposed')
    pd, _ = run_metrics(hover_scenario, 'pd_ftdo')
    ec, _ = run_metrics(hover_scenario, 'ec')
    assert max(prop['steady_state_error_m']) < 0.005
    assert max(prop['max_swing_deg']) < 4.5
    assert max(pd['steady_state_error_m']) < 0.005
    assert max(pd['max_swing_deg']) >= 2.0 * max(prop['max_swing_deg'])
    # f_c2 cannot hold altitude after the 30% cut (docs/design.md section 5)
    assert ec['final_position_m'][2] < hover_scenario.goal_m[2] - 0.5
    _conv_ok(prop)
    _conv_ok(pd)
    assert all(np.all(np.isfinite(v)) for v in log.arrays().values())


def test_flight_blade_damage(flight_scenario):
    prop, _ = run_metrics(flight_scenario, 'proposed')
    pd, _ = run_metrics(flight_scenario, 'pd_ftdo')
    ec, _ = run_metrics(flight_scenario, 'ec')
    assert max(prop['steady_state_error_m']) < 0.005
    assert max(prop['max_swing_deg']) < 7.0
    assert max(pd['max_swing_deg']) > max(prop['max_swing_deg'])
    assert ec['steady_state_error_m'][2] > 0.1
    _conv_ok(prop)
    _conv_ok(pd)


def test_metrics_record_keys(hover_scenario):
    from fts_aerial.core.metrics import METRIC_KEYS
    prop, _ = run_metrics(hover_scenario, 'proposed')
    assert tuple(prop) == METRIC_KEYS
    assert len(prop['steady_state_error_m']) == 3 and len(prop['max_swing_deg']) == 2
    assert len(prop['observer_convergence_s']) == 2
    # simulated over wall time (how fast this machine runs it is bench/bench_closed_loop.py's)
    assert prop['wall_time_s'] > 0.0
    assert prop['realtime_factor'] == pytest.approx(prop['duration_s'] / prop['wall_time_s'])


def test_true_disturbance_matches_the_damage_model(hover_scenario):
    """Right after the 30% cut of rotor 1 the thrust loss is 65.7% of that rotor's lift."""
    _, log = run_metrics(hover_scenario, 'proposed')
    a = log.arrays()
    k = int(np.searchsorted(a['t_s'], 10.0 - 1e-9))
    speeds = a['motor_speeds_rad_s'][k]
    lost = 0.657 * hover_scenario.vehicle.thrust_coeff * speeds[0] ** 2
    rz = a['rotation'][k][:, 2]
    np.testing.assert_allclose(a['force_true_n'][k], -lost * rz, rtol=1e-3)
    assert a['force_true_n'][k - 1] == pytest.approx(np.zeros(3))
