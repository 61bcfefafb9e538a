"""The MAVLink bridge and the plant's MAVLink mode over real UDP sockets on 127.0.0.1."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time

os.environ.setdefault('MAVLINK20', '1')

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from fts_aerial.core.controllers import ControlOutput  # noqa: E402
from fts_aerial.core.so3 import rot_to_quat, rot_x, rot_z  # noqa: E402
from fts_aerial.nodes.qos import topic_qos  # noqa: E402
from msg_adapters import ros  # noqa: E402
from msg_adapters.mavlink import ThrustModel, rotation_enu_to_ned  # noqa: E402

from conftest import PARAMS  # noqa: E402
from live_helpers import (CONTROL_PATH_STALL, ROOT, Bringup, DiagnosticsWatch, Probe,  # noqa: E402
                          fresh_domain, live_env, loaded_host_preflight, run_preflight,
                          wait_for)

pytestmark = pytest.mark.live
F450_HOVER_N = (1.46 + 0.18) * 9.8


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


class UdpListener:
    """A plain UDP socket and pymavlink's parser: independent of the bridge's code path."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(('127.0.0.1', port))
        self.sock.settimeout(0.05)
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        self.got: list[tuple[float, object]] = []
        self.raw: list[bytes] = []
        self.peer = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, self.peer = self.sock.recvfrom(4096)
            except socket.timeout:
                continue
            now = time.monotonic()
            self.raw.append(data)
            for msg in self.parser.parse_buffer(data) or []:
                self.got.append((now, msg))

    def of(self, kind: str) -> list[tuple[float, object]]:
        return [(t, m) for t, m in self.got if m.get_type() == kind]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1)
        self.sock.close()


def _bridge(domain: int, port: int, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, '-m', 'fts_aerial.nodes.mavlink_bridge', '--ros-args', '--params-file',
         str(PARAMS / 'vehicle_f450.yaml'), '-p', f'url:=udpout:127.0.0.1:{port}', *extra],
        cwd=ROOT, env=live_env(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def _stream(probe: Probe, seconds: float, out: ControlOutput, rate: float = 100.0,
            stop: threading.Event | None = None) -> list[float]:
    """/fts/cmd at ``rate`` for ``seconds`` (or until ``stop``) once the bridge subscribed;
    the send times."""
    from sensor_msgs.msg import MultiDOFJointState
    pub = probe.node.create_publisher(MultiDOFJointState, '/fts/cmd', topic_qos('/fts/cmd'))
    wait_for(lambda: pub.get_subscription_count() > 0, 60, 'the bridge to subscribe /fts/cmd')
    sent = []
    t0 = time.monotonic()
    k = 0
    while time.monotonic() - t0 < seconds and not (stop is not None and stop.is_set()):
        due = t0 + k / rate
        while time.monotonic() < due:
            time.sleep(0.0002)  # the stream's pacing
        pub.publish(ros.cmd_msg(time.time_ns(), out))
        sent.append(time.monotonic())
        k += 1
    return sent


def _command(thrust: float, rotation: np.ndarray) -> ControlOutput:
    return ControlOutput(thrust, np.zeros(3), rotation, np.array([0.1, -0.2, 0.05]), np.zeros(3),
                         np.zeros(3), np.zeros(3), np.zeros(3))


def _run_bridge(params: list[str], seconds: float, out: ControlOutput, linger: float
                ) -> tuple[UdpListener, list[float]]:
    """Bridge to a UDP listener, /fts/cmd streamed for ``seconds``, then ``linger`` s more."""
    port, domain = _free_port(), fresh_domain()
    listener = UdpListener(port)
    bridge = _bridge(domain, port, *params)
    probe = Probe(domain)
    try:
        sent = _stream(probe, seconds, out)
        time.sleep(linger)  # watching what the bridge does after the stream
    finally:
        probe.close()
        bridge.send_signal(signal.SIGINT)
        bridge.wait(timeout=20)
        listener.close()
    return listener, sent


@pytest.mark.stall_tolerance(0.1, why='95 % of the 100 Hz stream over 2 s')
def test_setpoints_on_the_wire_and_stale_stop():
    rd = rot_z(0.4) @ rot_x(0.1)
    listener, sent = _run_bridge(['-p', 'setpoint:=attitude_rates_thrust', '-p',
                                  'hover_throttle:=0.6'], 3.0, _command(15.0, rd), 0.5)
    targets = listener.of('SET_ATTITUDE_TARGET')
    assert targets, 'no setpoints on the wire'
    # one setpoint per command: 100 per second over the stream once the bridge heard it (the
    # 2 s window's edges may cut a burst of a delayed stream)
    t_first = targets[0][0]
    t_mid = [t for t, _ in targets if t_first + 0.25 <= t < t_first + 2.25]
    assert len(t_mid) >= 2 * 95, len(t_mid)
    model = ThrustModel('hover', F450_HOVER_N, 0.6)
    expected_q = rot_to_quat(rotation_enu_to_ned(rd))
    boot = []
    for _, m in targets:
        assert m.get_srcSystem() == 1 and m.get_srcComponent() == 191
        assert (m.target_system, m.target_component, m.type_mask) == (1, 1, 0)
        q = np.array(m.q)
        assert abs(np.linalg.norm(q) - 1.0) < 1e-6
        np.testing.assert_allclose(q, expected_q, atol=1e-6)
        assert m.thrust == pytest.approx(model.normalise(15.0), abs=1e-6)
        np.testing.assert_allclose([m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate],
                                   [0.1, 0.2, -0.05], atol=1e-6)  # FLU -> FRD
        boot.append(m.time_boot_ms)
    assert boot == sorted(boot)
    # time_boot_ms runs with the bridge's clock: as much time between the first and the last
    # setpoint as the listener measured (both on this machine's clock)
    assert (boot[-1] - boot[0]) * 1e-3 == pytest.approx(targets[-1][0] - t_first, abs=0.25)
    assert listener.of('HEARTBEAT')
    hb = listener.of('HEARTBEAT')[0][1]
    assert hb.type == 18  # onboard controller
    # the stream stops with the commands: the last setpoint is the last command's, and nothing
    # more comes in the 0.5 s of listening after it (stale_behaviour stop)
    assert targets[-1][0] - sent[-1] < 0.3, f'{(targets[-1][0] - sent[-1]) * 1e3:.0f} ms'
    assert len(targets) <= len(sent), 'setpoints the stream did not ask for'


@pytest.mark.stall_tolerance(0.5, why='the failsafe ends within 0.5 s of its 0.5 s')
def test_hover_failsafe_streams_for_a_bounded_time():
    """Stale /fts/cmd (50 ms) with stale_behaviour hover: a level hover setpoint for
    hover_failsafe_s (0.5 s), then nothing (listened to for 2 s after the last command)."""
    listener, sent = _run_bridge(['-p', 'stale_behaviour:=hover', '-p', 'hover_failsafe_s:=0.5'],
                                 1.5, _command(15.0, rot_x(0.3)), 2.0)
    after = [(t, m) for t, m in listener.of('SET_ATTITUDE_TARGET') if t > sent[-1] + 0.06]
    assert after, 'no failsafe setpoints'
    # it streams its 0.5 s (from 50 ms after the last command) and then stops: the bound is
    # the failsafe's time plus what a loaded machine adds
    assert 0.5 < after[-1][0] - sent[-1] < 0.5 + 0.5, after[-1][0] - sent[-1]
    model = ThrustModel('hover', F450_HOVER_N, 0.5)
    for _, m in after:
        assert m.thrust == pytest.approx(model.normalise(F450_HOVER_N), abs=1e-6)
        r = rotation_enu_to_ned(np.eye(3))  # level: roll = pitch = 0 in NED too
        q = np.array(m.q)
        assert abs(2 * (q[0] * q[1] + q[2] * q[3])) < 1e-6 and abs(q[0] * q[2] - q[3] * q[1]) \
            < 1e-6, (q, r)


def _plant(domain: int, port: int, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, '-m', 'fts_aerial.nodes.plant', '--ros-args', '--params-file',
         str(PARAMS / 'vehicle_f450.yaml'), '--params-file',
         str(PARAMS / 'flight_blade_damage.yaml'), '-p', 'input:=mavlink', '-p',
         f'mavlink.url:=udpin:127.0.0.1:{port}', *extra], cwd=ROOT, env=live_env(domain),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def _stopped_output(proc: subprocess.Popen) -> str:
    """Exit code and the last lines of a stopped child's output, for a failure message."""
    out = proc.stdout.read().decode(errors='replace') if proc.stdout else ''
    return f'exit {proc.returncode}; last output:\n' + '\n'.join(out.splitlines()[-20:])


def test_signing_rejects_unsigned_wrong_and_replayed_setpoints(tmp_path):
    from pymavlink import mavutil
    key = bytes(range(32))
    key_file = tmp_path / 'key.bin'
    key_file.write_bytes(key)
    port, domain = _free_port(), fresh_domain()
    plant = _plant(domain, port, '-p', f'mavlink.signing_key_file:={key_file}')
    probe = Probe(domain)
    counts: dict = {}
    try:
        watch = DiagnosticsWatch(probe)
        # its first report: the plant is up, its link open
        try:
            watch.wait_report('/fts/plant', timeout=60)
        except AssertionError:
            plant.send_signal(signal.SIGINT)
            plant.wait(timeout=20)
            raise AssertionError(f'no diagnostics from the plant; {_stopped_output(plant)}')
        good = mavutil.mavlink_connection(f'udpout:127.0.0.1:{port}', source_system=1,
                                          source_component=191)
        good.setup_signing(key, sign_outgoing=True)
        bad = mavutil.mavlink_connection(f'udpout:127.0.0.1:{port}', source_system=1,
                                         source_component=192)
        bad.setup_signing(bytes(32), sign_outgoing=True)
        unsigned = mavutil.mavlink_connection(f'udpout:127.0.0.1:{port}', source_system=1,
                                              source_component=193)
        for i in range(20):
            good.mav.set_attitude_target_send(i, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5)
            bad.mav.set_attitude_target_send(i, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5)
            unsigned.mav.set_attitude_target_send(i, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5)
            time.sleep(0.01)
        # replay: the last signed datagram again, byte for byte
        msg = good.mav.set_attitude_target_encode(99, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5)
        frame = msg.pack(good.mav)
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for _ in range(2):
            raw.sendto(frame, ('127.0.0.1', port))
            time.sleep(0.02)
        raw.close()
        # until every datagram is counted, then a report made after that
        try:
            watch.wait('/fts/plant', 'bad_signatures', lambda n: n >= 21, 60, 'the counts')
        except AssertionError:
            pass  # the counts below say which are missing
        counts = watch.wait_report('/fts/plant')
    finally:
        probe.close()
        plant.send_signal(signal.SIGINT)
        plant.wait(timeout=20)
    assert int(counts['setpoints_accepted']) == 21, counts  # 20 signed + the first copy
    assert int(counts['rejected_unsigned']) >= 20, counts
    assert int(counts['bad_signatures']) >= 21, counts  # 20 wrong keys + the replay


def _log_time(line: str) -> float:
    m = re.search(r'\[(\d+\.\d+)\]', line)
    return float(m.group(1))


def test_sitl_flight_in_lockstep_end_to_end(tmp_path):
    """fts-bringup --profile sitl on the simulated clock: the pre-flight check is go, bringup
    arms and switches to OFFBOARD, the flight through the emulated PX4 over MAVLink ends after
    its 10 s within 3 cm of the goal with swing < 12 deg. Every IMU report the bridge publishes
    is the emulated PX4's ATTITUDE_QUATERNION (stamps shared with /fts/vehicle/attitude) and
    sits on the plant's frame grid (TIMESYNC in simulated time: exactly, to the microsecond
    MAVLink carries), and carries HIGHRES_IMU's accelerometer."""
    domain = fresh_domain()
    loaded = loaded_host_preflight(tmp_path)
    run = Bringup(['--profile', 'sitl', '--scenario', 'flight_blade_damage', '--duration', '10',
                   '--params', str(loaded)], domain, tmp_path / 'sitl')
    assert run.wait(timeout=240) == 0, run.output()
    out = run.output()
    assert 'pre-flight: GO' in out and 'MAVLink ids' in out, out
    assert '/fts/mavlink/offboard: offboard on: vehicle answered accepted' in out, out
    assert 'flight over: its 10 s are flown' in out, out
    from fts_aerial.analysis.series import series_from_bag
    s = series_from_bag(tmp_path / 'sitl' / 'run.mcap')
    assert np.linalg.norm(s.position_m[-1] - np.array([1.0, 1.2, 1.8])) < 0.03
    assert np.degrees(np.abs(s.swing_rad).max()) < 12.0
    from fts_aerial.bag.reader import BagReader
    from fts_aerial.core.so3 import quat_to_rot
    with BagReader(tmp_path / 'sitl' / 'run.mcap') as bag:
        att = [(m.log_time_ns, *ros.attitude_from_msg(m.message)) for m in bag.messages(
            ['/fts/vehicle/attitude'])]
        imu_msgs = [m.message for m in bag.messages(['/fts/imu'])]
        frames = [ros.time_to_ns(m.message.header.stamp) for m in bag.messages(
            ['/mocap/quad/pose'])]
        diags = [{kv.key: kv.value for kv in st.values} for m in bag.messages(['/diagnostics'])
                 for st in m.message.status if 'mavlink_bridge' in st.name]
        truth = [ros.time_to_ns(m.message.header.stamp) for m in bag.messages(
            ['/sim/truth/odom'])]
    imu = [ros.time_to_ns(m.header.stamp) for m in imu_msgs]
    assert len(att) > 1000
    # /fts/imu has one publisher, the bridge (an emulated PX4, like a real one, is not on
    # DDS): its samples are the ATTITUDE_QUATERNIONs, in order, every one in the bag
    att_stamps = {stamp for _, stamp, _ in att}
    assert set(imu) == att_stamps and len(imu) == len(att) > 1000
    assert all(b > a for a, b in zip(imu, imu[1:]))
    # hovering at the goal: thrust axis up in ENU (z component of R e3 near +1)
    assert quat_to_rot(att[len(att) // 2][2])[2, 2] > 0.95
    # stamped when the bridge heard the vehicle, on the clock the recorder reads: not after
    # the recorder received it, and not long before (not the vehicle's boot time)
    age_s = np.array([(received - stamp) * 1e-9 for received, stamp, _ in att])
    assert np.all((age_s >= 0.0) & (age_s < 0.02)), (age_s.min(), age_s.max())
    # at their capture: the autopilot's time_usec on this clock through TIMESYNC
    assert diags[-1]['clock_offset_source'] == 'timesync', diags[-1]
    assert diags[-1]['imu_source'] == 'highres_imu', diags[-1]
    # in flight (the plant's truth from take-off on; before it, on the ground, the bridge's
    # TIMESYNC has not settled yet)
    grid = np.array(sorted(frames))
    flying = np.array([t for t in imu if truth[0] <= t <= grid[-1]])
    k = np.clip(np.searchsorted(grid, flying), 1, len(grid) - 1)
    nearest = np.minimum(np.abs(grid[k] - flying), np.abs(grid[k - 1] - flying))
    assert len(flying) > 900 and nearest.max() < 1_000, np.percentile(nearest, [50, 100])
    force = np.array([[m.linear_acceleration.x, m.linear_acceleration.y,
                       m.linear_acceleration.z] for m in imu_msgs[len(imu_msgs) // 2:]])
    assert all(m.linear_acceleration_covariance[0] != -1.0 for m in imu_msgs[-100:])
    assert 8.0 < np.median(force[:, 2]) < 12.0  # hovering: about g, up in FLU


@CONTROL_PATH_STALL
def test_sitl_failsafes_in_real_time(tmp_path):
    """fts-bringup --profile sitl --clock wall (a vehicle's own time): fts-preflight on the
    flying graph is go (armed: a warning), and with a hover throttle the rotors cannot give
    no-go on the thrust model; then with the controller killed the bridge stops its stream
    once /fts/cmd is stale, before PX4's own 1 s offboard-loss failsafe (bringup then stops the
    rest: the plant's own failsafe is tested on its own below)."""
    domain = fresh_domain()
    loaded = loaded_host_preflight(tmp_path)
    run = Bringup(['--profile', 'sitl', '--scenario', 'flight_blade_damage', '--duration', '0',
                   '--clock', 'wall', '--params', str(loaded)], domain, tmp_path / 'sitl')
    run.wait_up()
    probe = Probe(domain)
    try:
        watch = DiagnosticsWatch(probe)
        wait_for(lambda: '/fts/mavlink/offboard: offboard on: vehicle answered accepted'
                 in run.output() or run.proc.poll() is not None, 60, 'OFFBOARD', 0.1)
        assert run.proc.poll() is None, run.output()
        assert 'pre-flight: GO' in run.output() and 'MAVLink ids' in run.output(), run.output()
        sitl = ('--profile', 'sitl', '--scenario', 'flight_blade_damage', '--domain-id',
                str(domain), '--clock', 'wall', '--json')
        code, rows, text = run_preflight(live_env(domain), loaded, *sitl)
        assert code == 0, text
        assert rows['vehicle state']['verdict'] == 'warn' and 'armed' in \
            rows['vehicle state']['seen'], text
        bad = tmp_path / 'hover.yaml'
        bad.write_text('/fts/mavlink_bridge:\n  ros__parameters:\n    hover_throttle: 0.1\n')
        code, rows, text = run_preflight(live_env(domain), loaded, *sitl, '--params-file',
                                         str(bad))
        assert code == 1, text
        assert rows['thrust model']['verdict'] == 'no-go', text
        assert 'MPC_THR_HOVER' in rows['thrust model']['fix']
        # a few seconds of the plant's time in OFFBOARD (its time is the wall's here)
        t_on = watch.wait('/fts/plant', 'sim_time_s', lambda t: True, 60, 'the plant')
        watch.wait('/fts/plant', 'sim_time_s', lambda t: t >= t_on + 5.0, 120, 'the flight')
        kill_time = time.time()
        os.kill(run.pid_of('controller'), signal.SIGKILL)
    finally:
        probe.close()
    code = run.wait(timeout=60)
    assert code == 1 and 'node controller exited with code -9' in run.output()
    logs = {p.stem: p.read_text() for p in (tmp_path / 'sitl' / 'logs').glob('*.log')}
    stale = [line for line in logs['mavlink_bridge'].splitlines()
             if '/fts/cmd stale' in line and _log_time(line) > kill_time - 0.05]
    assert stale, logs['mavlink_bridge']
    # stale after 50 ms without a command; the bound is PX4's, with what a loaded machine adds
    assert _log_time(stale[0]) - kill_time < 1.0, _log_time(stale[0]) - kill_time
    # flying before the kill: the bag's last 3 s include the failsafe descent, so look at the
    # state just before it
    from fts_aerial.analysis.series import series_from_bag
    s = series_from_bag(tmp_path / 'sitl' / 'run.mcap')
    t_kill = (kill_time * 1e9 - s.start_ns) * 1e-9
    k = int(np.searchsorted(s.t_s, t_kill)) - 5
    assert s.position_m[k][2] > 1.0 and np.degrees(np.abs(s.swing_rad[:k]).max()) < 12.0


#: PX4's onboard-link rates (mavlink_main.cpp, MAVLINK_MODE_ONBOARD) and the frame rate [Hz]
GCS_RATES_HZ = {'ATTITUDE': 100.0, 'ATTITUDE_QUATERNION': 100.0, 'LOCAL_POSITION_NED': 30.0,
                'VFR_HUD': 10.0, 'SYS_STATUS': 5.0, 'EXTENDED_SYS_STATE': 5.0}
WATCH_S = 4.0


@pytest.mark.stall_tolerance(0.8, why='the stream rates are counted over 4 s within +-20 %')
def test_the_emulated_px4_streams_as_px4_and_fails_safe_without_setpoints():
    """A ground station on pymavlink's own parser and quaternion: the emulated PX4 is heard as
    a PX4 quadrotor streaming ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED, VFR_HUD,
    SYS_STATUS, EXTENDED_SYS_STATE and BATTERY_STATUS at PX4's rates, with one attitude in both
    forms, the vehicle's position in NED and its landed state; it refuses OFFBOARD without a
    stream, accepts it with one (in the air), and after 1 s without setpoints reports AUTO.LAND
    (landing) in its HEARTBEAT and EXTENDED_SYS_STATE."""
    from pymavlink import mavutil
    from pymavlink.quaternion import Quaternion
    port, domain = _free_port(), fresh_domain()
    plant = _plant(domain, port)
    try:
        gcs = mavutil.mavlink_connection(f'udpout:127.0.0.1:{port}', source_system=1,
                                         source_component=191)
        landed = []  # EXTENDED_SYS_STATE's landed states, as they come

        def recv(kind, timeout):
            end = time.monotonic() + timeout
            while True:
                m = gcs.recv_match(blocking=True, timeout=max(0.0, end - time.monotonic()))
                if m is None:
                    return None
                if m.get_type() == 'EXTENDED_SYS_STATE':
                    landed.append(m.landed_state)
                if m.get_type() == kind:
                    return m

        def heartbeat(timeout):
            m = recv('HEARTBEAT', timeout)
            return None if m is None else ((m.custom_mode >> 16) & 0xFF, m.base_mode & 128)

        def ack(command, *params):
            gcs.mav.command_long_send(1, 1, command, 0, *params, *([0.0] * (7 - len(params))))
            end = time.monotonic() + 10
            while time.monotonic() < end:
                m = recv('COMMAND_ACK', 0.1)
                if m is not None and m.command == command:
                    return m.result
            return None
        # the plant is up once it answers our heartbeat with its own (it sends to who spoke)
        wait_for(lambda: gcs.mav.heartbeat_send(6, 8, 0, 0, 4) or heartbeat(0.5), 60,
                 "the plant's first HEARTBEAT", 0.0)
        first = recv('HEARTBEAT', 5.0)
        assert (first.type, first.autopilot) == (mavutil.mavlink.MAV_TYPE_QUADROTOR,
                                                 mavutil.mavlink.MAV_AUTOPILOT_PX4)

        # what a ground station gets while the vehicle waits, disarmed
        got: list[tuple[float, object]] = []
        end = time.monotonic() + WATCH_S
        while time.monotonic() < end:
            m = gcs.recv_match(blocking=True, timeout=0.05)
            if m is not None:
                got.append((time.monotonic(), m))
        by = {}
        for t, m in got:
            by.setdefault(m.get_type(), []).append((t, m))
        for kind, rate in GCS_RATES_HZ.items():
            n = len(by.get(kind, []))
            assert abs(n / WATCH_S - rate) <= 0.2 * rate, (kind, n, sorted(by))
        assert 1 <= len(by.get('BATTERY_STATUS', [])) <= 3  # 0.5 Hz
        # one attitude, two forms: pymavlink's own quaternion -> Euler equals ATTITUDE
        quats = {m.time_boot_ms: m for _, m in by['ATTITUDE_QUATERNION']}
        pairs = [(quats[m.time_boot_ms], m) for _, m in by['ATTITUDE']
                 if m.time_boot_ms in quats]
        assert len(pairs) > 0.9 * len(by['ATTITUDE'])
        for q, e in pairs:
            euler = Quaternion([q.q1, q.q2, q.q3, q.q4]).euler
            assert np.allclose(euler, [e.roll, e.pitch, e.yaw], atol=1e-5), (q, e)
            assert (q.rollspeed, q.pitchspeed, q.yawspeed) == \
                (e.rollspeed, e.pitchspeed, e.yawspeed)
        # at rest at the scenario's (0, 0, 1.5) m ENU, nose east: NED (0, 0, -1.5), heading 90
        pos = by['LOCAL_POSITION_NED'][-1][1]
        assert np.allclose([pos.x, pos.y, pos.z, pos.vx, pos.vy, pos.vz],
                           [0.0, 0.0, -1.5, 0.0, 0.0, 0.0], atol=1e-6), pos
        hud = by['VFR_HUD'][-1][1]
        assert (hud.heading, hud.throttle) == (90, 0) and hud.alt == pytest.approx(1.5)
        status = by['SYS_STATUS'][-1][1]
        assert status.voltage_battery == 16000 and status.battery_remaining == 85
        prearm = mavutil.mavlink.MAV_SYS_STATUS_PREARM_CHECK
        assert status.onboard_control_sensors_health & prearm
        assert status.onboard_control_sensors_present == status.onboard_control_sensors_health
        battery = by['BATTERY_STATUS'][-1][1]
        assert list(battery.voltages[:4]) == [4000] * 4 and battery.battery_remaining == 85
        assert {m.landed_state for _, m in by['EXTENDED_SYS_STATE']} == \
            {mavutil.mavlink.MAV_LANDED_STATE_ON_GROUND}  # disarmed

        assert ack(176, 1.0, 6.0) == 1  # OFFBOARD refused: no stream yet
        for i in range(100):  # 1 s of stream at 100 Hz, reading as a ground station does (its
            # socket would overflow with the 260 datagrams a second, and drop the next ACK)
            gcs.mav.set_attitude_target_send(i, 1, 1, 7, [0.7071, 0, 0, 0.7071], 0, 0, 0, 0.5)
            recv('NONE', 0.01)
        assert ack(400, 1.0) == 0
        assert ack(176, 1.0, 6.0) == 0
        before = []
        landed.clear()
        end = time.monotonic() + 30
        while len(before) < 2 and time.monotonic() < end:  # streaming: two heartbeats
            gcs.mav.set_attitude_target_send(0, 1, 1, 7, [0.7071, 0, 0, 0.7071], 0, 0, 0, 0.5)
            if (hb := heartbeat(0.01)) is not None:
                before.append(hb)
        in_air = list(landed)
        stopped = time.monotonic()
        modes = []  # after the stream: until two heartbeats have said AUTO.LAND
        end = stopped + 30
        while sum(main == 4 for _, main, _ in modes) < 2 and time.monotonic() < end:
            if (hb := heartbeat(0.2)) is not None:
                modes.append((time.monotonic() - stopped, *hb))
        landing = list(landed)
    finally:
        plant.send_signal(signal.SIGINT)
        out = plant.communicate(timeout=20)[0].decode()
    assert len(before) == 2 and all(main == 6 and armed for main, armed in before), before
    assert in_air and in_air[-1] == mavutil.mavlink.MAV_LANDED_STATE_IN_AIR, in_air
    # OFFBOARD until 1 s without setpoints, AUTO.LAND from then on (never back)
    first_land = next((i for i, (_, main, _) in enumerate(modes) if main == 4), None)
    assert first_land is not None, (modes, out)
    assert modes[first_land][0] > 1.0 - 0.05, modes
    assert all(main == 6 for _, main, _ in modes[:first_land]), modes
    assert all(main == 4 for _, main, _ in modes[first_land:]), modes
    # descending: LANDING, and once the vehicle is on the floor (every world has one) ON_GROUND
    lands, ground = mavutil.mavlink.MAV_LANDED_STATE_LANDING, \
        mavutil.mavlink.MAV_LANDED_STATE_ON_GROUND
    assert lands in landing and set(landing[landing.index(lands):]) <= {lands, ground}, landing
    assert 'failsafe, holding level and descending' in out


@pytest.mark.stall_tolerance(0.25, why='no gap of 0.25 s in the stream')
@pytest.mark.parametrize('ack_after_s', [0.3, None])
def test_setpoints_keep_flowing_while_a_service_waits_for_its_ack(ack_after_s):
    """An arm call waits for COMMAND_ACK (0.3 s late, or never: the 0.5 s timeout) while the
    setpoint stream goes on (no gap that a wait for the ACK would make, nor one PX4's 2 Hz
    minimum would notice), and the reply says what happened."""
    from std_srvs.srv import SetBool
    port, domain = _free_port(), fresh_domain()
    listener = UdpListener(port)
    vehicle = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    acked = threading.Event()

    def answer() -> None:  # the vehicle: a late COMMAND_ACK to the first COMMAND_LONG
        while not acked.is_set():
            longs = listener.of('COMMAND_LONG')
            if longs and listener.peer is not None:
                time.sleep(ack_after_s)
                ack = vehicle.command_ack_encode(longs[0][1].command, 0)  # MAV_RESULT_ACCEPTED
                listener.sock.sendto(ack.pack(vehicle), listener.peer)
                acked.set()
            time.sleep(0.005)

    if ack_after_s is not None:
        threading.Thread(target=answer, daemon=True).start()
    bridge = _bridge(domain, port)
    probe = Probe(domain)
    reply: list = []
    stop = threading.Event()
    try:
        streamer = threading.Thread(target=_stream, args=(probe, 120.0, _command(15.0, np.eye(3))),
                                    kwargs={'stop': stop})
        streamer.start()
        client = probe.node.create_client(SetBool, '/fts/mavlink/arm')
        assert client.wait_for_service(timeout_sec=60.0)

        def streamed() -> float:
            targets = listener.of('SET_ATTITUDE_TARGET')
            return targets[-1][0] - targets[0][0] if targets else 0.0
        wait_for(lambda: streamed() > 1.2, 60, 'the 1 s of stream PX4 wants first')
        t_call = time.monotonic()
        future = client.call_async(SetBool.Request(data=True))
        wait_for(future.done, 30, 'the reply', 0.01)
        t_reply = time.monotonic()
        reply.append(future.result())
        stop.set()
        streamer.join()
    finally:
        stop.set()
        probe.close()
        bridge.send_signal(signal.SIGINT)
        bridge.wait(timeout=20)
        listener.close()
    assert reply[0] is not None
    if ack_after_s is None:
        assert not reply[0].success and 'no COMMAND_ACK' in reply[0].message
        assert t_reply - t_call > 0.45  # it waited its timeout
    else:
        assert reply[0].success and 'accepted' in reply[0].message, reply[0].message
        assert t_reply - t_call > ack_after_s - 0.05  # it waited for the ACK
    during = [t for t, _ in listener.of('SET_ATTITUDE_TARGET') if t_call - 0.1 <= t <= t_reply]
    gaps = np.diff(during)
    # a stream that paused for the ACK would show a gap of the wait (0.3-0.5 s)
    assert len(during) > 20 and gaps.max() < 0.25, f'largest gap {gaps.max() * 1e3:.1f} ms'
