"""An emulated PX4 on a MAVLink link: the flight-controller side of the plant's MAVLink mode.

It listens (``udpin:HOST:PORT``), decodes SET_ATTITUDE_TARGET (NED/FRD back to ENU/FLU through
``msg_adapters.mavlink``), honours arm/disarm (MAV_CMD_COMPONENT_ARM_DISARM) and the OFFBOARD
mode switch (MAV_CMD_DO_SET_MODE, custom main mode 6) with COMMAND_ACK, sends HEARTBEAT as a
PX4 quadrotor with its armed state and mode, ATTITUDE_QUATERNION and ATTITUDE with each of its
owner's frames, and the telemetry a ground station shows at the rates PX4 streams it on an
onboard link (:data:`TELEMETRY_RATES_HZ`): SYS_STATUS (sensors, pre-arm check, battery),
EXTENDED_SYS_STATE (landed state), BATTERY_STATUS, LOCAL_POSITION_NED and VFR_HUD. So
QGroundControl or MAVSDK show it as they show a PX4. With each IMU report it sends
HIGHRES_IMU (the accelerometer and the gyro), and it answers TIMESYNC with its clock (ns since
its boot: the messages' time_boot_ms and time_usec count on it), as PX4 does. Like PX4 it
refuses OFFBOARD unless setpoints are streaming, and after ``loss_timeout_s`` without
setpoints in OFFBOARD it fails safe (level attitude, descending; reported as AUTO.LAND).

With a signing key every outgoing message is signed and unsigned, wrongly signed and replayed
incoming messages are rejected (pymavlink's MAVLink 2 signing: signature and per-stream
timestamp checks), and counted.

No ROS here: the plant node drives it (the heartbeat, attitude and telemetry at its instants,
the autopilot reading :meth:`Px4Emulator.setpoint`), and a test can drive it directly. Its time
is its owner's clock (``clock_ns``: the plant node's, simulated time in lockstep, as PX4 SITL's
lockstep gives PX4 the simulator's time): the autopilot's boot clock, the setpoints' receive
times, the offboard-loss timeout and the telemetry's rates all count on it. The constructor
opens nothing; :meth:`Px4Emulator.open` opens the link and starts its receive thread, which only
records what arrives.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, NamedTuple, Protocol

import numpy as np

from msg_adapters import mavlink as mav_adapter
from msg_adapters.mavlink_link import MavlinkLink

__all__ = ['Px4Emulator', 'Setpoint', 'VehicleReport', 'TELEMETRY_RATES_HZ']

MAV_TYPE_QUADROTOR = 2
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_DO_SET_MODE = 176
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_UNSUPPORTED = 3
PX4_MAIN_MODE_POSCTL = 3
PX4_MAIN_MODE_AUTO = 4
PX4_SUB_MODE_AUTO_LAND = 6
MAV_LANDED_STATE_ON_GROUND, MAV_LANDED_STATE_IN_AIR, MAV_LANDED_STATE_LANDING = 1, 2, 4
MAV_BATTERY_FUNCTION_ALL, MAV_BATTERY_TYPE_LIPO, MAV_BATTERY_CHARGE_STATE_OK = 1, 1, 1
#: SYS_STATUS sensor bits a PX4 quadrotor in a mocap lab reports present, enabled and healthy:
#: gyro, accelerometer, magnetometer, barometer, rate / attitude / yaw / altitude / position
#: control, motor outputs, AHRS, battery and the pre-arm check (MAV_SYS_STATUS_SENSOR)
SENSORS = (0x1 | 0x2 | 0x4 | 0x8 | 0x400 | 0x800 | 0x1000 | 0x2000 | 0x4000 | 0x8000
           | 0x200000 | 0x2000000 | 0x10000000)
BATTERY_CELLS = 4

#: What PX4 streams on an onboard link (mavlink_main.cpp, MAVLINK_MODE_ONBOARD) that a ground
#: station shows [Hz]. ATTITUDE (PX4: 100 Hz) and ATTITUDE_QUATERNION (PX4: 50 Hz, raised to
#: the frame rate, 100 Hz, for the bridge's /fts/imu as a lab sets MAV_x_RATE) go with each of
#: the owner's frames instead; HEARTBEAT at 1 Hz on the owner's timer.
TELEMETRY_RATES_HZ = {'LOCAL_POSITION_NED': 30.0, 'VFR_HUD': 10.0, 'SYS_STATUS': 5.0,
                      'EXTENDED_SYS_STATE': 5.0, 'BATTERY_STATUS': 0.5}


class Logger(Protocol):
    """What the emulator logs through (an rclpy logger or a ``logging.Logger``)."""

    def info(self, message: str) -> Any:
        """Log ``message`` at info level."""

    def warning(self, message: str) -> Any:
        """Log ``message`` at warning level."""


@dataclass(frozen=True)
class Setpoint:
    """The last attitude target: R_sp (FLU -> ENU), Omega_ff (FLU, rad/s), thrust [N]."""

    rotation: np.ndarray
    rates: np.ndarray
    thrust_n: float
    use_rates: bool
    use_attitude: bool
    rx_time: float


class VehicleReport(NamedTuple):
    """What the telemetry reports of the vehicle.

    Attitude (FLU -> ENU), body rates (FLU, rad/s), position (world ENU, m), velocity (world
    ENU, m/s), normalised thrust [0, 1], and whether it stands on the floor.
    """

    rotation_enu: np.ndarray
    omega_flu: np.ndarray
    position_enu: np.ndarray
    velocity_enu: np.ndarray
    throttle: float
    on_floor: bool


class Px4Emulator:
    """MAVLink endpoint of the simulated vehicle.

    Args:
        url: where it listens, e.g. ``udpin:127.0.0.1:14580``.
        model: newtons <-> normalised thrust, as the bridge's.
        system_id: the vehicle's MAVLink system id (component 1, the autopilot).
        loss_timeout_s: OFFBOARD without a setpoint this long enters the failsafe [s].
        battery_voltage_v, battery_remaining_pct: what SYS_STATUS and BATTERY_STATUS report
            (held: no discharge model).
        signing_key_file: the 32-byte key; with it unsigned messages are refused.
        logger: where arming, mode changes and the failsafe are told.
        source, url_key, key_file_key: how a bad URL or key file is named in the error.
        clock_ns: its time [ns] (default: the system clock).
    """

    def __init__(self, url: str, model: mav_adapter.ThrustModel, *, system_id: int,
                 loss_timeout_s: float, signing_key_file: str | Path | None, logger: Logger,
                 battery_voltage_v: float = 16.0, battery_remaining_pct: float = 85.0,
                 source: str = 'url', url_key: str = 'url',
                 key_file_key: str = 'signing_key_file',
                 clock_ns: Callable[[], int] = time.time_ns) -> None:
        self.model = model
        self._clock_ns = clock_ns
        self.loss_timeout_s = loss_timeout_s
        self.log = logger
        self.link = MavlinkLink(url, system_id=system_id, component_id=1,
                                on_message=self._on_message, signing_key_file=signing_key_file,
                                accept_unsigned=False, source=source, url_key=url_key,
                                key_file_key=key_file_key, name='px4-rx', clock_ns=clock_ns)
        self.signing = self.link.signing
        self.armed = False
        self.offboard = False
        self.failsafe = False
        self._setpoint: Setpoint | None = None
        self.accepted = 0
        self.invalid = 0
        self.battery_voltage_v = battery_voltage_v
        self.battery_remaining_pct = battery_remaining_pct
        self._due: dict[str, float] = {}  # stream -> when it is next due [s of its clock]

    def open(self) -> Px4Emulator:
        """Open the link and start listening; returns the emulator."""
        self.link.open()
        # its clock since boot: its owner's clock minus this (what TIMESYNC answers with, and
        # what its messages' time_boot_ms and time_usec count)
        self._boot_at_ns = self._clock_ns() - self.link.time_boot_ms() * 1_000_000
        return self

    _boot_at_ns = 0

    def now_s(self) -> float:
        """Its clock now [s]."""
        return self._clock_ns() * 1e-9

    def boot_ns(self, at_ns: int | None = None) -> int:
        """The autopilot's clock [ns since boot] at the instant ``at_ns`` of its clock (now)."""
        return (self._clock_ns() if at_ns is None else at_ns) - self._boot_at_ns

    def close(self) -> None:
        """Stop listening and close the link."""
        self.link.close()

    def __enter__(self) -> Px4Emulator:
        return self.open()

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # state ------------------------------------------------------------------------------------
    def setpoint(self) -> Setpoint | None:
        """The latest valid setpoint."""
        return self._setpoint

    def streaming(self, now: float | None = None, window_s: float = 0.5) -> bool:
        """Whether setpoints arrived within ``window_s``."""
        sp = self._setpoint
        now = self.now_s() if now is None else now
        return sp is not None and now - sp.rx_time <= window_s

    def check_loss(self, now_s: float | None = None) -> bool:
        """Enter the failsafe when OFFBOARD has had no setpoint for the loss timeout.

        ``now_s``: the instant [s of its clock] (None: now).
        """
        if self.armed and self.offboard and not self.failsafe and \
                not self.streaming(now_s, window_s=self.loss_timeout_s):
            self.failsafe = True
            self.log.warning(f'no setpoint for {self.loss_timeout_s:.1f} s in OFFBOARD: '
                             'failsafe, holding level and descending')
        return self.failsafe

    @property
    def flying(self) -> bool:
        """Armed, in OFFBOARD (or its failsafe)."""
        return self.armed and (self.offboard or self.failsafe)

    # out --------------------------------------------------------------------------------------
    def _custom_mode(self) -> int:
        if self.failsafe:
            return mav_adapter.px4_custom_mode(PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_LAND)
        if self.offboard:
            return mav_adapter.px4_custom_mode(mav_adapter.PX4_MAIN_MODE_OFFBOARD)
        return mav_adapter.px4_custom_mode(PX4_MAIN_MODE_POSCTL)

    def send_heartbeat(self) -> None:
        """HEARTBEAT as a PX4 quadrotor."""
        armed = MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
        base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | armed
        self._send(lambda m: m.heartbeat_send(MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4, base,
                                              self._custom_mode(), 4 if self.armed else 3))

    def send_attitude(self, rotation_enu: np.ndarray, omega_flu: np.ndarray,
                      specific_force_flu: np.ndarray | None = None,
                      stamp_ns: int | None = None) -> None:
        """ATTITUDE_QUATERNION and ATTITUDE (NED/FRD) of one instant, and HIGHRES_IMU.

        HIGHRES_IMU carries the accelerometer's specific force when given (PX4 streams it on
        request). ``stamp_ns``: the instant on its clock (None: now), sent on the
        autopilot's boot clock.
        """
        q, w = mav_adapter.attitude_quaternion_fields(rotation_enu, omega_flu)
        euler = mav_adapter.attitude_euler_fields(rotation_enu)
        boot_ns = self.boot_ns(stamp_ns)
        t = (boot_ns // 1_000_000) & 0xFFFFFFFF
        self._send(lambda m: m.attitude_quaternion_send(t, *q, *w))
        self._send(lambda m: m.attitude_send(t, *euler, *w))
        if specific_force_flu is not None:
            acc, gyro = mav_adapter.highres_imu_fields(omega_flu, specific_force_flu)
            bits = mav_adapter.HIGHRES_IMU_ACC_GYRO
            self._send(lambda m: m.highres_imu_send(
                boot_ns // 1000, *acc, *gyro, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, bits))

    def landed_state(self, on_floor: bool) -> int:
        """EXTENDED_SYS_STATE's landed state (MAV_LANDED_STATE).

        On the ground when disarmed or standing on the floor, landing in the failsafe's
        descent, in the air otherwise.
        """
        if not self.armed or on_floor:
            return MAV_LANDED_STATE_ON_GROUND
        return MAV_LANDED_STATE_LANDING if self.failsafe else MAV_LANDED_STATE_IN_AIR

    def send_telemetry(self, now_s: float, **vehicle: Any) -> list[str]:
        """Send each stream of :data:`TELEMETRY_RATES_HZ` that is due; the streams sent.

        ``now_s``: its clock [s]; call it at least at the fastest stream's rate. ``vehicle``:
        the fields of :class:`VehicleReport`.
        """
        report = VehicleReport(**vehicle)
        sent = []
        for name, rate_hz in TELEMETRY_RATES_HZ.items():
            due = self._due.get(name, now_s)
            if now_s >= due - 1e-4:
                self._send_stream(name, report)
                sent.append(name)
                due += 1.0 / rate_hz
                if due < now_s:  # behind after a stall: on from now, no burst
                    due = now_s + 1.0 / rate_hz
            self._due[name] = due
        return sent

    def _send_stream(self, name: str, r: VehicleReport) -> None:
        t = self.link.time_boot_ms()
        volts = self.battery_voltage_v
        remaining = int(round(self.battery_remaining_pct))
        if name == 'SYS_STATUS':
            self._send(lambda m: m.sys_status_send(
                SENSORS, SENSORS, SENSORS, 200, int(round(volts * 1e3)), -1, remaining,
                0, 0, 0, 0, 0, 0))
        elif name == 'EXTENDED_SYS_STATE':
            state = self.landed_state(r.on_floor)
            self._send(lambda m: m.extended_sys_state_send(0, state))
        elif name == 'BATTERY_STATUS':
            cell_mv = int(round(volts / BATTERY_CELLS * 1e3))
            cells = [cell_mv] * BATTERY_CELLS + [0xFFFF] * (10 - BATTERY_CELLS)
            self._send(lambda m: m.battery_status_send(
                0, MAV_BATTERY_FUNCTION_ALL, MAV_BATTERY_TYPE_LIPO, 0x7FFF, cells, -1, -1, -1,
                remaining, 0, MAV_BATTERY_CHARGE_STATE_OK))
        elif name == 'LOCAL_POSITION_NED':
            fields = mav_adapter.local_position_ned_fields(r.position_enu, r.velocity_enu)
            self._send(lambda m: m.local_position_ned_send(t, *fields))
        elif name == 'VFR_HUD':
            v = np.asarray(r.velocity_enu, dtype=float)
            ground = float(np.hypot(v[0], v[1]))
            heading = mav_adapter.heading_deg(r.rotation_enu)
            throttle = int(round(100.0 * min(max(r.throttle, 0.0), 1.0)))
            self._send(lambda m: m.vfr_hud_send(ground, ground, heading, throttle,
                                                float(r.position_enu[2]), float(v[2])))

    def _send(self, write: Any) -> None:
        # udpin learns the peer from its first datagram; until then pymavlink sends nothing
        self.link.send(write)

    # in (on the link's receive thread) --------------------------------------------------------
    def _on_message(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == 'SET_ATTITUDE_TARGET':
            self._on_target(msg)
        elif kind == 'COMMAND_LONG':
            self._on_command(msg)
        elif kind == 'TIMESYNC' and msg.tc1 == 0:  # a request: answer with our clock, as PX4
            now = self.boot_ns()
            self._send(lambda m: m.timesync_send(now, msg.ts1))

    def _on_target(self, msg: Any) -> None:
        got = mav_adapter.decode_attitude_target(msg, self.model)
        if got is None or not 0.0 <= msg.thrust <= 1.0:
            self.invalid += 1
            return
        rotation, rates, thrust, mask = got
        self._setpoint = Setpoint(rotation, rates, thrust, use_rates=not (mask & 7),
                                  use_attitude=not (mask & 128), rx_time=self.now_s())
        self.accepted += 1

    def _on_command(self, msg: Any) -> None:
        result = MAV_RESULT_ACCEPTED
        if msg.command == MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 >= 0.5:
                self.armed = True
                self.log.info('armed')
            else:
                self.armed = False
                self.offboard = False
                self.failsafe = False
                self.log.info('disarmed')
        elif msg.command == MAV_CMD_DO_SET_MODE:
            main_mode = int(round(msg.param2))
            if main_mode == mav_adapter.PX4_MAIN_MODE_OFFBOARD:
                if self.streaming():
                    self.offboard = True
                    self.failsafe = False
                    self.log.info('OFFBOARD')
                else:
                    result = MAV_RESULT_TEMPORARILY_REJECTED  # no setpoint stream
                    self.log.warning('OFFBOARD refused: no setpoint stream')
            else:
                self.offboard = False
                self.log.info(f'mode {main_mode}')
        else:
            result = MAV_RESULT_UNSUPPORTED
        self._send(lambda m: m.command_ack_send(msg.command, result))

    def counters(self) -> dict[str, int]:
        """Accepted and rejected setpoints (signing rejections from pymavlink)."""
        return {'setpoints_accepted': self.accepted, 'setpoints_invalid': self.invalid,
                **self.link.signing_counters()}
