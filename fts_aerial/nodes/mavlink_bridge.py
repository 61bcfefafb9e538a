"""``mavlink_bridge`` node: /fts/cmd -> SET_ATTITUDE_TARGET to a PX4 flight controller.

Connection (parameter ``url``, as pymavlink spells it; see ``msg_adapters.mavlink_link``):
``udpin:HOST:PORT`` (we listen and answer whoever we heard: the default
``udpin:127.0.0.1:14540`` is where PX4 SITL's onboard link sends, and nothing goes out before
its first datagram), ``udpout:HOST:PORT`` (we send first: the plant's MAVLink mode, or PX4 SITL's
onboard link at 14580), ``tcp:HOST:PORT``, or a serial device ``/dev/ttyACM0`` at ``baud``.
Our ids (``system_id``, ``component_id`` = 191, an onboard computer) and the target's
(``target_system``, ``target_component``); only messages from ``target_system`` are read.

Out, per /fts/cmd: one SET_ATTITUDE_TARGET with the quaternion in NED/FRD written (w, x, y, z),
body rates FRD, normalised thrust from the thrust model (``thrust_model``: hover | quadratic),
``type_mask`` from ``setpoint`` (attitude_thrust, rates_thrust, attitude_rates_thrust) and
``time_boot_ms`` since the link opened. Every field is finite and in range (tilt, rate and
thrust clamps); a command that cannot be made so is dropped and counted. HEARTBEAT at 1 Hz as an
onboard controller.

In: HEARTBEAT (armed, mode; /fts/vehicle/offboard_active on every change and at 1 Hz),
ATTITUDE_QUATERNION (-> /fts/imu and /fts/vehicle/attitude, ENU/FLU), COMMAND_ACK, STATUSTEXT
(-> the ROS log). /diagnostics carries the link's health.

Threads: the link's receive thread reads the vehicle and publishes what it reports; everything
else (/fts/cmd, timers, services) runs on one executor thread (rclpy's multi-threaded executor
delayed /fts/cmd by more than the stale timeout here), and the link's lock orders the sends of
the two.

Services (std_srvs/SetBool): /fts/mavlink/arm and /fts/mavlink/offboard, refused until the
setpoint stream has run for ``stream_before_mode_s`` (1 s, as PX4 requires); the reply says what
the vehicle acknowledged, or that no COMMAND_ACK came within ``ack_timeout_s`` (0.5 s). The
services are coroutines that give the executor back between two of its wake-ups while they wait
for the COMMAND_ACK, so the setpoint stream goes on meanwhile.

Stale /fts/cmd (none for ``stale_timeout_s``, 50 ms; looked at every 10 ms after that): with
``stale_behaviour: stop`` (default) the stream stops, so PX4's offboard-loss failsafe takes
over; with ``hover`` it streams a level attitude (the last reported yaw) at the hover thrust
every 10 ms for at most ``hover_failsafe_s``, then stops.

Signing (optional): ``signing_key_file`` holds the 32-byte key (raw, or 64 hex digits); outgoing
messages are signed. Incoming ones that fail the check (unsigned, wrongly signed, replayed) are
counted in /diagnostics, and taken anyway unless ``accept_unsigned: false``.

The constructor declares and checks the parameters and opens nothing; :meth:`open` reads the
key file, opens the link and starts its receive thread (``main`` does both, and a bad URL or
key file stops the node at start-up with exit code 2).
"""

from __future__ import annotations

import math
import threading
import time
from enum import Enum
from typing import Any, Sequence

from geometry_msgs.msg import QuaternionStamped
from rclpy.node import Node
from sensor_msgs.msg import Imu, MultiDOFJointState
from std_msgs.msg import Bool
from std_srvs.srv import SetBool

from fts_aerial.core.params import ParamsError
from fts_aerial.core.so3 import rot_to_quat, yaw_of
from fts_aerial.nodes.common import (Deadline, Diagnostics, RateMeter, WindowStats, declare,
                                     now_ns, run, topic_qos, vehicle_parameters)
from fts_aerial.nodes.trace import StageTrace
from msg_adapters import mavlink as mav_adapter
from msg_adapters import cdr, ros
from msg_adapters.mavlink_link import MavlinkLink

__all__ = ['MavlinkBridgeNode', 'StaleBehaviour', 'main']

MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_DO_SET_MODE = 176
MAV_RESULT = {0: 'accepted', 1: 'temporarily rejected', 2: 'denied', 3: 'unsupported',
              4: 'failed', 5: 'in progress', 6: 'cancelled'}
PX4_MAIN_MODE_POSCTL = 3
#: how often a stale /fts/cmd is looked at again (and the hover failsafe streams) [s]
STALE_CHECK_S = 0.01


class StaleBehaviour(str, Enum):
    """What the bridge does once /fts/cmd is stale (the ``stale_behaviour`` parameter)."""

    STOP = 'stop'  #: stop streaming; PX4's offboard-loss failsafe takes over
    HOVER = 'hover'  #: stream a level hover setpoint for at most hover_failsafe_s

    def __str__(self) -> str:
        return self.value


def _choice(enum: type[Any], value: str, source: str, key: str) -> Any:
    try:
        return enum(value)
    except ValueError:
        names = ', '.join(str(member.value) for member in enum)
        raise ParamsError(source, key, f'must be one of {names}, got {value!r}') from None


class _NextWakeUp:
    """Awaitable: back to the executor until its next wake-up (a /fts/cmd, else 10 ms).

    rclpy runs a pending coroutine task again on every wake-up of its executor.
    """

    def __await__(self) -> Any:
        yield


class MavlinkBridgeNode(Node):
    """ROS 2 <-> PX4 over MAVLink."""

    def __init__(self) -> None:
        super().__init__('mavlink_bridge', namespace='/fts')
        source = f'node {self.get_fully_qualified_name()} parameters'
        self.vehicle = vehicle_parameters(self)
        url = declare(self, 'url', 'udpin:127.0.0.1:14540', 'MAVLink connection URL')
        baud = declare(self, 'baud', 921600, 'serial baud rate', minimum=1200, maximum=4000000)
        self.sysid = declare(self, 'system_id', 1, 'our MAVLink system id', minimum=1,
                             maximum=255)
        self.compid = declare(self, 'component_id', 191, 'our component id (onboard computer)',
                              minimum=1, maximum=255)
        self.target_sys = declare(self, 'target_system', 1, 'flight controller system id',
                                  minimum=1, maximum=255)
        self.target_comp = declare(self, 'target_component', 1,
                                   'flight controller component id', minimum=0, maximum=255)
        setpoint = _choice(mav_adapter.SetpointKind, declare(
            self, 'setpoint', 'attitude_thrust',
            f'type_mask: one of {", ".join(map(str, mav_adapter.SetpointKind))}'),
            source, 'setpoint')
        self.type_mask = setpoint.type_mask
        kind = declare(self, 'thrust_model', 'hover', 'hover (linear through the hover point) or '
                       'quadratic')
        hover_throttle = declare(self, 'hover_throttle', 0.5,
                                 'normalised thrust that holds (M+m) g', minimum=0.05,
                                 maximum=0.95)
        max_thrust = 4.0 * self.vehicle.thrust_coeff * self.vehicle.motor_speed_max_rad_s ** 2
        try:
            self.model = mav_adapter.ThrustModel(kind, self.vehicle.hover_thrust_n,
                                                 hover_throttle, max_thrust)
        except ValueError as exc:
            raise ParamsError(source, 'thrust_model', str(exc)) from exc
        self.tilt_max = math.radians(declare(self, 'tilt_max_deg', 35.0, 'tilt clamp [deg]',
                                             minimum=1.0, maximum=80.0))
        self.rate_max = declare(self, 'rate_max_rad_s', 4.0, 'body-rate clamp [rad/s]',
                                minimum=0.1, maximum=20.0)
        self.thrust_max = declare(self, 'thrust_max_n', 0.9 * max_thrust, 'thrust clamp [N]',
                                  minimum=0.0, maximum=1e4)
        self.stale_timeout_s = declare(self, 'stale_timeout_s', 0.05,
                                       '/fts/cmd older than this is stale [s]',
                                       minimum=0.005, maximum=5.0)
        self.stale_behaviour = _choice(StaleBehaviour, declare(
            self, 'stale_behaviour', 'stop', 'stop or hover'), source, 'stale_behaviour')
        self.hover_failsafe_s = declare(self, 'hover_failsafe_s', 2.0,
                                        'longest level hover stream after a stale command [s]',
                                        minimum=0.0, maximum=30.0)
        self.stream_before_mode_s = declare(self, 'stream_before_mode_s', 1.0,
                                            'setpoints must stream this long before arm and '
                                            'offboard [s]', minimum=0.0, maximum=10.0)
        self.ack_timeout_s = declare(self, 'ack_timeout_s', 0.5,
                                     'wait this long for COMMAND_ACK (the setpoint stream '
                                     'goes on meanwhile) [s]', minimum=0.05, maximum=5.0)
        key_file = declare(self, 'signing_key_file', '', '32-byte signing key (empty: off)')
        self.accept_unsigned = declare(self, 'accept_unsigned', True,
                                       'with signing on, still take incoming messages that '
                                       'fail the signature check')
        self.link = MavlinkLink(url, system_id=self.sysid, component_id=self.compid,
                                on_message=self._on_message, on_error=self._on_link_error,
                                baud=baud, signing_key_file=key_file or None,
                                accept_unsigned=self.accept_unsigned, source=source)
        self.signing = self.link.signing
        self._stream_start: float | None = None
        self._last_cmd_rx: float | None = None
        self._stale_since: float | None = None
        self.sent = RateMeter()
        self.dropped = 0
        self.heard = RateMeter()
        self._last_heard: float | None = None
        self.armed = False
        self.custom_mode = 0
        self._acks: dict[int, tuple[threading.Event, list[int]]] = {}
        self._yaw = 0.0
        self._latency_ms = WindowStats()
        self.trace = StageTrace('mavlink_bridge')
        self._imu_pub = self.create_publisher(Imu, '/fts/imu', topic_qos('/fts/imu'))
        self._att_pub = self.create_publisher(QuaternionStamped, '/fts/vehicle/attitude',
                                              topic_qos('/fts/vehicle/attitude'))
        self._status_pub = self.create_publisher(Bool, '/fts/vehicle/offboard_active',
                                                 topic_qos('/fts/vehicle/offboard_active'))
        self.create_subscription(MultiDOFJointState, '/fts/cmd', self._on_cmd,
                                 topic_qos('/fts/cmd'), raw=True)
        # restarted by every command; once /fts/cmd is stale, every 10 ms
        self._watchdog = Deadline(self, self.stale_timeout_s, STALE_CHECK_S, self._on_stale)
        self.create_timer(1.0, self._heartbeat)
        self.create_service(SetBool, '/fts/mavlink/arm', self._on_arm)
        self.create_service(SetBool, '/fts/mavlink/offboard', self._on_offboard)
        Diagnostics(self, self._diagnostics)
        self._summary = (f'MAVLink {url} as {self.sysid}/{self.compid} -> '
                         f'{self.target_sys}/{self.target_comp}, setpoint {setpoint}, '
                         f'thrust model {self.model.kind}, '
                         f'signing {"on" if self.signing else "off"}')

    def open(self) -> MavlinkBridgeNode:
        """Read the signing key, open the link, start receiving; returns the node."""
        self.link.open()
        self.get_logger().info(self._summary)
        return self

    def close(self) -> None:
        """Stop the receive thread and close the link."""
        self.link.close()

    # out ------------------------------------------------------------------------------------
    def _send_target(self, target: mav_adapter.AttitudeTarget, stamp_ns: int) -> None:
        self.link.send(lambda m: m.set_attitude_target_send(
            self.link.time_boot_ms(), self.target_sys, self.target_comp, target.type_mask,
            list(target.q_wxyz), *target.body_rates_frd, target.thrust))
        self.trace.mark('setpoint_sent', stamp_ns)
        self.sent.tick()

    def _on_cmd(self, data: bytes) -> None:
        try:
            cmd = cdr.cmd_floats_from_cdr(data)
        except ros.AdapterError:
            self.dropped += 1
            return
        self.trace.mark('cmd_rx', cmd.stamp_ns)
        target = mav_adapter.encode_attitude_target_floats(
            cmd.quaternion_wxyz, cmd.angular_velocity_desired, cmd.thrust_n, self.model,
            type_mask=self.type_mask, tilt_max_rad=self.tilt_max, max_rate_rad_s=self.rate_max,
            max_thrust_n=self.thrust_max)
        if target is None:
            self.dropped += 1
            return
        now = time.monotonic()
        if self._last_cmd_rx is None or now - self._last_cmd_rx > self.stale_timeout_s:
            self._stream_start = now
        self._last_cmd_rx = now
        self._stale_since = None
        self._send_target(target, cmd.stamp_ns)
        self._watchdog.restart()
        self._latency_ms.add((now_ns(self) - cmd.stamp_ns) * 1e-6)

    def _on_stale(self) -> None:
        now = time.monotonic()
        if self._last_cmd_rx is None or now - self._last_cmd_rx <= self.stale_timeout_s:
            return
        if self._stale_since is None:
            self._stale_since = now
            self._stream_start = None
            self.get_logger().warning(
                '/fts/cmd stale: ' + ('setpoint stream stopped (PX4 offboard-loss failsafe '
                                      'takes over)' if self.stale_behaviour is StaleBehaviour.STOP
                                      else 'streaming a level hover setpoint'))
        if self.stale_behaviour is StaleBehaviour.HOVER and \
                now - self._stale_since <= self.hover_failsafe_s:
            # R_d = R_z(yaw): level, heading kept; as a quaternion (w, x, y, z)
            level = (math.cos(0.5 * self._yaw), 0.0, 0.0, math.sin(0.5 * self._yaw))
            target = mav_adapter.encode_attitude_target_floats(
                level, (0.0, 0.0, 0.0), self.vehicle.hover_thrust_n, self.model,
                type_mask=mav_adapter.SetpointKind.ATTITUDE_THRUST.type_mask,
                tilt_max_rad=self.tilt_max, max_rate_rad_s=self.rate_max,
                max_thrust_n=self.thrust_max)
            if target is not None:
                self._send_target(target, now_ns(self))

    def _heartbeat(self) -> None:
        self.link.send(lambda m: m.heartbeat_send(MAV_TYPE_ONBOARD_CONTROLLER,
                                                  MAV_AUTOPILOT_INVALID, 0, 0, 4))
        self._status_pub.publish(Bool(data=self.offboard_active))

    @property
    def offboard_active(self) -> bool:
        """Armed and in PX4 OFFBOARD, as the vehicle's last HEARTBEAT said."""
        main_mode = (self.custom_mode >> 16) & 0xFF
        return self.armed and main_mode == mav_adapter.PX4_MAIN_MODE_OFFBOARD

    # in (on the link's receive thread) ----------------------------------------------------
    def _on_link_error(self, exc: Exception) -> None:
        self.get_logger().error(f'MAVLink receive failed: {exc}', throttle_duration_sec=5)

    def _on_message(self, msg: Any) -> None:
        kind = msg.get_type()
        if msg.get_srcSystem() != self.target_sys:
            return
        self._last_heard = time.monotonic()
        self.heard.tick()
        if kind == 'HEARTBEAT':
            was = self.offboard_active
            self.armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
            self.custom_mode = int(msg.custom_mode)
            if self.offboard_active != was:
                self._status_pub.publish(Bool(data=self.offboard_active))
                self.get_logger().info(f'vehicle armed={self.armed}, offboard='
                                       f'{self.offboard_active}')
        elif kind == 'ATTITUDE_QUATERNION':
            got = mav_adapter.attitude_from_quaternion_msg(msg)
            if got is not None:
                r, w = got
                self._yaw = yaw_of(r)
                stamp, q = now_ns(self), rot_to_quat(r)
                self._imu_pub.publish(cdr.imu_cdr(stamp, w, q))
                self._att_pub.publish(ros.attitude_msg(stamp, q))
        elif kind == 'COMMAND_ACK':
            entry = self._acks.get(int(msg.command))
            if entry is not None:
                entry[1].append(int(msg.result))
                entry[0].set()
        elif kind == 'STATUSTEXT':
            self.get_logger().info(f'vehicle: {msg.text}')

    async def _command(self, command: int, params: Sequence[float], what: str
                       ) -> tuple[bool, str]:
        streamed = 0.0 if self._stream_start is None else time.monotonic() - self._stream_start
        if streamed < self.stream_before_mode_s:
            return False, (f'refused: the setpoint stream has run {streamed:.2f} s, '
                           f'{self.stream_before_mode_s:.1f} s needed first')
        event, results = threading.Event(), []
        self._acks[command] = (event, results)
        p = list(params) + [0.0] * (7 - len(params))
        self.link.send(lambda m: m.command_long_send(self.target_sys, self.target_comp, command,
                                                     0, *p))
        deadline = time.monotonic() + self.ack_timeout_s
        while not event.is_set():
            if time.monotonic() > deadline:
                return False, (f'{what}: no COMMAND_ACK from the vehicle within '
                               f'{self.ack_timeout_s:.1f} s')
            await _NextWakeUp()  # the executor serves /fts/cmd meanwhile
        result = results[-1]
        return result == 0, f'{what}: vehicle answered {MAV_RESULT.get(result, result)}'

    async def _on_arm(self, request: Any, response: Any) -> Any:
        response.success, response.message = await self._command(
            MAV_CMD_COMPONENT_ARM_DISARM, [1.0 if request.data else 0.0],
            'arm' if request.data else 'disarm')
        return response

    async def _on_offboard(self, request: Any, response: Any) -> Any:
        if request.data:
            params = [1.0, float(mav_adapter.PX4_MAIN_MODE_OFFBOARD)]  # custom mode enabled
        else:
            params = [1.0, float(PX4_MAIN_MODE_POSCTL)]
        response.success, response.message = await self._command(
            MAV_CMD_DO_SET_MODE, params, 'offboard on' if request.data else 'offboard off')
        return response

    def _diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        now = time.monotonic()
        up = self._last_heard is not None and now - self._last_heard < 2.0
        streaming = self._last_cmd_rx is not None and now - self._last_cmd_rx <= \
            self.stale_timeout_s
        level = 0 if up else 2
        text = ('link up' if up else 'link down: vehicle not heard for 2 s') + \
            (', streaming' if streaming else ', not streaming')
        return level, text, {
            'link_up': up, 'last_heard_s': None if self._last_heard is None
            else now - self._last_heard, 'setpoint_rate_hz': self.sent.rate_hz(),
            'setpoints_sent': self.sent.total, 'commands_dropped': self.dropped,
            'rx_rate_hz': self.heard.rate_hz(), 'armed': self.armed,
            'offboard_active': self.offboard_active, **self._latency_ms.summary('latency_ms'),
            'send_errors': self.link.send_errors, 'signing': self.signing,
            **self.link.signing_counters()}


def _open_bridge(_args: Sequence[str]) -> MavlinkBridgeNode:
    node = MavlinkBridgeNode()
    try:
        return node.open()
    except BaseException:
        node.destroy_node()
        raise


def main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run fts_aerial mavlink_bridge``."""
    return run(_open_bridge, argv)


if __name__ == '__main__':
    raise SystemExit(main())
