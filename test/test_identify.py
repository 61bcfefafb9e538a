"""fts-analyze --identify: the world's parameters back from logs flown with known ones.

A bag flown by fts-sim in a calm world with known mocap latency and noise, motor lag and rotor
drag gives each back within its interval (the motor lag within 15 %); the overlay it writes
loads as a parameter file and flies; in the lab's turbulent world every interval reported holds
the world's value, and the lag, which the air's inflow hides, is said not identified; a
synthetic log whose commands answer a force the model does not know is told from one whose
commands do not; the gyro's noise comes back from reports at rest; and on a public PX4 log
(pyulog's sample with PX4's own hover_thrust_estimate) the hover throttle comes out within 5 %
of PX4's, and what the log cannot give is said, not printed as a number. The coverage over
seeded flights is bench/bench_identify_coverage.py's (docs/identification.md).
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT

DATA = ROOT / 'test' / 'data'

CALM_WORLD = """\
/fts/plant:
  ros__parameters:
    scenario:
      damage: {time_s: [], rotor: [], fraction: []}
      mocap: {latency_s: 0.006, position_noise_std_m: 0.0005, orientation_noise_std_rad: 0.001745}
      motors: {time_constant_up_s: 0.0125, time_constant_down_s: 0.025}
      drag: {rotor_drag_coefficient: 1.0e-4, body_drag_n_s2_m2: 0.03,
             axial_drag_coefficient: 3.6e-4}
      imu: {gyro_turn_on_bias_sigma_rad_s: 0.0}
/fts/estimator:
  ros__parameters:
    estimator: {position_alpha: 0.3, position_beta: 0.05, swing_alpha: 0.3, swing_beta: 0.05}
/fts/controller:
  ros__parameters:
    gains: {omega_d_filter_s: 0.1}
"""


@pytest.fixture(scope='module')
def calm_bag(tmp_path_factory):
    """flight_blade_damage (healthy rotors) flown by fts-sim in the calm world, recorded."""
    folder = tmp_path_factory.mktemp('identify')
    world = folder / 'calm_world.yaml'
    world.write_text(CALM_WORLD)
    bag = folder / 'calm.mcap'
    proc = subprocess.run([sys.executable, '-m', 'fts_aerial.sim', 'flight_blade_damage',
                           '--controller', 'proposed', '--params', str(world), '--mcap',
                           str(bag), '--quiet'], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    return folder, bag, world


def _by_key(estimates):
    return {e.key: e for e in estimates}


def test_a_known_world_comes_back_within_its_intervals(calm_bag):
    from fts_aerial.analysis.identify import identify, read_log
    from fts_aerial.core.scenario import load_scenario
    _, bag, _ = calm_bag
    est = _by_key(identify(read_log(bag, load_scenario('flight_blade_damage').vehicle)))
    latency = est['mocap.latency_s']
    assert latency.identified and abs(latency.value - 0.006) < 0.002
    assert latency.low <= 0.006 <= latency.high
    for key, truth in (('mocap.position_noise_std_m', 0.0005),
                       ('mocap.orientation_noise_std_rad', 0.001745)):
        e = est[key]
        assert e.identified and e.low <= truth <= e.high, (key, e)
    up, down = est['motors.time_constant_up_s'], est['motors.time_constant_down_s']
    assert up.identified and abs(up.value / 0.0125 - 1.0) < 0.15 and up.low <= 0.0125 <= up.high
    assert abs(down.value / 0.025 - 1.0) < 0.15
    drag = est['drag.rotor_drag_coefficient']
    # the body's drag (0.03 N/(m/s)^2) is fitted beside the rotors' slope, not lumped into it
    assert drag.identified and abs(drag.value / 1e-4 - 1.0) < 0.15, drag
    assert drag.low <= 1e-4 <= drag.high, drag
    turbulence = est['wind.turbulence.intensity_m_s']
    assert turbulence.value < 0.1 and turbulence.low <= 0.0 <= turbulence.high  # still air
    # no rest before take-off, no bridge: said, not printed as a number
    for key in ('imu.gyro_noise_density', 'mavlink_bridge.hover_throttle'):
        assert not est[key].identified and est[key].why_not and est[key].value is None


def test_in_the_labs_turbulence_every_interval_holds_the_world_or_says_why_not(tmp_path):
    """The issue's flight: flight_blade_damage in params/world_lab_f450.yaml (0.8 m/s).

    The lag came out 7 ms with an interval up to 11 ms for a world of 12.5 ms: the commands
    there are mostly the loop's answer to the air's axial inflow, which the fit now measures
    and says; whatever it does report holds the world's value.
    """
    from fts_aerial.analysis.identify import (FEEDBACK_SHARE_LIMIT, identify, read_log,
                                              world_values)
    from fts_aerial.core.scenario import load_scenario
    lab = str(ROOT / 'params' / 'world_lab_f450.yaml')
    bag = tmp_path / 'lab.mcap'
    proc = subprocess.run([sys.executable, '-m', 'fts_aerial.sim', 'flight_blade_damage',
                           '--controller', 'proposed', '--params', lab, '--mcap', str(bag),
                           '--quiet'], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    scenario = load_scenario('flight_blade_damage', [lab])
    truth = world_values(scenario)
    assert truth['wind.turbulence.intensity_m_s'] == 0.8  # the world this test is about
    assert len(truth) == 8  # every key but the hover throttle, which needs the bridge
    est = _by_key(identify(read_log(bag, scenario.vehicle)))
    for key, value in truth.items():
        e = est[key]
        assert not e.identified or e.low <= value <= e.high, (key, value, e)
        assert e.identified or e.why_not
    up = est['motors.time_constant_up_s']
    assert not up.identified and 'loop\'s answer' in up.why_not, up
    assert up.figures['feedback_share'] > FEEDBACK_SHARE_LIMIT
    # the mocap's own parameters do not depend on the air
    for key in ('mocap.latency_s', 'mocap.position_noise_std_m',
                'mocap.orientation_noise_std_rad'):
        assert est[key].identified, est[key]


def _synthetic_lag_log(feedback: bool, seed: int, tau_up: float = 0.0125):
    """20 s at 100 Hz: a first-order lag (tau_up, 2 tau_up) of the commands plus a random walk.

    The accelerometer reads s = lag(u) / 1.6 + d + white noise (0.04 m/s^2), d a random-walk
    force (0.07 m/s^2 a report, its 2 s moving average out). ``feedback``: the commands answer
    d of 50 to 150 ms before with a small excitation beside (a hover in moving air); else they
    carry an excitation d never enters (a reference the vehicle follows in still air).
    """
    from fts_aerial.analysis.identify import FlightRecord, first_order_response
    rng = np.random.default_rng(seed)
    n, period = 2000, 10_000_000
    cmd_ns = np.arange(n, dtype=np.int64) * period + 6_000_000  # a frame 6 ms late
    imu_ns = np.arange(1, n + 1, dtype=np.int64) * period
    excitation = np.convolve(rng.normal(0.0, 1.0, n), np.ones(5) / 5, 'same')
    d = np.cumsum(rng.normal(0.0, 0.07, n))
    d -= np.convolve(np.pad(d, 100, mode='edge'), np.ones(201) / 201, 'valid')
    u = np.empty(n)
    for k in range(n):
        answer = -1.6 * d[max(0, k - 15):max(1, k - 5)].mean() if feedback else 0.0
        u[k] = 16.0 + (0.1 if feedback else 1.0) * excitation[k] + answer
    points = (imu_ns[:, None] - ((np.arange(8)[::-1] + 0.5) * period / 8).astype(np.int64))
    response = first_order_response(cmd_ns, u, points.ravel(), tau_up, 2.0 * tau_up)
    s = response.reshape(n, 8).mean(axis=1) / 1.6 + d + rng.normal(0.0, 0.04, n)
    return FlightRecord(source='synthetic', kind='mcap', imu_ns=imu_ns,
                        gyro_rad_s=np.zeros((n, 3)),
                        accel_m_s2=np.column_stack([np.zeros(n), np.zeros(n), s]),
                        cmd_ns=cmd_ns, thrust_cmd=u)


def test_the_lag_is_told_from_the_loops_answer_to_a_force_it_does_not_know():
    """Commands that do not know the force: the lag within its interval; commands that answer
    it: the share of their changes that is the answer, measured and above the limit."""
    from fts_aerial.analysis.identify import FEEDBACK_SHARE_LIMIT, estimate_motor_lag
    for seed in (1, 2):
        up, down = estimate_motor_lag(_synthetic_lag_log(False, seed))
        assert up.identified and up.low <= 0.0125 <= up.high, up
        assert down.low <= 0.025 <= down.high and abs(up.value / 0.0125 - 1.0) < 0.1
        assert up.figures['feedback_share'] < 0.3 * FEEDBACK_SHARE_LIMIT
        up, down = estimate_motor_lag(_synthetic_lag_log(True, seed))
        assert not up.identified and not down.identified and 'loop\'s answer' in up.why_not
        assert up.figures['feedback_share'] > 3.0 * FEEDBACK_SHARE_LIMIT


def test_the_overlay_loads_and_flies_the_identified_world(calm_bag):
    from fts_aerial.core.scenario import load_scenario
    from fts_aerial.sim.runner import run_closed_loop
    folder, bag, _ = calm_bag
    out, js = folder / 'identified.yaml', folder / 'identified.json'
    proc = subprocess.run([sys.executable, '-m', 'fts_aerial.analysis.cli', str(bag),
                           '--identify', '--out', str(out), '--json', str(js)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert 'motors.time_constant_up_s' in proc.stdout and 'not identified' in proc.stdout
    rows = {r['key']: r for r in json.loads(js.read_text())}
    sc = load_scenario('flight_blade_damage', [out])
    assert sc.mocap.latency_s == pytest.approx(rows['mocap.latency_s']['value'], rel=1e-3)
    assert sc.effects.motors.time_constant_up_s == pytest.approx(
        rows['motors.time_constant_up_s']['value'], rel=1e-3)
    assert sc.effects.drag.rotor_drag_coefficient == pytest.approx(
        rows['drag.rotor_drag_coefficient']['value'], rel=1e-3)
    assert '# imu.gyro_noise_density: not identified' in out.read_text()
    log = run_closed_loop(sc.with_duration(2.0), 'proposed')
    assert not log.diverged


def test_the_gyro_noise_comes_back_from_reports_at_rest():
    from fts_aerial.analysis.identify import FlightRecord, estimate_gyro_noise
    from fts_aerial.core.world import ImuModel, ImuSimulator
    rate = 250.0
    imu = ImuSimulator(ImuModel(0.0003394, 3.8785e-5, 0.0), seed=2, rate_hz=rate)
    reports = np.array([imu.measure((0.0, 0.0, 0.0))[0] for _ in range(2000)])
    t = (np.arange(2000) * (1e9 / rate)).astype(np.int64)
    rec = FlightRecord(source='rest', kind='mcap', imu_ns=t, gyro_rad_s=reports,
                       rest_windows_ns=[(0, int(t[-1]) + 1)])
    e = estimate_gyro_noise(rec)
    assert e.identified and e.low <= 0.0003394 <= e.high
    assert abs(e.value / 0.0003394 - 1.0) < 0.05


def test_a_px4_log_gives_its_hover_throttle_beside_px4s_estimate():
    from fts_aerial.analysis.identify import identify, read_log
    est = _by_key(identify(read_log(DATA / 'sample_px4_events.ulg')))
    hover = est['mavlink_bridge.hover_throttle']
    assert hover.identified
    assert abs(hover.value / 0.4901 - 1.0) < 0.05, hover  # PX4's own estimate in that log
    assert "hover_thrust_estimate 0.4901" in hover.quality
    gyro = est['imu.gyro_noise_density']
    assert gyro.identified and 1e-5 < gyro.value < 1e-2  # an IMU's order, at rest before arming
    assert est['mocap.latency_s'].why_not == 'a PX4 log has no motion capture'
    for key in ('motors.time_constant_up_s', 'drag.rotor_drag_coefficient'):
        assert not est[key].identified and est[key].why_not


def test_bad_logs_get_one_clear_line(tmp_path):
    junk = tmp_path / 'junk.ulg'
    junk.write_bytes(b'not a log')
    for path, says in ((tmp_path / 'missing.mcap', 'no such log'),
                       (junk, 'not a readable PX4 log')):
        proc = subprocess.run([sys.executable, '-m', 'fts_aerial.analysis.cli', str(path),
                               '--identify'], cwd=ROOT, capture_output=True, text=True,
                              timeout=120)
        assert proc.returncode == 2 and says in proc.stderr and 'Traceback' not in proc.stderr


def test_a_bridge_bag_gives_the_hover_throttle_that_the_bridge_reads(tmp_path):
    """The sitl/field graph's bag: the hover throttle is --calibrate-thrust's, written where the
    bridge's strict loader takes it."""
    from test_thrust_calibration import (BRIDGE_NODE, U_TRUE, VEHICLE, VEHICLE_FILE, _flight,
                                         _write_bag)
    from fts_aerial.analysis.identify import identify, overlay_yaml, read_log
    from fts_aerial.core.node_params import NodeParameters
    from fts_aerial.nodes.mavlink_bridge import bridge_config
    bag = tmp_path / 'flight.mcap'
    _write_bag(bag, _flight())
    est = _by_key(identify(read_log(bag, VEHICLE)))
    hover = est['mavlink_bridge.hover_throttle']
    assert hover.identified and hover.value == pytest.approx(U_TRUE, abs=1e-3)
    assert hover.low - 1e-9 <= U_TRUE <= hover.high + 1e-9  # an exact synthetic flight
    assert est['mocap.latency_s'].why_not  # that bag has no mocap: said so
    out = tmp_path / 'overlay.yaml'
    out.write_text(overlay_yaml(list(est.values()), str(bag)))
    cfg = bridge_config(NodeParameters.from_files(
        BRIDGE_NODE, [VEHICLE_FILE, out], {'url': 'udpout:127.0.0.1:14580'}))
    assert cfg.thrust.hover_throttle == pytest.approx(hover.value, abs=1e-4)
