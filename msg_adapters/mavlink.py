"""Core objects <-> MAVLink fields: the one place where NED/FRD exists.

ROS side (and the whole project): world ENU, body FLU, quaternions (w, x, y, z) in the core.
MAVLink side (PX4): world NED, body FRD, quaternions written (w, x, y, z).

    v_ned = P v_enu,   P = [[0, 1, 0], [1, 0, 0], [0, 0, -1]]   (P = P^T = P^-1)
    v_frd = F v_flu,   F = diag(1, -1, -1)                       (F = F^T = F^-1)
    R_ned (FRD -> NED) = P R_enu F

So a yaw of 0 in ENU (nose east) is a yaw of +90 deg in NED. FLU y points left and z up, FRD y
right and z down: a nose-down pitch rate is positive about FLU y and negative about FRD y, and
rates about z change sign likewise; roll rates keep theirs.

Collective thrust: PX4 takes a normalised thrust in [0, 1]; :class:`ThrustModel` maps newtons to
it and back, either linear through the hover point (``hover``: thrust = hover_throttle f /
((M + m) g)) or quadratic in the rotor speed (``quadratic``: thrust = sqrt(f / f_max)).

The link itself (connection, signing, receive thread) is in :mod:`msg_adapters.mavlink_link`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Any, Sequence

import numpy as np

from fts_aerial.core import autopilot, vec3
from fts_aerial.core.command import AttitudeThrustCommand
from fts_aerial.core.so3 import project_to_so3, quat_to_rot, rot_to_quat

__all__ = ['P_ENU_NED', 'F_FLU_FRD', 'rotation_enu_to_ned', 'rotation_ned_to_enu',
           'rates_flu_to_frd', 'rates_frd_to_flu', 'ThrustKind', 'ThrustModel', 'SetpointKind',
           'AttitudeTarget',
           'encode_attitude_target', 'encode_attitude_target_floats',
           'decode_attitude_target', 'TYPE_MASKS',
           'PX4_MAIN_MODE_OFFBOARD', 'px4_custom_mode', 'attitude_from_quaternion_msg',
           'limit_tilt', 'attitude_quaternion_fields', 'attitude_euler_fields',
           'local_position_ned_fields', 'heading_deg']

P_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
F_FLU_FRD = np.diag([1.0, -1.0, -1.0])


class SetpointKind(str, Enum):
    """What a SET_ATTITUDE_TARGET carries (the bridge's ``setpoint`` parameter)."""

    ATTITUDE_THRUST = 'attitude_thrust'
    RATES_THRUST = 'rates_thrust'
    ATTITUDE_RATES_THRUST = 'attitude_rates_thrust'

    def __str__(self) -> str:
        return self.value

    @property
    def type_mask(self) -> int:
        """SET_ATTITUDE_TARGET ``type_mask``: what PX4 is told to ignore."""
        return TYPE_MASKS[self]


#: SET_ATTITUDE_TARGET type_mask values by setpoint kind (bits: 1, 2, 4 ignore body rates, 64
#: ignore thrust, 128 ignore attitude); the keys compare equal to their names as strings.
TYPE_MASKS = {SetpointKind.ATTITUDE_THRUST: 1 | 2 | 4, SetpointKind.RATES_THRUST: 128,
              SetpointKind.ATTITUDE_RATES_THRUST: 0}

PX4_MAIN_MODE_OFFBOARD = 6


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """PX4's custom_mode word: main mode in bits 16-23, sub mode in bits 24-31."""
    return (int(main_mode) << 16) | (int(sub_mode) << 24)


def rotation_enu_to_ned(r_enu: np.ndarray) -> np.ndarray:
    """R (FLU -> ENU) -> R (FRD -> NED)."""
    return P_ENU_NED @ r_enu @ F_FLU_FRD


def rotation_ned_to_enu(r_ned: np.ndarray) -> np.ndarray:
    """R (FRD -> NED) -> R (FLU -> ENU)."""
    return P_ENU_NED @ r_ned @ F_FLU_FRD


def rates_flu_to_frd(omega_flu: np.ndarray) -> np.ndarray:
    """Body rates FLU -> FRD [rad/s]."""
    return F_FLU_FRD @ np.asarray(omega_flu, dtype=float)


def rates_frd_to_flu(omega_frd: np.ndarray) -> np.ndarray:
    """Body rates FRD -> FLU [rad/s]."""
    return F_FLU_FRD @ np.asarray(omega_frd, dtype=float)


#: HIGHRES_IMU's fields_updated bits of the accelerometer and the gyro (HIGHRES_IMU_UPDATED_*)
HIGHRES_IMU_ACC_GYRO = 0b111111


def highres_imu_fields(omega_flu: np.ndarray, specific_force_flu: np.ndarray
                       ) -> tuple[list[float], list[float]]:
    """Body rate [rad/s] and specific force [m/s^2], FLU -> HIGHRES_IMU's FRD x/y/z acc, gyro.

    The accelerometer reads the specific force: at rest, level, FLU (0, 0, +g), FRD z -g.
    """
    acc = F_FLU_FRD @ np.asarray(specific_force_flu, dtype=float)
    return [float(v) for v in acc], [float(v) for v in rates_flu_to_frd(omega_flu)]


def highres_imu_from_msg(msg: Any) -> tuple[int, np.ndarray, np.ndarray] | None:
    """HIGHRES_IMU -> (time_usec [us], body rate FLU [rad/s], specific force FLU [m/s^2]).

    None when the accelerometer or gyro bits of ``fields_updated`` are not set or a value is
    not finite.
    """
    if int(msg.fields_updated) & HIGHRES_IMU_ACC_GYRO != HIGHRES_IMU_ACC_GYRO:
        return None
    acc = np.array([msg.xacc, msg.yacc, msg.zacc], dtype=float)
    gyro = np.array([msg.xgyro, msg.ygyro, msg.zgyro], dtype=float)
    if not (np.all(np.isfinite(acc)) and np.all(np.isfinite(gyro))):
        return None
    return int(msg.time_usec), rates_frd_to_flu(gyro), F_FLU_FRD @ acc


class ThrustKind(str, Enum):
    """How newtons map to PX4's normalised thrust (the ``thrust_model`` parameter)."""

    HOVER = 'hover'  #: u = hover_throttle f / ((M + m) g)
    QUADRATIC = 'quadratic'  #: u = sqrt(f / f_max)

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class ThrustModel:
    """Collective thrust [N] <-> PX4 normalised thrust [0, 1].

    Attributes:
        kind: :class:`ThrustKind` (its string value is accepted and converted): ``hover``
            (linear through the hover point) or ``quadratic``.
        hover_thrust_n: (M + m) g [N] (``hover``).
        hover_throttle: normalised thrust that holds (M + m) g (``hover``).
        max_thrust_n: thrust at normalised 1 (``quadratic``) [N].
    """

    kind: ThrustKind
    hover_thrust_n: float
    hover_throttle: float = 0.5
    max_thrust_n: float = 1.0

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, 'kind', ThrustKind(self.kind))
        except ValueError:
            raise ValueError(f"thrust model must be 'hover' or 'quadratic', got "
                             f"{str(self.kind)!r}") from None
        for name in ('hover_thrust_n', 'hover_throttle', 'max_thrust_n'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'thrust model {name} must be a positive number, got {value}')
        if self.hover_throttle >= 1.0:
            raise ValueError('hover_throttle must be below 1')

    @property
    def _params(self) -> tuple[int, float, float, float]:
        kind = autopilot.THRUST_HOVER if self.kind is ThrustKind.HOVER else \
            autopilot.THRUST_QUADRATIC
        return kind, self.hover_thrust_n, self.hover_throttle, self.max_thrust_n

    def normalise(self, thrust_n: float) -> float:
        """N -> [0, 1] (clamped; non-finite -> 0)."""
        return autopilot.thrust_normalise(*self._params, float(thrust_n))

    def newtons(self, normalised: float) -> float:
        """[0, 1] -> N (the input clamped first)."""
        return autopilot.thrust_newtons(*self._params, float(normalised))


@dataclass(frozen=True)
class AttitudeTarget:
    """SET_ATTITUDE_TARGET content, already in MAVLink conventions.

    q_wxyz: FRD -> NED unit quaternion; body_rates_frd [rad/s]; thrust in [0, 1]; type_mask.
    """

    q_wxyz: tuple[float, float, float, float]
    body_rates_frd: tuple[float, float, float]
    thrust: float
    type_mask: int


def limit_tilt(r_enu: np.ndarray, tilt_max_rad: float) -> np.ndarray:
    """R_d with its thrust axis tilted at most ``tilt_max_rad`` from vertical (yaw kept)."""
    return vec3.matrix(autopilot.limit_tilt(vec3.mat(r_enu), float(tilt_max_rad)))


def encode_attitude_target(cmd: AttitudeThrustCommand, model: ThrustModel, *, type_mask: int,
                           tilt_max_rad: float, max_rate_rad_s: float,
                           max_thrust_n: float) -> AttitudeTarget | None:
    """/fts/cmd -> SET_ATTITUDE_TARGET fields, or None if the command cannot be made safe.

    Non-finite fields give None (nothing is sent). Otherwise every field on the wire is finite
    and in range: the tilt is limited, the rates clamped to +-max_rate, the thrust to
    [0, max_thrust] N before normalisation, the quaternion normalised.
    """
    r = np.asarray(cmd.rotation_desired, dtype=float)
    rates = np.asarray(cmd.angular_velocity_desired, dtype=float)
    if r.shape != (3, 3) or rates.shape != (3,) or not np.all(np.isfinite(r)):
        return None
    # re-orthonormalise what came over the wire (a quaternion message always decodes to a
    # rotation, but a caller may hand a raw matrix)
    q = vec3.rot_to_quat(vec3.mat(project_to_so3(r)))
    return encode_attitude_target_floats(q, vec3.vec(rates), float(cmd.thrust_n), model,
                                         type_mask=type_mask, tilt_max_rad=tilt_max_rad,
                                         max_rate_rad_s=max_rate_rad_s,
                                         max_thrust_n=max_thrust_n)


def encode_attitude_target_floats(quaternion_wxyz: Sequence[float], rates_flu: Sequence[float],
                                  thrust_n: float, model: ThrustModel, *, type_mask: int,
                                  tilt_max_rad: float, max_rate_rad_s: float,
                                  max_thrust_n: float) -> AttitudeTarget | None:
    """:func:`encode_attitude_target` on the numbers /fts/cmd carries (the bridge's path).

    ``quaternion_wxyz`` is R_d (FLU -> ENU), any non-zero norm; ``rates_flu`` Omega_d [rad/s];
    ``thrust_n`` [N]. The frame change is the quaternion form of R_ned = P R_enu F: q_ned =
    q_P q q_F with q_P = (0, 1, 1, 0)/sqrt(2) (P, half a turn about the ENU x = y axis) and q_F =
    (0, 1, 0, 0) (F, half a turn about body x), which multiplies out to
    (w + z, x + y, x - y, w - z)/sqrt(2).
    """
    if not (vec3.all_finite(quaternion_wxyz, rates_flu) and math.isfinite(thrust_n)):
        return None
    w, x, y, z = quaternion_wxyz
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 0.0:
        return None
    w, x, y, z = w / n, x / n, y / n, z / n
    # tilt of the thrust axis: R_22 = 1 - 2 (x^2 + y^2)
    if 1.0 - 2.0 * (x * x + y * y) < math.cos(tilt_max_rad):
        r = limit_tilt(vec3.matrix(vec3.quat_to_rot((w, x, y, z))), tilt_max_rad)
        w, x, y, z = vec3.rot_to_quat(vec3.mat(r))
    s = math.sqrt(0.5)
    q = (s * (w + z), s * (x + y), s * (x - y), s * (w - z))
    if q[0] < 0.0:
        q = (-q[0], -q[1], -q[2], -q[3])
    lim = max_rate_rad_s
    rates = (min(lim, max(-lim, float(rates_flu[0]))), min(lim, max(-lim, -float(rates_flu[1]))),
             min(lim, max(-lim, -float(rates_flu[2]))))  # FLU -> FRD
    thrust = model.normalise(min(max(thrust_n, 0.0), max_thrust_n))
    return AttitudeTarget(q_wxyz=q, body_rates_frd=rates, thrust=float(thrust),
                          type_mask=int(type_mask))


def decode_attitude_target(msg: Any, model: ThrustModel
                           ) -> tuple[np.ndarray, np.ndarray, float, int] | None:
    """SET_ATTITUDE_TARGET -> (R_d FLU -> ENU, Omega_d FLU [rad/s], thrust [N], type_mask).

    None when a field is non-finite or the quaternion is not close to unit norm.
    """
    q = np.array(msg.q, dtype=float)
    rates = np.array([msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate], dtype=float)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(rates)) and
            math.isfinite(msg.thrust)) or abs(float(np.linalg.norm(q)) - 1.0) > 1e-3:
        return None
    r_enu = rotation_ned_to_enu(quat_to_rot(q))
    return r_enu, rates_frd_to_flu(rates), model.newtons(float(msg.thrust)), int(msg.type_mask)


def attitude_from_quaternion_msg(msg: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """ATTITUDE_QUATERNION -> (R FLU -> ENU, Omega FLU [rad/s]); None if non-finite."""
    q = np.array([msg.q1, msg.q2, msg.q3, msg.q4], dtype=float)
    w = np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed], dtype=float)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(w))) or np.linalg.norm(q) < 0.5:
        return None
    return rotation_ned_to_enu(quat_to_rot(q)), rates_frd_to_flu(w)


def attitude_quaternion_fields(rotation_enu: np.ndarray, omega_flu: np.ndarray
                               ) -> tuple[list[float], list[float]]:
    """R (FLU -> ENU), Omega FLU -> ATTITUDE_QUATERNION q1..q4 and roll/pitch/yaw speed."""
    q = rot_to_quat(rotation_enu_to_ned(rotation_enu))
    return [float(v) for v in q], [float(v) for v in rates_flu_to_frd(omega_flu)]


def attitude_euler_fields(rotation_enu: np.ndarray) -> tuple[float, float, float]:
    """R (FLU -> ENU) -> ATTITUDE's roll, pitch, yaw [rad].

    The Z-Y-X (yaw, pitch, roll) angles of R_ned (FRD -> NED), yaw in (-pi, pi], as PX4 fills
    ATTITUDE.
    """
    r = rotation_enu_to_ned(rotation_enu)
    roll = math.atan2(r[2, 1], r[2, 2])
    pitch = -math.asin(max(-1.0, min(1.0, float(r[2, 0]))))
    yaw = math.atan2(r[1, 0], r[0, 0])
    return float(roll), float(pitch), float(yaw)


def local_position_ned_fields(position_enu: Sequence[float], velocity_enu: Sequence[float]
                              ) -> tuple[float, ...]:
    """World ENU position [m] and velocity [m/s] -> LOCAL_POSITION_NED's x, y, z, vx, vy, vz."""
    p = P_ENU_NED @ np.asarray(position_enu, dtype=float)
    v = P_ENU_NED @ np.asarray(velocity_enu, dtype=float)
    return tuple(float(x) for x in (*p, *v))


def heading_deg(rotation_enu: np.ndarray) -> int:
    """VFR_HUD's heading: the compass heading of the nose, 0..359 deg (0 north, 90 east)."""
    return int(round(math.degrees(attitude_euler_fields(rotation_enu)[2]))) % 360
