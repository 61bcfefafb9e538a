"""The flight phases over DDS: the controller node with ``flight.enabled`` and ``fts-flight``.

The test plays the estimator: it publishes /fts/state/odom and /fts/state/swing (with the cable
status) of a vehicle at rest on the ground with its payload beside it, subscribes to /fts/cmd
(so the controller has a consumer) and drives the controller through the CLI. The phase logic
itself is covered without DDS (test_flight_phases.py); this proves the services, the phase
topic, the parameter, the Bool and the commands. The adapters' cable joints are checked against
rclpy's serialization here too (no graph needed for those).
"""

from __future__ import annotations

import math
import subprocess
import sys
import threading

import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from fts_aerial.core import vec3
from fts_aerial.core.estimator import swing_from_positions
from fts_aerial.core.plant import StateFloats
from msg_adapters import cdr, ros

from conftest import PARAMS
from live_helpers import ROOT, Probe, fresh_domain, live_env, wait_for

CLIMB_M_S = 0.2
VEHICLE = (0.0, 0.0, 0.1)
PAYLOAD = (0.3, 0.1, 0.0)


# the adapters (no graph) -------------------------------------------------------------------
def test_swing_with_cable_status_round_trips_and_old_readers_still_decode():
    payload = cdr.swing_cdr(7_000_000_123, (0.1, -0.2), (0.3, 0.4), (0.45, 0.02))
    msg = ros.swing_msg(7_000_000_123, (0.1, -0.2), (0.3, 0.4), (0.45, 0.02))
    assert deserialize_message(payload, JointState) == msg
    assert list(msg.name) == ['theta_x', 'theta_y', 'cable_length', 'payload_height']
    assert cdr.swing_cable_from_cdr(payload) == ros.swing_cable_from_msg(msg) == \
        (7_000_000_123, (0.1, -0.2), (0.3, 0.4), (0.45, 0.02))
    assert cdr.swing_from_cdr(payload) == ros.swing_from_msg(msg) == \
        (7_000_000_123, (0.1, -0.2), (0.3, 0.4))
    # through rclpy's serialization (another publisher), joints in another order
    msg.name = ['payload_height', 'theta_y', 'cable_length', 'theta_x']
    msg.position = [0.02, -0.2, 0.45, 0.1]
    msg.velocity = [0.0, 0.4, 0.0, 0.3]
    assert cdr.swing_cable_from_cdr(serialize_message(msg))[3] == (0.45, 0.02)
    # a two-joint swing (old bags, the plant's truth) has no cable status
    old = cdr.swing_cdr(5, (0.0, 0.1), (0.0, 0.0))
    assert cdr.swing_cable_from_cdr(old) == (5, (0.0, 0.1), (0.0, 0.0), None)
    assert len(old) == 96


# live --------------------------------------------------------------------------------------
class Ground:
    """The test's estimator: the vehicle at rest on the ground, the payload beside it."""

    def __init__(self, probe: Probe) -> None:
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import MultiDOFJointState
        from std_msgs.msg import Bool, String

        from fts_aerial.nodes.qos import topic_qos
        self.probe = probe
        node = probe.node
        self._odom = node.create_publisher(Odometry, '/fts/state/odom',
                                           topic_qos('/fts/state/odom'))
        self._swing = node.create_publisher(JointState, '/fts/state/swing',
                                            topic_qos('/fts/state/swing'))
        self.offboard = node.create_publisher(Bool, '/fts/vehicle/offboard_active',
                                              topic_qos('/fts/vehicle/offboard_active'))
        self._lock = threading.Lock()
        self.cmds: list[tuple[int, float, float]] = []  # (stamp, thrust N, virtual goal z)
        self.phases: list[str] = []
        node.create_subscription(MultiDOFJointState, '/fts/cmd', self._on_cmd,
                                 topic_qos('/fts/cmd'), raw=True)
        node.create_subscription(String, '/fts/flight/phase', self._on_phase,
                                 topic_qos('/fts/flight/phase'))
        self._swing_angles, self._length = swing_from_positions(VEHICLE, PAYLOAD)
        self.height_m = VEHICLE[2]  # the vehicle's z; it is lifted before the abort
        node.create_timer(0.01, self._publish)

    def _publish(self) -> None:
        stamp = self.probe.node.get_clock().now().nanoseconds
        state = StateFloats((VEHICLE[0], VEHICLE[1], self.height_m), vec3.ZERO, (0.0, 0.0),
                            (0.0, 0.0), vec3.IDENTITY, vec3.ZERO)
        self._swing.publish(cdr.swing_cdr(stamp, self._swing_angles, (0.0, 0.0),
                                          (self._length, PAYLOAD[2])))
        self._odom.publish(cdr.odom_cdr(stamp, state))

    def _on_cmd(self, data: bytes) -> None:
        cmd = cdr.cmd_floats_from_cdr(data)
        with self._lock:
            self.cmds.append((cmd.stamp_ns, cmd.thrust_n, cmd.virtual_goal_m[2]))

    def _on_phase(self, msg) -> None:
        with self._lock:
            self.phases.append(msg.data)

    def commands(self) -> list[tuple[int, float, float]]:
        with self._lock:
            return list(self.cmds)

    def phase(self) -> str | None:
        with self._lock:
            return self.phases[-1] if self.phases else None


def _flight(domain: int, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'fts_aerial.flight_cli', '--timeout', '30',
                           *args], cwd=ROOT, env=live_env(domain), capture_output=True,
                          text=True, timeout=120)


@pytest.mark.stall_tolerance(0.05, why="the test's states: the controller's stale-state timeout")
@pytest.mark.live
def test_flight_services_over_dds(tmp_path):
    from std_msgs.msg import Bool
    domain = fresh_domain()
    log = open(tmp_path / 'controller.log', 'wb')
    ctrl = subprocess.Popen(
        [sys.executable, '-m', 'fts_aerial.nodes.controller', '--ros-args',
         '--params-file', str(PARAMS / 'vehicle_hover.yaml'),
         '--params-file', str(PARAMS / 'gains_hover.yaml'),
         '--params-file', str(PARAMS / 'controller.yaml'),
         '-p', 'flight.enabled:=true', '-p', f'flight.climb_speed_m_s:={CLIMB_M_S}',
         '-p', 'flight.condition_timeout_s:=600.0'],
        cwd=ROOT, env=live_env(domain), stdout=log, stderr=subprocess.STDOUT)
    probe = Probe(domain, 'flight_test')
    try:
        ground = Ground(probe)
        wait_for(lambda: ground.phase() == 'idle', 60, 'the latched phase idle')
        wait_for(lambda: len(ground.commands()) > 10, 60, 'commands in idle')
        assert all(thrust == 0.0 for _, thrust, _ in ground.commands())  # thrust cut

        goto = _flight(domain, 'goto', '1', '0', '1')
        assert goto.returncode == 1, goto
        assert goto.stdout.strip() == 'goal refused: phase is idle (goals only in mission)'
        land = _flight(domain, 'land')
        assert land.returncode == 1, land
        assert land.stdout.strip() == \
            'land refused: phase is idle (land only in mission or takeoff)'

        # a bridge says the vehicle is not in offboard: refused; then armed and offboard
        ground.offboard.publish(Bool(data=False))
        wait_for(lambda: ground.offboard.get_subscription_count() > 0, 60, 'the Bool matched')
        refused = _flight(domain, 'takeoff')
        assert refused.returncode == 1, refused
        assert refused.stdout.strip() == 'takeoff refused: vehicle not armed and in offboard'
        ground.offboard.publish(Bool(data=True))
        low = _flight(domain, 'takeoff', '--height', '0.3')
        assert low.returncode == 1 and 'below' in low.stdout, low
        take = _flight(domain, 'takeoff', '--height', '1.2')
        assert take.returncode == 0, (take, (tmp_path / 'controller.log').read_text())
        assert take.stdout.strip() == 'takeoff to 1.2 m above the floor'
        wait_for(lambda: ground.phase() == 'takeoff', 30, 'the phase takeoff')

        # the setpoint (the command's virtual goal) climbs at the configured speed
        def climbed() -> bool:
            return any(z >= 0.28 for _, _, z in ground.commands())
        wait_for(climbed, 30, 'the setpoint to climb')
        ramp = [(s, z) for s, thrust, z in ground.commands() if thrust > 0.0 and
                0.12 <= z <= 0.28]
        assert len(ramp) >= 20, ramp
        (s0, z0), (s1, z1) = ramp[0], ramp[-1]
        speed = (z1 - z0) / ((s1 - s0) * 1e-9)
        assert speed == pytest.approx(CLIMB_M_S, rel=0.15), ramp
        steps = [b[1] - a[1] for a, b in zip(ramp, ramp[1:])]
        assert max(steps) < 0.05  # a ramp, not a jump

        status = _flight(domain, 'status')
        assert status.returncode == 0, status
        assert status.stdout.splitlines()[0].split() == ['phase', 'takeoff']

        # in the air (the state says so), abort descends instead of landing at once
        ground.height_m = 0.6
        seen = len(ground.commands())
        wait_for(lambda: len(ground.commands()) > seen + 20, 30, 'commands on the new state')
        abort = _flight(domain, 'abort')
        assert abort.returncode == 0 and abort.stdout.strip() == 'aborting', abort
        wait_for(lambda: ground.phase() == 'abort', 30, 'the phase abort')
        again = _flight(domain, 'takeoff')
        assert again.returncode == 1, again
        assert again.stdout.strip() == 'takeoff refused: phase is abort'
        assert math.isfinite(ground.commands()[-1][2])
    finally:
        probe.close()
        ctrl.terminate()
        try:
            ctrl.wait(timeout=30)
        except subprocess.TimeoutExpired:
            ctrl.kill()
            ctrl.wait()
        log.close()


def test_fts_flight_bad_usage_exits_2():
    bad = subprocess.run([sys.executable, '-m', 'fts_aerial.flight_cli', 'goto', '1', 'x', '2'],
                         cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "'x' is not a number" in bad.stderr
