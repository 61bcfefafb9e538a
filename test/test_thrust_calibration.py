"""Thrust calibration from a flight log: the fit against closed forms, the bag and the CLI, and
a live sitl calibration whose overlay takes the FTDO's thrust disturbance away."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from fts_aerial.analysis.calibration import (BRIDGE_NODE, CalibrationError, HoverWindow,
                                             ThrustLog, calibrate, fit_hover_throttle,
                                             fit_linear_gain, select_hover,
                                             thrust_log_from_bag)
from fts_aerial.analysis.cli import main as analyze
from fts_aerial.bag.writer import BagWriter
from fts_aerial.core.controllers import ControlOutput
from fts_aerial.core.node_params import NodeParameters
from fts_aerial.core.params import load_ros_parameters, vehicle_from_mapping
from fts_aerial.core.plant import PlantState
from fts_aerial.core.so3 import rot_x
from fts_aerial.topics import TOPICS
from msg_adapters import ros

from conftest import PARAMS
from live_helpers import CONTROL_PATH_STALL

VEHICLE_FILE = PARAMS / 'vehicle_f450.yaml'
VEHICLE = vehicle_from_mapping(load_ros_parameters(VEHICLE_FILE)['vehicle'], str(VEHICLE_FILE))
W = VEHICLE.hover_thrust_n
T0 = 1_800_000_000_000_000_000  # [ns]
U_BRIDGE, U_TRUE = 0.5, 0.6  # the bridge's hover throttle, the vehicle's


def _flight(rate_hz: float = 100.0, duration_s: float = 20.0, damage_s: float = 15.0,
            tilt_rad: float = 0.05, noise_n: float = 0.0, seed: int = 0,
            bridge_model: str = 'hover') -> dict[str, np.ndarray]:
    """A consistent synthetic flight with the vehicle's hover throttle U_TRUE, bridge U_BRIDGE.

    Frozen until 2 s; a fast climb at 3-4 s (a_z up to 1.6 m/s^2), a slow one at 5-9 s, hover
    after; from ``damage_s`` a rotor gives less, which the FTDO sees as another -1.5 N. Each
    sample obeys (M + m)(g + a_z) = f_true c, f_true = u W / U_TRUE, u = U_BRIDGE f_cmd / W
    (or u = sqrt(f_cmd / F) with ``bridge_model='quadratic'``) and the converged FTDO
    d_z = (M + m)(g + a_z) - f_cmd c (+ the damage's share).
    """
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    a_z = np.where((t >= 3.0) & (t < 4.0), 1.6 * np.sin(2 * math.pi * (t - 3.0)), 0.0) + \
        np.where((t >= 5.0) & (t < 9.0), 0.1 * np.sin(0.5 * math.pi * (t - 5.0)), 0.0)
    v_z = np.cumsum(a_z) / rate_hz
    flying = t >= 2.0
    c = np.where(flying, math.cos(tilt_rad), 1.0)
    m, g = VEHICLE.total_mass_kg, VEHICLE.gravity_m_s2
    damaged = t >= damage_s
    f_true = m * (g + a_z) / c + np.where(damaged, 1.5, 0.0) / c  # rotors command more
    u = U_TRUE * f_true / W
    f_cmd = W * u / U_BRIDGE if bridge_model == 'hover' else VEHICLE.max_thrust_n * u * u
    d_z = m * (g + a_z) - f_cmd * c
    d_z = np.where(flying, d_z, 0.0)
    d_z = d_z + np.random.default_rng(seed).normal(0.0, noise_n, len(t)) * flying
    return {'t': t, 'a_z': a_z, 'v_z': v_z, 'flying': flying, 'c': c, 'f_cmd': f_cmd,
            'd_z': d_z, 'u': u, 'damaged': damaged}


def _log(f: dict[str, np.ndarray], damage_s: float | None = None) -> ThrustLog:
    return ThrustLog(t_s=f['t'], thrust_cmd_n=f['f_cmd'], normalised=f['u'],
                     disturbance_z_n=f['d_z'], velocity_z_m_s=f['v_z'], thrust_axis_z=f['c'],
                     flying=f['flying'] & ~f['damaged'], flight_start_s=2.0, hover_thrust_n=W,
                     total_mass_kg=VEHICLE.total_mass_kg, gravity_m_s2=VEHICLE.gravity_m_s2,
                     thrust_model='hover', hover_throttle=U_BRIDGE,
                     max_thrust_n=VEHICLE.max_thrust_n, thrust_clamp_n=0.9 * VEHICLE.max_thrust_n,
                     damage_s=damage_s)


def test_least_squares_through_the_origin_closed_form():
    rng = np.random.default_rng(3)
    z = rng.uniform(5.0, 10.0, 500)
    e = rng.normal(0.0, 0.2, 500)
    fit = fit_linear_gain(z, 1.7 * z + e)
    # x_hat = x + sum(z e) / sum(z^2), exactly
    assert fit.x == pytest.approx(1.7 + np.dot(z, e) / np.dot(z, z), rel=1e-12)
    r = 1.7 * z + e - fit.x * z
    assert fit.residual_rms == pytest.approx(math.sqrt(np.mean(r * r)), rel=1e-12)
    # white residuals: se = s / sqrt(sum z^2), n_eff close to n
    assert fit.effective_samples > 0.8 * 500
    s = math.sqrt(np.dot(r, r) / 499)
    assert fit.standard_error == pytest.approx(s / math.sqrt(np.dot(z, z)) *
                                               math.sqrt(500 / fit.effective_samples))
    # no noise: exact, zero error
    exact = fit_linear_gain(z, 1.7 * z)
    assert exact.x == pytest.approx(1.7, rel=1e-14) and exact.standard_error < 1e-12
    # correlated residuals (a slow drift) count as fewer samples and widen the error
    drift = 0.2 * np.sin(np.linspace(0.0, 3.0, 500))
    slow = fit_linear_gain(z, 1.7 * z + drift)
    assert slow.effective_samples < 50
    with pytest.raises(CalibrationError):
        fit_linear_gain(np.zeros(10), np.ones(10))


def test_hover_throttle_from_thrust_closed_form():
    u = np.full(300, 0.55)
    u_h, se, (lo, hi), _ = fit_hover_throttle(u, u * W / 0.62, W)
    assert u_h == pytest.approx(0.62, rel=1e-12) and se < 1e-12
    assert lo == pytest.approx(0.62) and hi == pytest.approx(0.62)


def test_windows_keep_hover_and_slow_climbs_only():
    f = _flight()
    mask = select_hover(_log(f))
    t = f['t']
    assert not mask[t < 4.0].any()  # frozen, settling, the fast climb
    assert mask[(t > 6.0) & (t < 8.5)].any()  # the slow climb (|a_z| <= 0.1)
    assert mask[(t > 10.0) & (t < 14.9)].all()  # hover
    assert not mask[t >= 15.0].any()  # damaged


def test_calibration_recovers_the_true_hover_throttle():
    fit = calibrate(_log(_flight()))
    assert fit.hover_throttle == pytest.approx(U_TRUE, rel=1e-9)
    assert fit.hover_throttle_acc == pytest.approx(U_TRUE, rel=1e-3)
    # the bridge's 0.5 against 0.6: f_cmd = W U_TRUE / U_BRIDGE in hover, of which the
    # vehicle gives W, so the FTDO saw d_z = W (1 - U_TRUE / U_BRIDGE), -20 % of the weight
    assert fit.disturbance_before == pytest.approx(1.0 - U_TRUE / U_BRIDGE, rel=0.02)
    assert fit.old_hover_throttle == U_BRIDGE and fit.samples > 900
    # the hover model fits better than the quadratic one (the truth is the hover model)
    assert fit.residual_rms_n < 1e-9 < fit.residual_rms_quadratic_n
    # with noise on the FTDO's estimate the 95 % interval holds the truth
    noisy = calibrate(_log(_flight(noise_n=0.1, seed=7)))
    lo, hi = noisy.interval_95
    assert lo < U_TRUE < hi and hi - lo < 0.01


def test_too_few_hover_samples():
    f = _flight(duration_s=4.5)
    with pytest.raises(CalibrationError, match='samples in hover'):
        calibrate(_log(f))
    f = _flight()
    with pytest.raises(CalibrationError, match='samples in hover'):
        calibrate(_log(f), HoverWindow(min_samples=10_000))
    # damage early in the flight: the message says so
    f = _flight(damage_s=4.0)
    with pytest.raises(CalibrationError, match='rotor damage at 2.0 s into the flight'):
        calibrate(_log(f, damage_s=4.0))


def _write_bag(path: Path, f: dict[str, np.ndarray], *, bridge: bool = True,
               scenario: str | None = None, bridge_model: str = 'hover') -> None:
    """The topics a sitl flight records, from a synthetic flight (100 Hz)."""
    topics = ['/fts/cmd', '/fts/disturbance/force', '/fts/state/odom',
              '/fts/vehicle/offboard_active', '/sim/rotor_health'] + \
        (['/diagnostics'] if bridge else [])
    types = {'/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
             '/fts/vehicle/offboard_active': 'std_msgs/msg/Bool'}
    from std_msgs.msg import Bool
    with BagWriter(path) as w:
        for name in topics:
            w.add_topic(name, types.get(name) or TOPICS[name].type_name,
                        TOPICS[name].qos if name in TOPICS else 'reliable')
        z = 1.0
        for k, t in enumerate(f['t']):
            stamp = T0 + int(round(t * 1e9))
            z += f['v_z'][k] * 0.01
            rot = rot_x(math.acos(f['c'][k]))
            state = PlantState(position=np.array([0.0, 0.0, z]),
                               velocity=np.array([0.0, 0.0, f['v_z'][k]]), rotation=rot)
            w.write('/fts/state/odom', serialize_message(ros.odom_msg(stamp, state)), stamp)
            out = ControlOutput(float(f['f_cmd'][k]), np.zeros(3), rot, np.zeros(3),
                                np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
            w.write('/fts/cmd', serialize_message(ros.cmd_msg(stamp, out)), stamp)
            w.write('/fts/disturbance/force', serialize_message(
                ros.vector3_msg(stamp, 'world', [0.0, 0.0, float(f['d_z'][k])])), stamp)
            if k % 100 == 0:
                w.write('/fts/vehicle/offboard_active',
                        serialize_message(Bool(data=bool(f['flying'][k]))), stamp)
                health = [0.7, 1.0, 1.0, 1.0] if f['damaged'][k] else [1.0] * 4
                w.write('/sim/rotor_health',
                        serialize_message(ros.float_array_msg(health, 'rotor')), stamp)
                if bridge:
                    values = {'thrust_model': bridge_model, 'hover_throttle': U_BRIDGE,
                              'thrust_max_n': 0.9 * VEHICLE.max_thrust_n}
                    w.write('/diagnostics', serialize_message(ros.diagnostics_msg(
                        stamp, [(BRIDGE_NODE, 0, 'link up', values)])), stamp)
        w.add_metadata('fts_aerial', {'source': 'test', **({'scenario': scenario}
                                                           if scenario else {})})


def test_bag_to_overlay_that_the_bridge_reads(tmp_path):
    bag = tmp_path / 'flight.mcap'
    _write_bag(bag, _flight())
    log = thrust_log_from_bag(bag, VEHICLE)
    assert log.thrust_model == 'hover' and log.hover_throttle == U_BRIDGE
    assert log.damage_s == pytest.approx(15.0)  # the first rotor_health below 1
    assert log.flight_start_s == pytest.approx(2.0, abs=0.011)
    # u is the bridge's model applied to f_cmd: U_BRIDGE f_cmd / W
    assert np.allclose(log.normalised, U_BRIDGE * log.thrust_cmd_n / W)
    out = tmp_path / 'bridge_thrust.yaml'
    assert analyze([str(bag), '--calibrate-thrust', '--out', str(out), '--vehicle',
                    str(VEHICLE_FILE)]) == 0
    text = out.read_text()
    assert str(bag) in text and 'hover_throttle 0.5000' in text
    # the bridge's own strict loader takes the overlay on top of the vehicle file
    from fts_aerial.nodes.mavlink_bridge import bridge_config
    cfg = bridge_config(NodeParameters.from_files(
        BRIDGE_NODE, [VEHICLE_FILE, out], {'url': 'udpout:127.0.0.1:14580'}))
    assert cfg.thrust.hover_throttle == pytest.approx(U_TRUE, abs=1e-4)
    assert str(cfg.thrust.kind) == 'hover'


def test_a_quadratic_bridge_calibrated_to_the_hover_model(tmp_path):
    """The bag's bridge flew the quadratic model: u = sqrt(f_cmd / F) as it sent it, and the
    fit gives the vehicle's hover throttle all the same (the overlay switches to ``hover``)."""
    bag = tmp_path / 'quadratic.mcap'
    f = _flight(bridge_model='quadratic')
    _write_bag(bag, f, bridge_model='quadratic')
    log = thrust_log_from_bag(bag, VEHICLE)
    assert log.thrust_model == 'quadratic'
    assert np.allclose(log.normalised, np.sqrt(log.thrust_cmd_n / VEHICLE.max_thrust_n))
    fit = calibrate(log)
    assert fit.hover_throttle == pytest.approx(U_TRUE, rel=1e-9)
    assert fit.old_model == 'quadratic'


def test_cli_bad_input_one_line_exit_2(tmp_path, capsys):
    def fails(*argv: str) -> str:
        assert analyze(list(argv)) == 2
        err = capsys.readouterr().err
        assert err.count('\n') == 1, err
        return err

    assert 'no such bag' in fails(str(tmp_path / 'none.mcap'), '--calibrate-thrust')
    no_bridge = tmp_path / 'no_bridge.mcap'
    _write_bag(no_bridge, _flight(duration_s=3.0), bridge=False)
    assert 'lacks /diagnostics' in fails(str(no_bridge), '--calibrate-thrust', '--vehicle',
                                         str(VEHICLE_FILE))
    short = tmp_path / 'short.mcap'
    _write_bag(short, _flight(duration_s=4.5), scenario='hover_blade_damage')
    # the vehicle of the bag's scenario, found by name; too little hover in 4.5 s
    assert 'samples in hover or slow climbs' in fails(str(short), '--calibrate-thrust')
    unnamed = tmp_path / 'unnamed.mcap'
    _write_bag(unnamed, _flight(duration_s=3.0))
    assert '--vehicle' in fails(str(unnamed), '--calibrate-thrust')
    assert 'one bag' in fails(str(short), str(short), '--calibrate-thrust')
    assert 'go with --calibrate-thrust' in fails(str(short), '--out', 'x.yaml')


@CONTROL_PATH_STALL
@pytest.mark.live
def test_sitl_calibration_takes_the_thrust_disturbance_away(tmp_path):
    """fts-bringup sitl with the emulated PX4's hover throttle at 0.6 and the bridge's at 0.5
    (20 % apart), no damage; calibrate from that bag, fly again with the overlay.

    Both flights hover where they start (``--goal`` at the scenario's initial position), as a
    calibration flight does: flying hover_blade_damage's 1.4 m move instead, a loaded host's
    slower transient once left 42 hover samples of a 7 s flight (200 are needed).
    """
    from live_helpers import Bringup, fresh_domain
    vehicle = tmp_path / 'vehicle_truth.yaml'  # the emulator's truth, and no blade damage
    vehicle.write_text('/fts/plant:\n  ros__parameters:\n    mavlink:\n'
                       f'      hover_throttle: {U_TRUE}\n    scenario:\n      damage:\n'
                       '        time_s: []\n        rotor: []\n        fraction: []\n')

    from fts_aerial.core.scenario import load_scenario
    hover = load_scenario('hover_blade_damage')
    start, hover_vehicle = hover.initial_position_m, hover.vehicle

    def fly(name: str, *params: Path) -> Path:
        # the pre-flight check has tests of its own; here a state frame that a loaded machine
        # delivers late would stop the calibration flight before it starts
        run = Bringup(['--profile', 'sitl', '--scenario', 'hover_blade_damage', '--duration',
                       '8', '--goal', *map(str, start), '--skip-preflight', '--params',
                       *map(str, params)], fresh_domain(), tmp_path / name)
        code = run.wait(timeout=240)
        assert code == 0, run.output()
        assert 'offboard on: vehicle answered accepted' in run.output(), run.output()
        return tmp_path / name / 'run.mcap'

    first = fly('first', vehicle)
    overlay = tmp_path / 'bridge_thrust.yaml'
    assert analyze([str(first), '--calibrate-thrust', '--out', str(overlay)]) == 0
    fitted = load_ros_parameters(overlay, BRIDGE_NODE)['hover_throttle']
    before = calibrate(thrust_log_from_bag(first, hover_vehicle))
    assert abs(before.disturbance_before) > 0.1  # the mismatch was there to see
    assert abs(fitted - U_TRUE) < 0.02 * U_TRUE, fitted
    lo, hi = before.interval_95
    assert hi - lo < 0.02 * U_TRUE

    second = fly('second', vehicle, overlay)
    log = thrust_log_from_bag(second, hover_vehicle)
    assert log.hover_throttle == pytest.approx(fitted)  # the bridge flew the overlay
    mask = select_hover(log)
    assert mask.sum() >= HoverWindow().min_samples
    share = float(np.mean(np.abs(log.disturbance_z_n[mask]))) / log.hover_thrust_n
    print(f'calibration: hover_throttle {U_BRIDGE} -> {fitted} (truth {U_TRUE}); FTDO hover '
          f'thrust estimate {100 * abs(before.disturbance_before):.2f} % -> {100 * share:.3f} % '
          'of the weight')
    assert share < 0.02, share
