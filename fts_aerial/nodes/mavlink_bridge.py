"""``mavlink_bridge`` node: /fts/cmd -> SET_ATTITUDE_TARGET to a PX4 flight controller.

Parameters (:func:`bridge_config`, strict: a missing required key, an unknown, mistyped or
out-of-range one stops the node at start-up with one line naming the files and the key, exit
code 2): ``vehicle.*`` and ``url`` are required, every other key is a knob with the default of
:class:`BridgeConfig`.

Connection (``url``, as pymavlink spells it; see ``msg_adapters.mavlink_link``):
``udpin:HOST:PORT`` (we listen and answer whoever we heard, so nothing goes out before the
vehicle's first datagram: ``udpin:127.0.0.1:14540`` is where PX4 SITL's onboard link sends),
``udpout:HOST:PORT`` (we send first: the plant's MAVLink mode, or PX4 SITL's onboard link, which
listens on 14580), ``tcp:HOST:PORT``, or a serial device ``/dev/ttyACM0`` at ``baud``. Our ids
(``system_id``, ``component_id`` = 191, an onboard computer) and the target's
(``target_system``, ``target_component``); only messages from ``target_system`` are read.

Out, per /fts/cmd: one SET_ATTITUDE_TARGET with the quaternion in NED/FRD written (w, x, y, z),
body rates FRD, normalised thrust from the thrust model (``thrust_model``: hover | quadratic),
``type_mask`` from ``setpoint`` (attitude_thrust, rates_thrust, attitude_rates_thrust) and
``time_boot_ms`` since the link opened. Every field is finite and in range (tilt, rate and
thrust clamps); a command that cannot be made so is dropped and counted. HEARTBEAT at 1 Hz as an
onboard controller.

In: HEARTBEAT (armed, mode; /fts/vehicle/offboard_active on every change and at 1 Hz),
ATTITUDE_QUATERNION and, where the autopilot streams it, HIGHRES_IMU (-> /fts/imu with the
accelerometer's specific force, and /fts/vehicle/attitude, ENU/FLU: one report per HIGHRES_IMU
with the attitude of its instant, else one per ATTITUDE_QUATERNION), COMMAND_ACK, SYS_STATUS
(battery), STATUSTEXT (-> the ROS log). The reports are stamped at their capture on this
machine's clock: the autopilot's ``time_usec`` / ``time_boot_ms`` plus the clock offset
TIMESYNC measures (:mod:`fts_aerial.core.clock_sync`; requested every 0.25 s until answered,
then every 2 s), else the offset the messages' arrivals bound, never later than the arrival;
/diagnostics says which (``clock_offset_source``) and warns while there is no TIMESYNC.
/diagnostics carries the link's health and what the pre-flight check (``fts-preflight``) reads:
the target's HEARTBEAT count, age, component id and PX4 mode, every system/component heard
sending HEARTBEAT in the last 5 s (``heard_heartbeats``, other systems included: a wrong
``target_system`` shows there), the battery, the configured target ids and the thrust model in
use.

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
from collections import deque
from dataclasses import dataclass
from enum import Enum
from typing import Any, Sequence

from geometry_msgs.msg import QuaternionStamped
from rclpy.node import Node
from sensor_msgs.msg import Imu, MultiDOFJointState
from std_msgs.msg import Bool
from std_srvs.srv import SetBool

from fts_aerial.core.clock_sync import TIMESYNC, ClockOffset
from fts_aerial.core.node_params import NodeParameters
from fts_aerial.core.params import ParamsError, VehicleParams, vehicle_from_mapping
from fts_aerial.core.so3 import rot_to_quat, yaw_of
from fts_aerial.nodes.clock import Deadline, clock_s, now_ns
from fts_aerial.nodes.diagnostics import Diagnostics, RateMeter, WindowStats
from fts_aerial.nodes.entry import opened, run
from fts_aerial.nodes.params import node_parameters
from fts_aerial.nodes.qos import topic_qos
from fts_aerial.nodes.trace import StageTrace
from msg_adapters import mavlink as mav_adapter
from msg_adapters import cdr, ros
from msg_adapters.mavlink_link import MavlinkLink, check_url

__all__ = ['BridgeConfig', 'MavlinkBridgeNode', 'StaleBehaviour', 'bridge_config', 'main',
           'px4_mode_name']

MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_DO_SET_MODE = 176
MAV_RESULT = {0: 'accepted', 1: 'temporarily rejected', 2: 'denied', 3: 'unsupported',
              4: 'failed', 5: 'in progress', 6: 'cancelled'}
PX4_MAIN_MODE_POSCTL = 3
#: PX4's main modes (custom_mode bits 16-23) and AUTO's sub modes (bits 24-31), by name
PX4_MAIN_MODES = {1: 'MANUAL', 2: 'ALTCTL', 3: 'POSCTL', 4: 'AUTO', 5: 'ACRO', 6: 'OFFBOARD',
                  7: 'STABILIZED', 8: 'RATTITUDE'}
PX4_AUTO_MODES = {1: 'READY', 2: 'TAKEOFF', 3: 'LOITER', 4: 'MISSION', 5: 'RTL', 6: 'LAND',
                  8: 'FOLLOW_TARGET', 9: 'PRECLAND'}
#: a HEARTBEAT heard within this long is listed in heard_heartbeats [s]
HEARD_WINDOW_S = 5.0
#: how often a stale /fts/cmd is looked at again (and the hover failsafe streams) [s]
STALE_CHECK_S = 0.01
#: TIMESYNC requests every this often until one is answered, then every TIMESYNC_SLOW_S [s]
TIMESYNC_FAST_S, TIMESYNC_SLOW_S = 0.25, 2.0


def px4_mode_name(custom_mode: int) -> str:
    """PX4's mode name from HEARTBEAT's custom_mode (``AUTO.LAND``, ``OFFBOARD``, ``mode 9``)."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    name = PX4_MAIN_MODES.get(main, f'mode {main}')
    if main == 4 and sub:
        name += '.' + PX4_AUTO_MODES.get(sub, str(sub))
    return name


class StaleBehaviour(str, Enum):
    """What the bridge does once /fts/cmd is stale (the ``stale_behaviour`` parameter)."""

    STOP = 'stop'  #: stop streaming; PX4's offboard-loss failsafe takes over
    HOVER = 'hover'  #: stream a level hover setpoint for at most hover_failsafe_s

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class BridgeConfig:
    """The bridge's settings, as :func:`bridge_config` builds them from the parameters.

    Attributes:
        vehicle: the vehicle (``vehicle.*``, required): (M + m) g and 4 c_T w_max^2.
        url: the MAVLink URL (required: a default would fly a vehicle on the wrong link).
        thrust: newtons <-> normalised thrust (``thrust_model``, ``hover_throttle``).
        baud: serial baud rate.
        system_id, component_id: our MAVLink ids (191: an onboard computer).
        target_system, target_component: the flight controller's.
        setpoint: what each SET_ATTITUDE_TARGET carries.
        tilt_max_rad: tilt clamp (``tilt_max_deg`` in the file) [rad].
        rate_max_rad_s: body-rate clamp [rad/s].
        thrust_max_n: thrust clamp [N] (default: 0.9 of four rotors at full speed).
        stale_timeout_s: /fts/cmd older than this is stale [s].
        stale_behaviour: what a stale /fts/cmd leads to.
        hover_failsafe_s: longest level hover stream after a stale command [s].
        stream_before_mode_s: setpoints stream this long before arm and offboard are sent [s].
        ack_timeout_s: a service waits this long for the COMMAND_ACK [s].
        signing_key_file: the 32-byte key ('' : no signing).
        accept_unsigned: with signing, still take what fails the signature check.
        source: where the values came from (for error messages).
    """

    vehicle: VehicleParams
    url: str
    thrust: mav_adapter.ThrustModel
    thrust_max_n: float
    baud: int = 921600
    system_id: int = 1
    component_id: int = 191
    target_system: int = 1
    target_component: int = 1
    setpoint: mav_adapter.SetpointKind = mav_adapter.SetpointKind.ATTITUDE_THRUST
    tilt_max_rad: float = math.radians(35.0)
    rate_max_rad_s: float = 4.0
    stale_timeout_s: float = 0.05
    stale_behaviour: StaleBehaviour = StaleBehaviour.STOP
    hover_failsafe_s: float = 2.0
    stream_before_mode_s: float = 1.0
    ack_timeout_s: float = 0.5
    signing_key_file: str = ''
    accept_unsigned: bool = True
    source: str = ''


#: the knobs, each with its documented default (BridgeConfig)
_KNOBS = ('baud', 'system_id', 'component_id', 'target_system', 'target_component', 'setpoint',
          'thrust_model', 'hover_throttle', 'tilt_max_deg', 'rate_max_rad_s', 'thrust_max_n',
          'stale_timeout_s', 'stale_behaviour', 'hover_failsafe_s', 'stream_before_mode_s',
          'ack_timeout_s', 'signing_key_file', 'accept_unsigned')


def bridge_config(params: NodeParameters) -> BridgeConfig:
    """Build the bridge's configuration (strict: ParamsError names the files and the key).

    Required: ``vehicle.*`` and ``url``; the knobs have the defaults of :class:`BridgeConfig`.
    A key the bridge does not read is refused. Opens nothing (the key file is read by
    :meth:`MavlinkBridgeNode.open`).
    """
    source = params.source
    vehicle = vehicle_from_mapping(params.section('vehicle'), source)
    f = params.fields(('url',) + _KNOBS)
    d = BridgeConfig  # the defaults

    def number(name: str, default: float, lo: float, hi: float) -> float:
        return f.number(name, minimum=lo, maximum=hi) if f.has(name) else default

    def integer(name: str, default: int, lo: int, hi: int) -> int:
        if not f.has(name):
            return default
        value = f.raw(name)
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise ParamsError(source, name, f'expected an integer in {lo}..{hi}, got {value!r}')
        return value

    def choice(name: str, enum: type[Enum], default: Any) -> Any:
        if not f.has(name):
            return default
        return enum(f.string(name, tuple(member.value for member in enum)))

    def flag(name: str, default: bool) -> bool:
        if not f.has(name):
            return default
        value = f.raw(name)
        if not isinstance(value, bool):
            raise ParamsError(source, name, f'expected true or false, got {value!r}')
        return value

    url = check_url(f.string('url'), source=source, key='url')
    kind = choice('thrust_model', mav_adapter.ThrustKind, mav_adapter.ThrustKind.HOVER)
    hover_throttle = number('hover_throttle', 0.5, 0.05, 0.95)
    max_thrust = vehicle.max_thrust_n
    cfg = BridgeConfig(
        vehicle=vehicle, url=url,
        thrust=mav_adapter.ThrustModel(kind, vehicle.hover_thrust_n, hover_throttle, max_thrust),
        baud=integer('baud', d.baud, 1200, 4000000),
        system_id=integer('system_id', d.system_id, 1, 255),
        component_id=integer('component_id', d.component_id, 1, 255),
        target_system=integer('target_system', d.target_system, 1, 255),
        target_component=integer('target_component', d.target_component, 0, 255),
        setpoint=choice('setpoint', mav_adapter.SetpointKind, d.setpoint),
        tilt_max_rad=math.radians(number('tilt_max_deg', math.degrees(d.tilt_max_rad), 1.0,
                                         80.0)),
        rate_max_rad_s=number('rate_max_rad_s', d.rate_max_rad_s, 0.1, 20.0),
        thrust_max_n=number('thrust_max_n', 0.9 * max_thrust, 0.0, 1e4),
        stale_timeout_s=number('stale_timeout_s', d.stale_timeout_s, 0.005, 5.0),
        stale_behaviour=choice('stale_behaviour', StaleBehaviour, d.stale_behaviour),
        hover_failsafe_s=number('hover_failsafe_s', d.hover_failsafe_s, 0.0, 30.0),
        stream_before_mode_s=number('stream_before_mode_s', d.stream_before_mode_s, 0.0, 10.0),
        ack_timeout_s=number('ack_timeout_s', d.ack_timeout_s, 0.05, 5.0),
        signing_key_file=f.string('signing_key_file') if f.has('signing_key_file')
        else d.signing_key_file,
        accept_unsigned=flag('accept_unsigned', d.accept_unsigned), source=source)
    f.finish()
    params.finish()
    return cfg


class _NextWakeUp:
    """Awaitable: back to the executor until its next wake-up (a /fts/cmd, else 10 ms).

    rclpy runs a pending coroutine task again on every wake-up of its executor.
    """

    def __await__(self) -> Any:
        yield


class MavlinkBridgeNode(Node):
    """ROS 2 <-> PX4 over MAVLink."""

    #: on simulated time it answers in lockstep (fts_aerial.nodes.lockstep), its link's
    #: messages counted as channels of its own
    LOCKSTEP = True

    def __init__(self, args: Sequence[str] = ()) -> None:
        # no parameter services: the parameters come from the files at start
        super().__init__('mavlink_bridge', namespace='/fts', start_parameter_services=False)
        cfg = bridge_config(node_parameters(self, args))
        self.cfg = cfg
        self.vehicle = cfg.vehicle
        self.model = cfg.thrust
        self.sysid, self.compid = cfg.system_id, cfg.component_id
        self.target_sys, self.target_comp = cfg.target_system, cfg.target_component
        self.type_mask = cfg.setpoint.type_mask
        self.tilt_max, self.rate_max, self.thrust_max = (cfg.tilt_max_rad, cfg.rate_max_rad_s,
                                                         cfg.thrust_max_n)
        self.stale_timeout_s = cfg.stale_timeout_s
        self.stale_behaviour = cfg.stale_behaviour
        self.hover_failsafe_s = cfg.hover_failsafe_s
        self.stream_before_mode_s = cfg.stream_before_mode_s
        self.ack_timeout_s = cfg.ack_timeout_s
        self.link = MavlinkLink(cfg.url, system_id=self.sysid, component_id=self.compid,
                                on_message=self._on_message, on_error=self._on_link_error,
                                baud=cfg.baud, signing_key_file=cfg.signing_key_file or None,
                                accept_unsigned=cfg.accept_unsigned, source=cfg.source,
                                clock_ns=lambda: now_ns(self))
        self.signing = self.link.signing
        self._stream_start: float | None = None
        self._last_cmd_rx: float | None = None
        self._stale_since: float | None = None
        self.sent = RateMeter(clock_s(self))
        self.dropped = 0
        self.heard = RateMeter(clock_s(self))
        self._last_heard: float | None = None
        self.armed = False
        self.custom_mode = 0
        self.heartbeats = 0  # from the target system
        self._last_heartbeat: float | None = None
        self.vehicle_component: int | None = None
        self._heard: dict[tuple[int, int], float] = {}  # (system, component) -> last HEARTBEAT
        # SYS_STATUS: (voltage [V] or None, remaining [%] or None, receive time)
        self._battery: tuple[float | None, float | None, float] | None = None
        self._acks: dict[int, tuple[threading.Event, list[int]]] = {}
        self._yaw = 0.0
        self._latency_ms = WindowStats()
        self.trace = StageTrace('mavlink_bridge')
        # the autopilot's clock on this machine's (TIMESYNC, else the messages' arrival), for
        # /fts/imu and /fts/vehicle/attitude at their capture time
        self.clock = ClockOffset()
        self._timesync_sent: deque[int] = deque(maxlen=16)  # our ts1 [ns] awaiting answers
        self._last_timesync = -math.inf  # node clock [s]
        self._last_att: tuple[int, Any, Any] | None = None  # (time_boot_ms, R, Omega)
        self._highres = 0  # HIGHRES_IMU reports taken: /fts/imu follows them then
        self._imu_stamp = -1  # the last /fts/imu's stamp [ns]
        self.imu_out = RateMeter(clock_s(self))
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
        self.create_timer(TIMESYNC_FAST_S, self._timesync)
        self.create_service(SetBool, '/fts/mavlink/arm', self._on_arm)
        self.create_service(SetBool, '/fts/mavlink/offboard', self._on_offboard)
        Diagnostics(self, self._diagnostics)
        self._summary = (f'MAVLink {cfg.url} as {self.sysid}/{self.compid} -> '
                         f'{self.target_sys}/{self.target_comp}, setpoint {cfg.setpoint}, '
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

    def on_lockstep(self, reporter: Any) -> None:
        """Lockstep: the link's messages are channels of the reports.

        The receive thread reports each message it has finished.
        """
        reporter.add_counters(self.link.lockstep_counters)
        self.link.on_received = reporter.report_from_thread

    def _now_s(self) -> float:
        """The node clock [s] (simulated time with ``use_sim_time``)."""
        return now_ns(self) * 1e-9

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
        now = self._now_s()
        if self._last_cmd_rx is None or now - self._last_cmd_rx > self.stale_timeout_s:
            self._stream_start = now
        self._last_cmd_rx = now
        self._stale_since = None
        self._send_target(target, cmd.stamp_ns)
        self._watchdog.restart()
        self._latency_ms.add((now_ns(self) - cmd.stamp_ns) * 1e-6)

    def _on_stale(self) -> None:
        now = self._now_s()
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
        now = self._now_s()
        if kind == 'HEARTBEAT':
            self._heard[(msg.get_srcSystem(), msg.get_srcComponent())] = now
        if msg.get_srcSystem() != self.target_sys:
            return
        self._last_heard = now
        self.heard.tick()
        if kind == 'HEARTBEAT':
            self.heartbeats += 1
            self._last_heartbeat = now
            self.vehicle_component = msg.get_srcComponent()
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
                arrival = now_ns(self)
                remote = int(msg.time_boot_ms) * 1_000_000
                self.clock.arrival(remote, arrival)
                self._last_att = (int(msg.time_boot_ms), r, w)
                if not self._highres:  # no raw IMU streams: the attitude's rates alone
                    self._publish_imu(min(self.clock.local_ns(remote, arrival), arrival), w, r,
                                      None)
        elif kind == 'HIGHRES_IMU':
            got = mav_adapter.highres_imu_from_msg(msg)
            if got is not None:
                t_us, gyro, force = got
                arrival = now_ns(self)
                remote = t_us * 1000
                self.clock.arrival(remote, arrival)
                self._highres += 1
                att = self._last_att
                # the attitude of the same instant gives the orientation and the rates (PX4's,
                # its gyro bias taken out); the raw gyro without one
                r, w = (att[1], att[2]) if att is not None and att[0] == t_us // 1000 else \
                    (None, gyro)
                self._publish_imu(min(self.clock.local_ns(remote, arrival), arrival), w, r,
                                  force)
        elif kind == 'TIMESYNC' and msg.tc1 != 0 and msg.ts1 in self._timesync_sent:
            self.clock.timesync(int(msg.ts1), int(msg.tc1), now_ns(self))
        elif kind == 'COMMAND_ACK':
            entry = self._acks.get(int(msg.command))
            if entry is not None:
                entry[1].append(int(msg.result))
                entry[0].set()
        elif kind == 'SYS_STATUS':
            # UINT16_MAX mV and -1 % mean "not known"
            voltage = None if msg.voltage_battery == 0xFFFF else msg.voltage_battery * 1e-3
            remaining = None if msg.battery_remaining < 0 else float(msg.battery_remaining)
            self._battery = (voltage, remaining, now)
        elif kind == 'STATUSTEXT':
            self.get_logger().info(f'vehicle: {msg.text}')

    def _publish_imu(self, stamp: int, omega: Any, rotation: Any, force: Any) -> None:
        """/fts/imu (and the attitude, when known) of one autopilot instant at ``stamp``.

        Once per instant: the first HIGHRES_IMU comes after its instant's ATTITUDE_QUATERNION
        went out alone (the raw IMU was not known to stream yet), and is not sent again.
        """
        if stamp <= self._imu_stamp:
            return
        self._imu_stamp = stamp
        q = None if rotation is None else rot_to_quat(rotation)
        self._imu_pub.publish(cdr.imu_cdr(stamp, omega, q, force))
        if q is not None:
            self._att_pub.publish(ros.attitude_msg(stamp, q))
        self.imu_out.tick()

    def _timesync(self) -> None:
        """A TIMESYNC request: often until one is answered, then every TIMESYNC_SLOW_S."""
        now = self._now_s()
        every = TIMESYNC_SLOW_S if self.clock.source == TIMESYNC else TIMESYNC_FAST_S
        if now - self._last_timesync < every - 1e-3:
            return
        self._last_timesync = now
        ts1 = now_ns(self)
        self._timesync_sent.append(ts1)
        self.link.send(lambda m: m.timesync_send(0, ts1))

    async def _command(self, command: int, params: Sequence[float], what: str
                       ) -> tuple[bool, str]:
        streamed = 0.0 if self._stream_start is None else self._now_s() - self._stream_start
        if streamed < self.stream_before_mode_s:
            return False, (f'refused: the setpoint stream has run {streamed:.2f} s, '
                           f'{self.stream_before_mode_s:.1f} s needed first')
        event, results = threading.Event(), []
        self._acks[command] = (event, results)
        p = list(params) + [0.0] * (7 - len(params))
        self.link.send(lambda m: m.command_long_send(self.target_sys, self.target_comp, command,
                                                     0, *p))
        deadline = self._now_s() + self.ack_timeout_s
        while not event.is_set():
            if self._now_s() > deadline:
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
        now = self._now_s()
        up = self._last_heard is not None and now - self._last_heard < 2.0
        streaming = self._last_cmd_rx is not None and now - self._last_cmd_rx <= \
            self.stale_timeout_s
        level = 0 if up else 2
        text = ('link up' if up else 'link down: vehicle not heard for 2 s') + \
            (', streaming' if streaming else ', not streaming')
        offset, source = self.clock.offset_ns, self.clock.source
        if up and source != TIMESYNC:
            level = max(level, 1)
            text += (', autopilot clock offset unknown: /fts/imu stamped on arrival'
                     if offset is None else ', no TIMESYNC answer: /fts/imu stamped by the '
                     'arrival bound')
        spread = self.clock.uncertainty_ns
        return level, text, {
            'clock_offset_source': source,
            'clock_offset_ms': None if offset is None else offset * 1e-6,
            'clock_offset_uncertainty_ms': None if spread is None else spread * 1e-6,
            'imu_source': 'highres_imu' if self._highres else 'attitude_quaternion',
            'imu_rate_hz': self.imu_out.rate_hz(),
            'link_up': up, 'last_heard_s': None if self._last_heard is None
            else now - self._last_heard, 'setpoint_rate_hz': self.sent.rate_hz(),
            'setpoints_sent': self.sent.total, 'commands_dropped': self.dropped,
            'rx_rate_hz': self.heard.rate_hz(), 'armed': self.armed,
            'offboard_active': self.offboard_active, **self._latency_ms.summary('latency_ms'),
            'send_errors': self.link.send_errors, 'signing': self.signing,
            **self.link.signing_counters(), **self._preflight_values(now)}

    def _preflight_values(self, now: float) -> dict[str, Any]:
        """What ``fts-preflight`` reads: HEARTBEATs, ids, mode, battery, thrust model."""
        heard = sorted(k for k, t in list(self._heard.items()) if now - t <= HEARD_WINDOW_S)
        battery = self._battery
        return {
            'heartbeats': self.heartbeats,
            'last_heartbeat_s': None if self._last_heartbeat is None
            else now - self._last_heartbeat,
            'vehicle_component_id': self.vehicle_component,
            'heard_heartbeats': ','.join(f'{s}/{c}' for s, c in heard),
            'mode': px4_mode_name(self.custom_mode) if self.heartbeats else 'unknown',
            'target_system': self.target_sys, 'target_component': self.target_comp,
            'thrust_model': str(self.model.kind), 'hover_throttle': self.model.hover_throttle,
            'thrust_max_n': self.thrust_max,
            'battery_voltage_v': None if battery is None else battery[0],
            'battery_remaining_pct': None if battery is None else battery[1],
            'sys_status_age_s': None if battery is None else now - battery[2]}


def main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run fts_aerial mavlink_bridge``."""
    return run(opened(MavlinkBridgeNode), argv)


if __name__ == '__main__':
    raise SystemExit(main())
