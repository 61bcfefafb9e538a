"""The flight-controller side of the plant's MAVLink mode: behaves like a PX4 vehicle on a link.

It listens on UDP, decodes SET_ATTITUDE_TARGET (NED/FRD back to ENU/FLU through
``msg_adapters.mavlink``), honours arm/disarm (MAV_CMD_COMPONENT_ARM_DISARM) and the OFFBOARD
mode switch (MAV_CMD_DO_SET_MODE, custom main mode 6) with COMMAND_ACK, sends HEARTBEAT as a
PX4 quadrotor with its armed state and mode, and ATTITUDE_QUATERNION when the plant asks. Like
PX4 it refuses OFFBOARD unless setpoints are streaming, and after ``loss_timeout_s`` without
setpoints in OFFBOARD it fails safe (level attitude, descending; reported as AUTO.LAND).

With a signing key every outgoing message is signed and unsigned, wrongly signed and replayed
incoming messages are rejected (pymavlink's MAVLink 2 signing: signature and per-stream
timestamp checks), and counted.

The receive thread only records; the plant's executor thread reads :meth:`setpoint`.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass
from typing import Any

os.environ.setdefault('MAVLINK20', '1')

import numpy as np  # noqa: E402

from msg_adapters import mavlink as mav_adapter  # noqa: E402

__all__ = ['Px4Emulator', 'Setpoint']

MAV_TYPE_QUADROTOR = 2
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
PX4_MAIN_MODE_POSCTL = 3
PX4_MAIN_MODE_AUTO = 4
PX4_SUB_MODE_AUTO_LAND = 6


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
    """MAVLink endpoint of the simulated vehicle."""

    def __init__(self, conn: Any, model: mav_adapter.ThrustModel, *, loss_timeout_s: float,
                 signing_key: bytes | None, logger: Any) -> None:
        self.conn = conn
        self.model = model
        self.loss_timeout_s = loss_timeout_s
        self.log = logger
        self.signing = signing_key is not None
        if signing_key is not None:
            conn.setup_signing(signing_key, sign_outgoing=True,
                               allow_unsigned_callback=lambda _mav, _msg_id: False)
        self.armed = False
        self.offboard = False
        self.failsafe = False
        self._setpoint: Setpoint | None = None
        self.accepted = 0
        self.invalid = 0
        self._boot = time.monotonic()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._receive, name='px4-rx', daemon=True)
        self._thread.start()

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
        t = int((time.monotonic() - self._boot) * 1000) & 0xFFFFFFFF
        self._send(lambda m: m.attitude_quaternion_send(t, *q, *w))

    def _send(self, fn: Any) -> None:
        # udpin learns the peer from its first datagram; before that pymavlink drops the send
        with self._lock:
            try:
                fn(self.conn.mav)
            except OSError:
                pass

    # in ---------------------------------------------------------------------------------------
    def _receive(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.1)
            except Exception:  # noqa: BLE001 -- keep listening whatever arrives
                continue
            if msg is None or msg.get_type() == 'BAD_DATA':
                continue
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
        result = 0
        if msg.command == 400:  # MAV_CMD_COMPONENT_ARM_DISARM
            if msg.param1 >= 0.5:
                self.armed = True
                self.log.info('armed')
            else:
                self.armed = False
                self.offboard = False
                self.failsafe = False
                self.log.info('disarmed')
        elif msg.command == 176:  # MAV_CMD_DO_SET_MODE
            main_mode = int(round(msg.param2))
            if main_mode == mav_adapter.PX4_MAIN_MODE_OFFBOARD:
                if self.streaming():
                    self.offboard = True
                    self.failsafe = False
                    self.log.info('OFFBOARD')
                else:
                    result = 1  # temporarily rejected: no setpoint stream
                    self.log.warning('OFFBOARD refused: no setpoint stream')
            else:
                self.offboard = False
                self.log.info(f'mode {main_mode}')
        else:
            result = 3  # unsupported
        self._send(lambda m: m.command_ack_send(msg.command, result))

    def counters(self) -> dict[str, int]:
        """Accepted and rejected setpoints (signing rejections from pymavlink)."""
        sig = self.conn.mav.signing
        return {'setpoints_accepted': self.accepted, 'setpoints_invalid': self.invalid,
                'rejected_unsigned': sig.reject_count, 'bad_signatures': sig.badsig_count}

    def close(self) -> None:
        """Stop listening."""
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.conn.close()
