"""fts-analyze --identify: the world's parameters back from logs flown with known ones.

A bag flown by fts-sim in a calm world with known mocap latency and noise, motor lag and rotor
drag gives each back within its interval (the motor lag within 15 %); the overlay it writes
loads as a parameter file and flies; the gyro's noise comes back from reports at rest; and on
a public PX4 log (pyulog's sample with PX4's own hover_thrust_estimate) the hover throttle comes
out within 5 % of PX4's, and what the log cannot give is said, not printed as a number.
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
    # the body's drag (0.03 N/(m/s)^2 at these speeds) lumps into the rotors' slope
    assert drag.identified and abs(drag.value / 1e-4 - 1.0) < 0.15, drag
    assert est['wind.turbulence.intensity_m_s'].value < 0.1  # still air
    # no rest before take-off, no bridge: said, not printed as a number
    for key in ('imu.gyro_noise_density', 'mavlink_bridge.hover_throttle'):
        assert not est[key].identified and est[key].why_not and est[key].value is None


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
