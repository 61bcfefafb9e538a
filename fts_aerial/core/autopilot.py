"""The flight controller's side of offboard attitude control, as a PX4 autopilot runs it.

What stands between a SET_ATTITUDE_TARGET and the rotors: the thrust model (newtons <->
PX4's normalised thrust), the tilt clamp, and the attitude and rate loops

    Omega_sp = K_att e_att + Omega_ff,     e_att = log(R^T R_sp)^vee (body, rad)
    tau = J (K_p e_w + K_i int e_w + K_d de_w/dt) + Omega x J Omega,   e_w = Omega_sp - Omega

whose clamped integral absorbs a constant torque such as the one a damaged blade leaves. The
emulated PX4 of the plant's MAVLink mode, the bridge's thrust model and the offline attitude
loop (:class:`AttitudeLoop`, ``scenario.attitude_loop``) all call these functions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fts_aerial.core import vec3
from fts_aerial.core.jit import jitable
from fts_aerial.core.params import Fields, ParamsError
from fts_aerial.core.vec3 import Mat3, Vec3

__all__ = ['AutopilotGains', 'AttitudeRateController', 'AttitudeLoop', 'DIRECT_CHAIN',
           'THRUST_HOVER', 'LinkModel', 'link_from_fields', 'float32_setpoint', 'to_float32',
           'THRUST_QUADRATIC', 'thrust_normalise', 'thrust_newtons', 'limit_tilt',
           'rate_loop_torque', 'attitude_loop_from_fields']

#: thrust model kinds of :func:`thrust_normalise`: linear through the hover point, or
#: quadratic in the motor command (f = u^2 f_max)
THRUST_HOVER, THRUST_QUADRATIC = 0, 1


@dataclass(frozen=True)
class AutopilotGains:
    """Gains per body axis (FLU): attitude P [1/s], rate P [1/s], I [1/s^2], D [-]."""

    k_att: tuple[float, float, float] = (6.5, 6.5, 2.8)
    k_rate_p: tuple[float, float, float] = (25.0, 25.0, 10.0)
    k_rate_i: tuple[float, float, float] = (150.0, 150.0, 40.0)
    k_rate_d: tuple[float, float, float] = (0.3, 0.3, 0.0)
    rate_max_rad_s: float = 4.0
    integral_max: float = 30.0


@jitable
def thrust_normalise(kind: int, hover_thrust_n: float, hover_throttle: float,
                     max_thrust_n: float, thrust_n: float) -> float:
    """N -> PX4's normalised thrust in [0, 1] (clamped; non-finite or <= 0 -> 0)."""
    if not math.isfinite(thrust_n) or thrust_n <= 0.0:
        return 0.0
    if kind == THRUST_HOVER:
        u = hover_throttle * thrust_n / hover_thrust_n
    else:
        u = math.sqrt(thrust_n / max_thrust_n)
    return min(1.0, max(0.0, u))


@jitable
def thrust_newtons(kind: int, hover_thrust_n: float, hover_throttle: float,
                   max_thrust_n: float, normalised: float) -> float:
    """PX4's normalised thrust [0, 1] (clamped first) -> N."""
    u = min(1.0, max(0.0, normalised)) if math.isfinite(normalised) else 0.0
    if kind == THRUST_HOVER:
        return u * hover_thrust_n / hover_throttle
    return u * u * max_thrust_n


@jitable
def limit_tilt(r: Mat3, tilt_max_rad: float) -> Mat3:
    """R_d with its thrust axis tilted at most ``tilt_max_rad`` from vertical (yaw kept)."""
    z0, z1, z2 = r[2], r[5], r[8]
    tilt = math.acos(max(-1.0, min(1.0, z2)))
    if tilt <= tilt_max_rad:
        return r
    n = math.sqrt(z0 * z0 + z1 * z1)
    horiz = (z0 / n, z1 / n, 0.0) if n > 1e-12 else (1.0, 0.0, 0.0)
    s, c = math.sin(tilt_max_rad), math.cos(tilt_max_rad)
    z_new = (s * horiz[0], s * horiz[1], s * horiz[2] + c)
    y_new = vec3.cross(z_new, (r[0], r[3], r[6]))
    if vec3.norm(y_new) < 1e-9:
        y_new = vec3.cross(vec3.cross(z_new, (r[1], r[4], r[7])), z_new)
    y_new = vec3.scale(1.0 / vec3.norm(y_new), y_new)
    x_new = vec3.cross(y_new, z_new)
    return (x_new[0], y_new[0], z_new[0], x_new[1], y_new[1], z_new[1], x_new[2], y_new[2],
            z_new[2])


@jitable
def _clip3(v: Vec3, lim: float) -> Vec3:
    return (min(lim, max(-lim, v[0])), min(lim, max(-lim, v[1])), min(lim, max(-lim, v[2])))


@jitable
def rate_loop_torque(inertia: Mat3, k_att: Vec3, k_p: Vec3, k_i: Vec3, k_d: Vec3,
                     rate_max: float, integral_max: float, rotation: Mat3, omega: Vec3,
                     rotation_sp: Mat3, omega_ff: Vec3, integral: Vec3, e_prev: Vec3,
                     has_prev: bool, dt: float) -> tuple[Vec3, Vec3, Vec3]:
    """One period of the attitude and rate loops: (tau [N m] body, new integral, e_w).

    R, R_sp body FLU -> world ENU; Omega, Omega_ff [rad/s] body; ``integral`` and ``e_prev``
    (with ``has_prev``) are the loop's memory from the previous period; dt [s].
    """
    e_att = vec3.log_so3(vec3.matmul_t(rotation, rotation_sp))
    w_sp = _clip3((k_att[0] * e_att[0] + omega_ff[0], k_att[1] * e_att[1] + omega_ff[1],
                   k_att[2] * e_att[2] + omega_ff[2]), rate_max)
    e_w = vec3.sub(w_sp, omega)
    integral = _clip3(vec3.axpy(dt, e_w, integral), integral_max)
    d = vec3.scale(1.0 / dt, vec3.sub(e_w, e_prev)) if has_prev else (0.0, 0.0, 0.0)
    acc = (k_p[0] * e_w[0] + k_i[0] * integral[0] + k_d[0] * d[0],
           k_p[1] * e_w[1] + k_i[1] * integral[1] + k_d[1] * d[1],
           k_p[2] * e_w[2] + k_i[2] * integral[2] + k_d[2] * d[2])
    tau = vec3.add(vec3.mul(inertia, acc), vec3.cross(omega, vec3.mul(inertia, omega)))
    return tau, integral, e_w


class AttitudeRateController:
    """Attitude and rate loops (:func:`rate_loop_torque`); :meth:`torque` at the autopilot rate."""

    def __init__(self, inertia: np.ndarray, gains: AutopilotGains | None = None) -> None:
        self.gains = gains or AutopilotGains()
        self._j = vec3.mat(np.asarray(inertia, dtype=float))
        self.reset()

    def reset(self) -> None:
        """Clear the integral and the derivative memory."""
        self._integral: Vec3 = vec3.ZERO
        self._e_prev: Vec3 | None = None

    def torque(self, rotation: np.ndarray, omega: np.ndarray, rotation_sp: np.ndarray,
               omega_ff: np.ndarray, dt: float) -> np.ndarray:
        """Body torque [N m] towards ``rotation_sp`` (both body FLU -> world ENU)."""
        g = self.gains
        tau, self._integral, e_w = rate_loop_torque(
            self._j, g.k_att, g.k_rate_p, g.k_rate_i, g.k_rate_d, g.rate_max_rad_s,
            g.integral_max, vec3.mat(rotation), vec3.vec(omega), vec3.mat(rotation_sp),
            vec3.vec(omega_ff), self._integral, self._e_prev or vec3.ZERO,
            self._e_prev is not None, float(dt))
        self._e_prev = e_w
        return np.array(tau)


@dataclass(frozen=True)
class AttitudeLoop:
    """The offline stand-in for the MAVLink chain (``scenario.attitude_loop``).

    The commands go to the rotors as an offboard attitude target would: R_d tilt-clamped to
    ``tilt_max_rad``, body rates ignored (the bridge's default ``attitude_thrust`` setpoint),
    the thrust clamped to [0, f_max] and passed through the thrust model both ways, then the
    autopilot's loops at ``rate_hz`` on the true state with the default
    :class:`AutopilotGains` (those of the emulated PX4).
    """

    rate_hz: float = 500.0
    tilt_max_rad: float = math.radians(35.0)
    thrust_model: int = THRUST_HOVER
    hover_throttle: float = 0.5

    @property
    def period_ns(self) -> int:
        """Autopilot period [ns]."""
        return int(round(1e9 / self.rate_hz))

    def describe(self) -> str:
        """One line for a summary: the chain this loop stands for."""
        model = 'hover' if self.thrust_model == THRUST_HOVER else 'quadratic'
        return (f'px4: attitude and rate loops at {self.rate_hz:g} Hz, tilt limit '
                f'{math.degrees(self.tilt_max_rad):g} deg, {model} thrust model '
                f'(hover throttle {self.hover_throttle:g})')


@dataclass(frozen=True)
class LinkModel:
    """The transport from the controller to the vehicle (a scenario's ``link``).

    ``command_latency_s``: a command reaches the rotors (or the autopilot) this long after the
    state it was computed from was delivered: the DDS hop, the controller's compute and the
    MAVLink link's delay together [s]. ``float32``: the setpoint crosses MAVLink in
    SET_ATTITUDE_TARGET's float32 fields (the quaternion, the normalised thrust; with
    ``attitude_loop``).
    """

    command_latency_s: float = 0.0
    float32: bool = False

    @property
    def command_latency_ns(self) -> int:
        """The command latency [ns]."""
        return int(round(self.command_latency_s * 1e9))


def link_from_fields(f: Fields) -> LinkModel:
    """``scenario.link: {command_latency_s, float32}`` (each optional: none, false)."""
    latency = f.number('command_latency_s', minimum=0.0, maximum=0.5) \
        if f.has('command_latency_s') else 0.0
    f32 = False
    if f.has('float32'):
        raw = f.raw('float32')
        if not isinstance(raw, bool):
            raise ParamsError(f.source, f.key('float32'), f'expected true or false, got {raw!r}')
        f32 = raw
    f.finish()
    return LinkModel(latency, f32)


@jitable
def to_float32(x: float) -> float:
    """``x`` rounded to the nearest float32 (a MAVLink float field)."""
    return float(np.float32(x))


@jitable
def float32_setpoint(r_sp: Mat3, thrust_normalised: float) -> tuple[Mat3, float]:
    """(R_sp, u) as they arrive through SET_ATTITUDE_TARGET's float32 fields.

    The quaternion of R_sp rounded to float32 and renormalised by the receiver, u rounded.
    """
    q = vec3.rot_to_quat(r_sp)
    w, x, y, z = to_float32(q[0]), to_float32(q[1]), to_float32(q[2]), to_float32(q[3])
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return vec3.quat_to_rot((w / n, x / n, y / n, z / n)), to_float32(thrust_normalised)


#: the chain of a scenario without ``attitude_loop``
DIRECT_CHAIN = "direct: the controller's thrust and torque straight to the mixer"


def attitude_loop_from_fields(f: Fields) -> AttitudeLoop:
    """``scenario.attitude_loop: {rate_hz, tilt_max_deg, thrust_model, hover_throttle}``.

    Every key is optional (the defaults of :class:`AttitudeLoop`: the emulated PX4's 500 Hz
    and the bridge's 35 deg, ``hover`` at 0.5).
    """
    d = AttitudeLoop()
    kind = f.string('thrust_model') if f.has('thrust_model') else 'hover'
    if kind not in ('hover', 'quadratic'):
        raise ParamsError(f.source, f.key('thrust_model'),
                          f"must be 'hover' or 'quadratic', got {kind!r}")
    loop = AttitudeLoop(
        rate_hz=f.number('rate_hz', minimum=50.0, maximum=2000.0) if f.has('rate_hz')
        else d.rate_hz,
        tilt_max_rad=math.radians(f.number('tilt_max_deg', minimum=1.0, maximum=89.0))
        if f.has('tilt_max_deg') else d.tilt_max_rad,
        thrust_model=THRUST_HOVER if kind == 'hover' else THRUST_QUADRATIC,
        hover_throttle=f.number('hover_throttle', minimum=0.05, maximum=0.95)
        if f.has('hover_throttle') else d.hover_throttle)
    f.finish()
    return loop
