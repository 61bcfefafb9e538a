"""An emulated PX4 on a MAVLink link: the flight-controller side of the plant's MAVLink mode.

It listens (``udpin:HOST:PORT``), decodes SET_ATTITUDE_TARGET (NED/FRD back to ENU/FLU through
``msg_adapters.mavlink``), honours arm/disarm (MAV_CMD_COMPONENT_ARM_DISARM) and the OFFBOARD
mode switch (MAV_CMD_DO_SET_MODE, custom main mode 6) with COMMAND_ACK, sends HEARTBEAT as a
PX4 quadrotor with its armed state and mode, and ATTITUDE_QUATERNION when its owner asks. Like
PX4 it refuses OFFBOARD unless setpoints are streaming, and after ``loss_timeout_s`` without
setpoints in OFFBOARD it fails safe (level attitude, descending; reported as AUTO.LAND).

With a signing key every outgoing message is signed and unsigned, wrongly signed and replayed
incoming messages are rejected (pymavlink's MAVLink 2 signing: signature and per-stream
timestamp checks), and counted.

No ROS here: the plant node drives it (heartbeat timer, attitude at its mocap rate, the
autopilot reading :meth:`Px4Emulator.setpoint`), and a test can drive it directly. The
constructor opens nothing; :meth:`Px4Emulator.open` opens the link and starts its receive
thread, which only records what arrives.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from msg_adapters import mavlink as mav_adapter
from msg_adapters.mavlink_link import MavlinkLink

__all__ = ['Px4Emulator', 'Setpoint']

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


class Px4Emulator:
    """MAVLink endpoint of the simulated vehicle.

    Args:
        url: where it listens, e.g. ``udpin:127.0.0.1:14580``.
        model: newtons <-> normalised thrust, as the bridge's.
        system_id: the vehicle's MAVLink system id (component 1, the autopilot).
        loss_timeout_s: OFFBOARD without a setpoint this long enters the failsafe [s].
        signing_key_file: the 32-byte key; with it unsigned messages are refused.
        logger: where arming, mode changes and the failsafe are told.
        source, url_key, key_file_key: how a bad URL or key file is named in the error.
    """

    def __init__(self, url: str, model: mav_adapter.ThrustModel, *, system_id: int,
                 loss_timeout_s: float, signing_key_file: str | Path | None, logger: Logger,
                 source: str = 'url', url_key: str = 'url',
                 key_file_key: str = 'signing_key_file') -> None:
        self.model = model
        self.loss_timeout_s = loss_timeout_s
        self.log = logger
        self.link = MavlinkLink(url, system_id=system_id, component_id=1,
                                on_message=self._on_message, signing_key_file=signing_key_file,
                                accept_unsigned=False, source=source, url_key=url_key,
                                key_file_key=key_file_key, name='px4-rx')
        self.signing = self.link.signing
        self.armed = False
        self.offboard = False
        self.failsafe = False
        self._setpoint: Setpoint | None = None
        self.accepted = 0
        self.invalid = 0

    def open(self) -> Px4Emulator:
        """Open the link and start listening; returns the emulator."""
        self.link.open()
        return self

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
        now = time.monotonic() if now is None else now
        return sp is not None and now - sp.rx_time <= window_s

    def check_loss(self) -> bool:
        """Enter the failsafe when OFFBOARD has had no setpoint for the loss timeout."""
        if self.armed and self.offboard and not self.failsafe and \
                not self.streaming(window_s=self.loss_timeout_s):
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

    def send_attitude(self, rotation_enu: np.ndarray, omega_flu: np.ndarray) -> None:
        """ATTITUDE_QUATERNION (NED/FRD)."""
        q, w = mav_adapter.attitude_quaternion_fields(rotation_enu, omega_flu)
        t = self.link.time_boot_ms()
        self._send(lambda m: m.attitude_quaternion_send(t, *q, *w))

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

    def _on_target(self, msg: Any) -> None:
        got = mav_adapter.decode_attitude_target(msg, self.model)
        if got is None or not 0.0 <= msg.thrust <= 1.0:
            self.invalid += 1
            return
        rotation, rates, thrust, mask = got
        self._setpoint = Setpoint(rotation, rates, thrust, use_rates=not (mask & 7),
                                  use_attitude=not (mask & 128), rx_time=time.monotonic())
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
