"""The pre-flight check: each row's verdict without DDS, then live graphs with failures injected.

Unit tests build samples and /diagnostics reports by hand and hold every row to its threshold
and its fix text. Live tests (``live``; ROS domains 84, 86 and 87, one per graph) run the graph as
``fts-bringup`` starts it and ``fts-preflight`` as a user would: a good run is go (exit 0), and
each failure injected by a real process gives no-go on its row, with its fix, exit 1. The bad
mocap frames come from this file run as a script (``python test_preflight.py mocap ...``): a
mocap stand-in that also subscribes to /fts/cmd, as a vehicle would.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from live_helpers import loaded_host_preflight, run_preflight, wait_for

from fts_aerial.core.params import ParamsError
from fts_aerial.core.preflight import (LinkSettings, NodeReport, PoseSample, PreflightParams,
                                       ThrustInputs, Verdict, controller_row, estimator_row,
                                       frame_rows, link_rows, noise_row, overall,
                                       preflight_params_from_mapping, report_json, stream_rows,
                                       table, thrust_row)

ROOT = Path(__file__).resolve().parents[1]
MS = 1_000_000
P = PreflightParams(mocap_rate_hz=100.0, cable_length_m=1.0)


def _stream(n=300, rate=100.0, latency_ms=2.0, t0=10**12, quad=(0.0, 0.0, 1.5),
            quat=(1.0, 0.0, 0.0, 0.0), stamp=None):
    period = int(round(1e9 / rate))
    out = []
    for i in range(n):
        s = t0 + i * period if stamp is None else stamp(i, t0 + i * period)
        out.append(PoseSample(t0 + i * period + int(latency_ms * MS), s, quad, quat))
    return out


def _payload_of(quad, offset=(0.0, 0.0, -1.0)):
    return [PoseSample(q.receive_ns, q.stamp_ns,
                       tuple(a + b for a, b in zip(q.position_m, offset)), (1.0, 0.0, 0.0, 0.0))
            for q in quad]


def _row(rows, check):
    return next(r for r in rows if r.check == check)


# mocap streams -----------------------------------------------------------------------------
def test_a_good_stream_is_go_on_rate_latency_and_stamps():
    rows = stream_rows('quad pose', '/mocap/quad/pose', _stream(), 3.0, P)
    assert [r.verdict for r in rows] == [Verdict.GO] * 3
    assert '100.0 Hz' in rows[0].seen and 'p95 2.0 ms' in rows[1].seen


def test_an_absent_stream_is_no_go_with_what_to_start():
    rows = stream_rows('quad pose', '/mocap/quad/pose', [], 3.0, P)
    assert rows[0].verdict is Verdict.NO_GO and 'start the mocap driver' in rows[0].fix
    assert rows[1].verdict is rows[2].verdict is Verdict.NOT_CHECKED


def test_a_stream_at_the_wrong_rate_is_no_go_naming_both_rates():
    rows = stream_rows('quad pose', '/mocap/quad/pose', _stream(n=150, rate=50.0), 3.0, P)
    assert rows[0].verdict is Verdict.NO_GO
    assert 'at 50 Hz' in rows[0].fix and 'expect 100 Hz' in rows[0].fix
    # within the tolerance (+-10 %): go
    assert stream_rows('q', 't', _stream(rate=95.0), 3.0, P)[0].verdict is Verdict.GO


def test_a_stream_with_gaps_is_no_go():
    samples = _stream()
    samples = samples[:100] + samples[160:]  # 0.6 s without frames
    row = stream_rows('quad pose', '/mocap/quad/pose', samples, 3.0, P)[0]
    assert row.verdict is Verdict.NO_GO and 'drops out' in row.fix


def test_old_stamps_fail_the_latency_row_and_future_ones_name_the_clocks():
    old = stream_rows('q', '/mocap/quad/pose', _stream(latency_ms=200.0), 3.0, P)[1]
    assert old.verdict is Verdict.NO_GO and 'synchronise the clocks' in old.fix
    future = stream_rows('q', '/mocap/quad/pose', _stream(latency_ms=-20.0), 3.0, P)[1]
    assert future.verdict is Verdict.NO_GO and 'in the future' in future.fix


def test_repeated_stamps_fail_the_stamps_row():
    repeated = _stream(stamp=lambda i, s: s - (i % 2) * 10 * MS)
    row = stream_rows('q', '/mocap/quad/pose', repeated, 3.0, P)[2]
    assert row.verdict is Verdict.NO_GO and row.seen.startswith('150 of 299')
    assert 'repeats or reorders its stamps' in row.fix


# frames ------------------------------------------------------------------------------------
def test_frames_of_a_hanging_payload_are_go():
    quad = _stream()
    rows = frame_rows(quad, _payload_of(quad), P)
    assert [r.verdict for r in rows] == [Verdict.GO] * 3 and 'hanging' in rows[2].seen
    # swinging by 30 degrees at the cable length is still the cable length
    s, c = math.sin(math.radians(30)), math.cos(math.radians(30))
    assert frame_rows(quad, _payload_of(quad, (s, 0.0, -c)), P)[2].verdict is Verdict.GO


def test_a_non_unit_quaternion_is_no_go():
    quad = _stream(quat=(1.1, 0.0, 0.0, 0.0))
    row = _row(frame_rows(quad, _payload_of(quad), P), 'quaternion')
    assert row.verdict is Verdict.NO_GO and '1.1000' in row.seen and 'unit quaternion' in row.fix
    nan = _stream(quat=(math.nan, 0.0, 0.0, 0.0))
    assert _row(frame_rows(nan, _payload_of(nan), P), 'quaternion').verdict is Verdict.NO_GO


def test_a_vehicle_below_the_floor_is_no_go():
    quad = _stream(quad=(0.0, 0.0, -0.3))
    row = _row(frame_rows(quad, _payload_of(quad), P), 'vehicle height')
    assert row.verdict is Verdict.NO_GO and '0.30 m below the floor' in row.fix


def test_a_payload_at_the_wrong_distance_or_above_the_vehicle_is_no_go():
    quad = _stream()
    short = _row(frame_rows(quad, _payload_of(quad, (0.0, 0.0, -0.7)), P), 'payload')
    assert short.verdict is Verdict.NO_GO and 'it is 0.700 m' in short.fix
    assert 'vehicle.cable_length_m' in short.fix
    within = _row(frame_rows(quad, _payload_of(quad, (0.0, 0.0, -0.96)), P), 'payload')
    assert within.verdict is Verdict.GO  # 4 cm: within the 5 cm tolerance
    above = _row(frame_rows(quad, _payload_of(quad, (0.0, 0.0, 1.0)), P), 'payload')
    assert above.verdict is Verdict.NO_GO and 'swapped' in above.fix
    none = _row(frame_rows(quad, [], P), 'payload')
    assert none.verdict is Verdict.NO_GO


def test_a_payload_resting_on_the_floor_within_the_cable_is_go_and_beyond_it_no_go():
    landed = _stream(quad=(0.0, 0.0, 0.1))
    resting = _row(frame_rows(landed, _payload_of(landed, (0.4, 0.0, -0.08)), P), 'payload')
    assert resting.verdict is Verdict.GO and 'resting on the floor' in resting.seen
    far = _row(frame_rows(landed, _payload_of(landed, (1.5, 0.0, -0.08)), P), 'payload')
    assert far.verdict is Verdict.NO_GO and 'farther than the cable' in far.fix


# nodes -------------------------------------------------------------------------------------
def _report(level, message, **values):
    return NodeReport(0, level, message, {k: str(v) for k, v in values.items()})


def test_estimator_row():
    assert estimator_row([], 3.0).verdict is Verdict.NO_GO
    assert 'start the estimator' in estimator_row([], 3.0).fix
    ok = _report(0, 'ok', state_rate_hz=100.0, rejected_non_unit_quaternion=0)
    assert estimator_row([ok, ok], 3.0).verdict is Verdict.GO
    stale = _report(2, 'quad pose stale: no state published', state_rate_hz=0.0)
    assert estimator_row([stale], 3.0).verdict is Verdict.NO_GO
    rejecting = _report(0, 'ok', state_rate_hz=100.0, rejected_non_unit_quaternion=250)
    row = estimator_row([ok, rejecting], 3.0)
    assert row.verdict is Verdict.NO_GO and '250 non unit quaternion' in row.seen
    slack = _report(1, 'slack cable', state_rate_hz=100.0)
    assert estimator_row([slack], 3.0).verdict is Verdict.WARN


def test_the_rows_of_a_fusing_estimator():
    """Its IMU stream, its late frames, and noise against what it assumes."""
    def fusing(imu_hz, too_old, gated=0):
        return _report(0, 'ok', state_rate_hz=100.0, estimator_kind='fusing',
                       imu_rate_hz=imu_hz, dropped_too_old=too_old, gated_position=gated,
                       fusion_position_std_m=5e-4)
    row = estimator_row([fusing(100.0, 0), fusing(100.0, 0, 2)], 3.0)
    assert row.verdict is Verdict.GO
    assert 'IMU 100 Hz, 0 frames too old, 2 position fixes gated' in row.seen
    late = estimator_row([fusing(100.0, 0), fusing(100.0, 7)], 3.0)
    assert late.verdict is Verdict.WARN and 'history_s' in late.fix
    blind = estimator_row([fusing(0.0, 0), fusing(0.0, 0)], 3.0)
    assert blind.verdict is Verdict.WARN and '/fts/imu' in blind.fix
    sure = _report(0, 'ok', state_rate_hz=100.0, estimator_kind='fusing', imu_rate_hz=100.0,
                   position_std_max_m=0.0012)
    assert estimator_row([sure, sure], 3.0).verdict is Verdict.GO
    unsure = _report(0, 'ok', state_rate_hz=100.0, estimator_kind='fusing', imu_rate_hz=100.0,
                     position_std_max_m=0.02)
    row = estimator_row([unsure, unsure], 3.0)
    assert row.verdict is Verdict.WARN and 'position std 20.0 mm' in row.seen, row
    quiet = _stream()
    assert noise_row(quiet, [fusing(100.0, 0)]).verdict is Verdict.GO
    rng = np.random.default_rng(3)
    noisy = [s._replace(position_m=tuple(np.add(s.position_m, rng.normal(0.0, 3e-3, 3))))
             for s in quiet]
    row = noise_row(noisy, [fusing(100.0, 0)])
    assert row.verdict is Verdict.WARN and 'position_std_m' in row.fix, row


def test_noise_row_warns_where_plain_differences_meet_real_noise():
    plain = [_report(0, 'ok', position_alpha=1.0, position_beta=1.0)]
    quiet = _stream()
    row = noise_row(quiet, plain)
    assert row.verdict is Verdict.GO and row.seen == \
        'position noise 0.000 mm, plain differences (alpha = beta = 1)'
    rng = np.random.default_rng(2)
    noisy = [s._replace(position_m=tuple(np.add(s.position_m, rng.normal(0.0, 5e-4, 3))))
             for s in quiet]
    row = noise_row(noisy, plain)
    assert row.verdict is Verdict.WARN and 'estimator_lab.yaml' in row.fix, row
    measured = float(row.seen.split()[2])
    assert measured == pytest.approx(0.5, rel=0.15)  # [mm], from 300 frames
    lab = [_report(0, 'ok', position_alpha=0.3, position_beta=0.05)]
    row = noise_row(noisy, lab)
    assert row.verdict is Verdict.GO and 'smoothing tracker (alpha 0.3, beta 0.05)' in row.seen
    assert noise_row(noisy, []).verdict is Verdict.NOT_CHECKED
    assert noise_row(quiet[:3], plain).verdict is Verdict.NOT_CHECKED


def test_controller_row():
    assert controller_row([], 3.0).verdict is Verdict.NO_GO
    good = _report(0, 'flying to the goal', controller_type='proposed', failsafe_commands=0)
    assert controller_row([good, good], 3.0).verdict is Verdict.GO
    failsafe = _report(2, 'state stale: level attitude, descending', failsafe_commands=40)
    row = controller_row([good, failsafe], 3.0)
    assert row.verdict is Verdict.NO_GO and 'failsafe' in row.fix
    # a stall on a loaded host: a few failsafe commands, the controller flying again
    stalled = _report(0, 'flying to the goal', controller_type='proposed', failsafe_commands=3)
    assert controller_row([good, stalled], 3.0).verdict is Verdict.NO_GO  # the lab's 0
    row = controller_row([good, stalled], 3.0, max_failsafe_commands=5)
    assert row.verdict is Verdict.WARN and '3 failsafe commands' in row.seen
    assert controller_row([good, failsafe], 3.0, max_failsafe_commands=50).verdict is \
        Verdict.NO_GO  # still in its failsafe
    waiting = _report(1, 'waiting for state')
    assert controller_row([waiting], 3.0).verdict is Verdict.WARN
    nan = _report(0, 'holding', non_finite_outputs=3)
    assert controller_row([_report(0, 'h', non_finite_outputs=0), nan], 3.0).verdict is \
        Verdict.NO_GO


# the MAVLink link --------------------------------------------------------------------------
LINK = LinkSettings('udpout:127.0.0.1:14580', target_system=1, target_component=1)


def _bridge(**over):
    values = dict(heartbeats=5, last_heartbeat_s=0.3, vehicle_component_id=1,
                  heard_heartbeats='1/1', mode='POSCTL', armed=False, target_system=1,
                  target_component=1, battery_voltage_v=None, battery_remaining_pct=None)
    values.update(over)
    return [_report(0, 'link up', **values)]


def test_a_link_with_the_vehicle_heard_is_go():
    rows = link_rows(_bridge(), LINK, 3.0, P)
    assert [r.check for r in rows] == ['MAVLink link', 'MAVLink ids', 'vehicle state',
                                       'battery']
    assert [r.verdict for r in rows] == [Verdict.GO, Verdict.GO, Verdict.GO, Verdict.NOT_CHECKED]
    assert 'disarmed, mode POSCTL' in rows[2].seen


def test_no_heartbeat_is_no_go_on_the_link():
    rows = link_rows(_bridge(heartbeats=0, last_heartbeat_s=None, heard_heartbeats=''), LINK,
                     3.0, P)
    assert rows[0].verdict is Verdict.NO_GO and 'check the bridge\'s url' in rows[0].fix
    assert all(r.verdict is Verdict.NOT_CHECKED for r in rows[1:])
    gone = link_rows(_bridge(last_heartbeat_s=7.5, heard_heartbeats=''), LINK, 3.0, P)[0]
    assert gone.verdict is Verdict.NO_GO and '7.5 s ago' in gone.seen
    missing = link_rows([], LINK, 3.0, P)[0]
    assert missing.verdict is Verdict.NO_GO and 'start the mavlink_bridge' in missing.fix


def test_a_wrong_system_or_component_id_is_no_go_on_the_ids():
    rows = link_rows(_bridge(heartbeats=0, last_heartbeat_s=None, heard_heartbeats='2/1'),
                     LINK, 3.0, P)
    assert rows[0].verdict is Verdict.GO
    assert rows[1].verdict is Verdict.NO_GO and 'target_system' in rows[1].fix
    assert '2/1 is heard' in rows[1].fix
    comp = link_rows(_bridge(vehicle_component_id=7), LINK, 3.0, P)[1]
    assert comp.verdict is Verdict.NO_GO and 'target_component to 7' in comp.fix
    other = link_rows(_bridge(target_system=3), LINK, 3.0, P)[1]
    assert other.verdict is Verdict.NO_GO and 'restart the bridge' in other.fix


def test_vehicle_state_and_battery():
    armed = link_rows(_bridge(armed=True, mode='OFFBOARD'), LINK, 3.0, P)[2]
    assert armed.verdict is Verdict.WARN and 'armed, mode OFFBOARD' in armed.seen
    low = link_rows(_bridge(battery_voltage_v=14.2, battery_remaining_pct=20.0), LINK, 3.0, P)
    assert low[3].verdict is Verdict.NO_GO and 'charge' in low[3].fix
    full = link_rows(_bridge(battery_voltage_v=16.4, battery_remaining_pct=95.0), LINK, 3.0, P)
    assert full[3].verdict is Verdict.GO and '16.40 V, 95 %' in full[3].seen
    field = LinkSettings(LINK.url, 1, 1, battery_required=True)
    assert link_rows(_bridge(), field, 3.0, P)[3].verdict is Verdict.WARN


# the thrust model --------------------------------------------------------------------------
def _thrust(**over):
    values = dict(kind='hover', hover_throttle=0.5, default_hover_throttle=0.5, weight_n=16.07,
                  max_thrust_n=48.04)
    values.update(over)
    return ThrustInputs(**values)


def test_a_plausible_thrust_model_is_go():
    assert thrust_row(_thrust()).verdict is Verdict.GO
    assert thrust_row(_thrust(kind='quadratic')).verdict is Verdict.GO


@pytest.mark.parametrize('hover', [0.0, 1.0, 1.3, -0.2, math.nan])
def test_a_hover_throttle_outside_0_1_is_no_go(hover):
    row = thrust_row(_thrust(hover_throttle=hover))
    assert row.verdict is Verdict.NO_GO and 'must be in (0, 1)' in row.fix


def test_a_hover_throttle_below_weight_over_f_max_is_no_go():
    # (M + m) g / f_max = 0.335: at 0.2 full throttle would be 80 N, the rotors give 48 N
    row = thrust_row(_thrust(hover_throttle=0.2))
    assert row.verdict is Verdict.NO_GO and '(M+m)g/f_max = 0.33' in row.seen
    assert 'MPC_THR_HOVER' in row.fix and '80 N' in row.fix


def test_f_max_and_the_clamp_must_lift_the_vehicle():
    assert thrust_row(_thrust(max_thrust_n=15.0)).verdict is Verdict.NO_GO
    row = thrust_row(_thrust(thrust_clamp_n=12.0))
    assert row.verdict is Verdict.NO_GO and 'thrust_max_n' in row.fix


def test_thrust_model_cross_checks():
    running = thrust_row(_thrust(running=('hover', 0.45)))
    assert running.verdict is Verdict.NO_GO and 'restart the bridge' in running.fix
    emulator = thrust_row(_thrust(emulator=('hover', 0.6)))
    assert emulator.verdict is Verdict.WARN and 'calibration' in emulator.fix
    default = thrust_row(_thrust(hover_throttle=None, warn_missing=True))
    assert default.verdict is Verdict.WARN and '(default)' in default.seen
    assert thrust_row(_thrust(hover_throttle=0.85)).verdict is Verdict.WARN


# the table and the parameters --------------------------------------------------------------
def test_table_and_json():
    rows = [thrust_row(_thrust()), thrust_row(_thrust(hover_throttle=0.2)),
            thrust_row(_thrust(emulator=('hover', 0.6)))]
    text = table(rows, 'title')
    lines = text.splitlines()
    assert lines[0] == 'title' and lines[-1] == \
        'pre-flight: NO-GO (thrust model), warnings: thrust model'
    assert any(line.strip().startswith('fix: at hover_throttle 0.2') for line in lines)
    assert overall(rows) is Verdict.NO_GO and overall(rows[::2]) is Verdict.GO
    record = json.loads(report_json(rows, profile='sitl'))
    assert record['verdict'] == 'no-go' and record['rows'][1]['verdict'] == 'no-go'


def test_preflight_params_are_strict():
    p = preflight_params_from_mapping({'rate_tolerance': 0.2}, 'f.yaml', mocap_rate_hz=120.0,
                                      cable_length_m=0.98, quaternion_tolerance=1e-3)
    assert (p.mocap_rate_hz, p.rate_tolerance, p.cable_length_m) == (120.0, 0.2, 0.98)
    with pytest.raises(ParamsError, match='preflight.rate_tolerence: unknown key'):
        preflight_params_from_mapping({'rate_tolerence': 0.2}, 'f.yaml', mocap_rate_hz=100.0,
                                      cable_length_m=1.0, quaternion_tolerance=1e-3)
    with pytest.raises(ParamsError, match='preflight.mocap_rate_hz: missing'):
        preflight_params_from_mapping({}, 'f.yaml', mocap_rate_hz=None, cable_length_m=1.0,
                                      quaternion_tolerance=1e-3)


def _cli(*args, env=None, timeout=120.0):
    return subprocess.run([sys.executable, '-m', 'fts_aerial.preflight', *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout, env=env)


def test_cli_bad_parameters_exit_2_with_one_line(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/fts/preflight:\n  ros__parameters:\n    preflight:\n'
                   '      max_latency: 0.1\n')
    proc = _cli('--profile', 'sim', '--domain-id', '84', '--params-file', str(bad))
    assert proc.returncode == 2
    assert proc.stderr.strip().count('\n') == 0 and 'preflight.max_latency' in proc.stderr
    assert _cli('--profile', 'sim', '--domain-id', '84', '--duration', '0').returncode == 2


# live ------------------------------------------------------------------------------------------
def _env(domain):
    env = dict(os.environ)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(domain),
               PYTHONUNBUFFERED='1')
    return env


def _free_udp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(('127.0.0.1', 0))
        return sock.getsockname()[1]


class Procs:
    """Child processes of one live test, stopped (SIGINT, then kill) at its end."""

    def __init__(self, domain, tmp):
        self.env, self.tmp, self.procs = _env(domain), Path(tmp), {}

    def start(self, name, cmd):
        log = open(self.tmp / f'{name}.log', 'wb')
        self.procs[name] = (subprocess.Popen(cmd, cwd=ROOT, env=self.env, stdout=log,
                                             stderr=subprocess.STDOUT), log)
        return self.procs[name][0]

    def log(self, name):
        return (self.tmp / f'{name}.log').read_text(errors='replace')

    def stop(self, name, timeout=30.0):
        proc, log = self.procs.pop(name)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        log.close()
        return proc.returncode

    def stop_all(self):
        for name in list(self.procs)[::-1]:
            self.stop(name)


def _loaded_host_params(tmp):
    """The loaded-host thresholds of live_helpers (latency, the plant's stalls)."""
    return loaded_host_preflight(Path(tmp))


def _check(procs, *args, discovery=60.0, duration=2.0):
    """fts-preflight on the test's domain: (exit code, its rows by check, the table)."""
    return run_preflight(procs.env, _loaded_host_params(procs.tmp), *args, discovery=discovery,
                         duration=duration)


def _go_or_loaded_host_warning(row):
    """The controller row of a check with the loaded-host thresholds: go, or warn for a few
    failsafe commands after a stall (what those thresholds allow), nothing else."""
    return row['verdict'] == 'go' or (row['verdict'] == 'warn' and 'failsafe commands' in
                                      row['seen'] and 'a loaded ground station' in row['fix'])


def _no_go_only(rows, *checks):
    bad = sorted(c for c, r in rows.items() if r['verdict'] == 'no-go')
    assert set(checks) <= set(bad), bad
    return bad


@pytest.mark.stall_tolerance(0.4, why='the loaded-host check allows gaps of 40 frame periods')
@pytest.mark.live
def test_live_sim_graph_go_then_each_mocap_and_node_failure(tmp_path):
    """The sim graph of fts-bringup (plant, estimator, controller): go; then, one at a time, the
    mocap stream absent, at the wrong rate, with repeated stamps, a non-unit quaternion, the
    payload at the wrong distance, and the controller absent."""
    from fts_aerial.graph import plan_nodes
    from fts_aerial.core.scenario import load_scenario
    domain = 84
    procs = Procs(domain, tmp_path)
    scenario = load_scenario('hover_blade_damage')
    specs = {s.name: s for s in plan_nodes('sim', scenario, 'proposed', None, [], None, {})}
    # as in the field profile: the controller takes over at the first state (no goal needed)
    specs['controller'].overrides['goal_wait_s'] = '0.0'
    # the nodes here run on the wall clock (plan_nodes' default), the stand-ins too
    sim = ('--profile', 'sim', '--domain-id', str(domain), '--clock', 'wall', '--json')
    try:
        for name in ('plant', 'estimator', 'controller'):
            procs.start(name, specs[name].command())
        code, rows, text = _check(procs, *sim)
        assert code == 0, text
        assert all(r['verdict'] == 'go' for c, r in rows.items() if c != 'controller'), text
        # the controller: go, or the warning the loaded-host thresholds define (failsafe
        # commands after a stall, within max_failsafe_commands, the controller flying again)
        assert _go_or_loaded_host_warning(rows['controller']), text

        # the mocap driver gone: the streams, then the estimator and the controller fail
        procs.stop('plant')
        code, rows, text = _check(procs, *sim, discovery=3.0, duration=1.5)
        assert code == 1, text
        _no_go_only(rows, 'quad pose rate', 'payload pose rate', 'estimator', 'controller')
        assert 'start the mocap driver' in rows['quad pose rate']['fix']
        assert 'no state reaches the controller' in rows['estimator']['fix']

        l_m = scenario.vehicle.cable_length_m

        def names_the_streams_rate(fix):
            # the rate it names is measured on this host's receive times: within the check's
            # own tolerance of the 50 Hz the stream is sent at (a loaded host moves it by 1 Hz)
            m = re.search(r'/mocap/quad/pose at ([0-9.]+) Hz', fix)
            return m is not None and abs(float(m.group(1)) - 50.0) <= 0.1 * 50.0

        faults = [
            (['--rate', '50'], 'quad pose rate', names_the_streams_rate),
            (['--repeat-stamps'], 'quad pose stamps', 'repeats or reorders its stamps'),
            (['--quaternion-scale', '1.2'], 'quaternion', 'not a unit quaternion'),
            (['--payload-distance', str(0.6 * l_m)], 'payload', 'vehicle.cable_length_m'),
        ]
        for extra, check, fix in faults:
            procs.start('mocap', [sys.executable, __file__, 'mocap', '--cable', str(l_m),
                                  *extra])
            code, rows, text = _check(procs, *sim)
            procs.stop('mocap')
            assert code == 1, (extra, text)
            said = rows[check]['fix']
            assert rows[check]['verdict'] == 'no-go' and \
                (fix(said) if callable(fix) else fix in said), (extra, text)
            # the other mocap rows stay go: one failure at a time
            others = [c for c in ('quad pose rate', 'quad pose latency', 'vehicle height')
                      if c != check]
            assert all(rows[c]['verdict'] == 'go' for c in others), (extra, text)

        # good frames, but no controller
        procs.stop('controller')
        procs.start('mocap', [sys.executable, __file__, 'mocap', '--cable', str(l_m)])
        code, rows, text = _check(procs, *sim, discovery=5.0)
        assert code == 1, text
        assert _no_go_only(rows, 'controller') == ['controller'], text
        assert 'start the controller' in rows['controller']['fix']
    finally:
        procs.stop_all()


def _bringup(procs, name, *args, params=()):
    return procs.start(name, [sys.executable, '-m', 'fts_aerial.bringup', '--profile', 'sitl',
                              '--domain-id', procs.env['ROS_DOMAIN_ID'], '--quiet',
                              '--preflight-duration', '2', *args, '--params',
                              str(_loaded_host_params(procs.tmp)), *map(str, params)])


def _wait_text(procs, name, text, timeout=120.0):
    proc = procs.procs[name][0]
    wait_for(lambda: text in procs.log(name) or proc.poll() is not None, timeout,
             f'{text!r} in the log of {name}', 0.1)
    assert text in procs.log(name), procs.log(name)


# fts-bringup --profile sitl going and arming, and fts-preflight on that flying graph (go, armed:
# a warning; no-go on the thrust model with a bad hover throttle): in test_mavlink_live.py's
# sitl flight, which flies that graph anyway


@pytest.mark.stall_tolerance(0.4, why='the loaded-host check allows gaps of 40 frame periods')
@pytest.mark.live
@pytest.mark.parametrize('domain, case', [(86, 'no heartbeat'), (87, 'wrong system id')])
def test_live_sitl_bringup_no_go_does_not_arm(tmp_path, domain, case):
    """A bridge pointed at a dead port (no HEARTBEAT), or a vehicle with another system id:
    the check is no-go on that row, bringup arms nothing and exits 1."""
    procs = Procs(domain, tmp_path)
    if case == 'no heartbeat':
        args, params, check, fix = (['--mavlink-url', f'udpout:127.0.0.1:{_free_udp_port()}'],
                                    [], 'MAVLink link', "check the bridge's url")
    else:
        sysid = tmp_path / 'sysid.yaml'
        sysid.write_text('/fts/plant:\n  ros__parameters:\n    mavlink:\n      system_id: 2\n')
        args, params, check, fix = [], [sysid], 'MAVLink ids', 'target_system'
    try:
        proc = _bringup(procs, 'bringup', '--duration', '5', *args, params=params)
        code = proc.wait(timeout=240)
        out = procs.log('bringup')
        assert code == 1, out
        line = next(ln for ln in out.splitlines() if ln.strip().startswith(check))
        assert 'NO-GO' in line, out
        assert fix in out and 'pre-flight check no-go: not arming' in out, out
        assert '/fts/mavlink/arm' not in out, out
    finally:
        procs.stop_all()


# the bad-mocap stand-in (run as a script) ----------------------------------------------------
def _mocap_main(argv):
    """Publish mocap frames (quad hanging its payload, or one thing wrong) until Ctrl-C."""
    import argparse

    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import ExternalShutdownException
    from sensor_msgs.msg import MultiDOFJointState

    from fts_aerial.nodes.qos import topic_qos
    from msg_adapters.ros import ns_to_time
    p = argparse.ArgumentParser()
    p.add_argument('--rate', type=float, default=100.0)
    p.add_argument('--cable', type=float, required=True)
    p.add_argument('--payload-distance', type=float)
    p.add_argument('--quaternion-scale', type=float, default=1.0)
    p.add_argument('--repeat-stamps', action='store_true')
    args = p.parse_args(argv)
    rclpy.init()
    node = rclpy.create_node('mocap_standin')
    quad_pub = node.create_publisher(PoseStamped, '/mocap/quad/pose',
                                     topic_qos('/mocap/quad/pose'))
    payload_pub = node.create_publisher(PoseStamped, '/mocap/payload/pose',
                                        topic_qos('/mocap/payload/pose'))
    # takes the commands as a vehicle would (the controller controls only with a consumer)
    node.create_subscription(MultiDOFJointState, '/fts/cmd', lambda _m: None,
                             topic_qos('/fts/cmd'))
    distance = args.cable if args.payload_distance is None else args.payload_distance
    count = [0]
    last = [0]

    def frame():
        stamp = node.get_clock().now().nanoseconds
        if args.repeat_stamps and count[0] % 2:
            stamp = last[0]  # every other frame repeats the stamp before it
        last[0] = stamp
        count[0] += 1
        for pub, z, quat in ((quad_pub, 1.5, args.quaternion_scale),
                             (payload_pub, 1.5 - distance, 1.0)):
            msg = PoseStamped()
            msg.header.stamp = ns_to_time(stamp)
            msg.header.frame_id = 'world'
            msg.pose.position.z = z
            msg.pose.orientation.w = quat
            pub.publish(msg)
    node.create_timer(1.0 / args.rate, frame)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    if sys.argv[1:2] == ['mocap']:
        sys.exit(_mocap_main(sys.argv[2:]))
    sys.exit(f'usage: {sys.argv[0]} mocap [options]')
