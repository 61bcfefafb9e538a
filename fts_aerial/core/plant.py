"""Plant dynamics of the quadrotor with a cable-suspended payload, paper (2)-(8).

Generalised coordinates q = [x, y, z, theta_x, theta_y] (world ENU, rad); the payload sits at
gamma_p = gamma + l [Sx Cy, Sy, -Cx Cy] (paper Fig. 1). The outer loop is (1),

    M_c(q) q'' + V_c(q, q') q' + G(q) = u + F_qdis,   u = [f R e3, 0, 0],

with the corrected (7)-(8) of docs/design.md section 5. The inner loop is (2)-(3):
R' = R sk(Omega), J Omega' + Omega x J Omega = tau + tau_dis.

:func:`outer_loop_matrices` gives M_c, V_c and G explicitly (for the controller's model and the
skew-symmetry test); :class:`Plant` integrates the same equations with a closed-form solve of
M_c q'' = r (Schur complement on the (M+m) I_3 block) written in scalar arithmetic, which is what
makes a 1 kHz RK4 plant fast in pure Python.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple, Sequence

import numpy as np

from fts_aerial.core import vec3
from fts_aerial.core.jit import jitable
from fts_aerial.core.params import VehicleParams
from fts_aerial.core.so3 import quat_to_rot, rot_to_quat
from fts_aerial.core.vec3 import Mat3, Vec3

__all__ = ['PlantState', 'StateFloats', 'Plant', 'outer_loop_matrices', 'payload_offset',
           'payload_offset_rate', 'total_energy', 'MAX_SUBSTEP_S', 'plant_constants',
           'plant_deriv', 'rk4_advance', 'swing_angles']

#: Longest RK4 substep the plant takes [s].
MAX_SUBSTEP_S = 1e-3


def _vec(n: int) -> np.ndarray:
    return np.zeros(n)


@dataclass(frozen=True)
class PlantState:
    """Full state of the system.

    Attributes:
        position: gamma, multirotor position in world ENU [m], (3,).
        velocity: gamma', world [m/s], (3,).
        swing: Theta = (theta_x, theta_y) [rad], (2,).
        swing_rate: Theta' [rad/s], (2,).
        rotation: R, body (FLU) -> world (ENU), (3, 3).
        angular_velocity: Omega in the body frame [rad/s], (3,).
    """

    position: np.ndarray = field(default_factory=lambda: _vec(3))
    velocity: np.ndarray = field(default_factory=lambda: _vec(3))
    swing: np.ndarray = field(default_factory=lambda: _vec(2))
    swing_rate: np.ndarray = field(default_factory=lambda: _vec(2))
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    angular_velocity: np.ndarray = field(default_factory=lambda: _vec(3))


class StateFloats(NamedTuple):
    """:class:`PlantState` as floats (:mod:`fts_aerial.core.vec3`), for the 100 Hz path.

    Same fields, frames and units; ``rotation`` is a :data:`vec3.Mat3` (row by row).
    """

    position: Vec3
    velocity: Vec3
    swing: tuple[float, float]
    swing_rate: tuple[float, float]
    rotation: Mat3
    angular_velocity: Vec3

    def to_state(self) -> PlantState:
        """The same state as a :class:`PlantState` (numpy arrays)."""
        return PlantState(position=np.array(self.position), velocity=np.array(self.velocity),
                          swing=np.array(self.swing), swing_rate=np.array(self.swing_rate),
                          rotation=np.array(self.rotation).reshape(3, 3),
                          angular_velocity=np.array(self.angular_velocity))


@jitable
def payload_offset(swing: Sequence[float]) -> Vec3:
    """p(Theta) = [Sx Cy, Sy, -Cx Cy], the unit vector from the multirotor to the payload (Fig. 1).

    The swing terms of the paper are this offset from hanging straight down, p + e3: the
    virtual signal chi = gamma + m/(M+m) l (p + e3) (Sec. III-A) and mu = vartheta (p + e3)
    of (24).
    """
    sx, cx = math.sin(swing[0]), math.cos(swing[0])
    sy, cy = math.sin(swing[1]), math.cos(swing[1])
    return (sx * cy, sy, -cx * cy)


@jitable
def payload_offset_rate(swing: Sequence[float], swing_rate: Sequence[float]) -> Vec3:
    """p' = B(Theta) Theta' [1/s], the time derivative of :func:`payload_offset`.

    B = dp/dTheta = [[Cx Cy, -Sx Sy], [0, Cy], [Sx Cy, Cx Sy]]; l p' is the payload's velocity
    relative to the multirotor, and chi' and mu' of (25) are multiples of p'.
    """
    sx, cx = math.sin(swing[0]), math.cos(swing[0])
    sy, cy = math.sin(swing[1]), math.cos(swing[1])
    dtx, dty = swing_rate[0], swing_rate[1]
    return (dtx * cx * cy - dty * sx * sy, dty * cy, dtx * sx * cy + dty * cx * sy)


@jitable
def swing_angles(d: Sequence[float], length: float) -> tuple[float, float]:
    """Theta = (theta_x, theta_y) [rad] of the offset d = gamma_p - gamma of length |d| [m].

    The inverse of :func:`payload_offset`: d = |d| p(Theta).
    """
    theta_y = math.asin(max(-1.0, min(1.0, d[1] / length)))
    return math.atan2(d[0] / length, -d[2] / length), theta_y


def outer_loop_matrices(vehicle: VehicleParams, swing: np.ndarray, swing_rate: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """M_c(q), V_c(q, q') and G(q) of (1), expanded in (4)-(8).

    M_c = [[(M+m) I3, m l B], [m l B^T, m l^2 diag(Cy^2, 1)]] with B of
    :func:`payload_offset_rate`.
    V_c holds the Christoffel terms, chosen so that 1/2 dM_c/dt - V_c is skew (Property 1).
    G = [0, 0, (M+m) g, m g l Sx Cy, m g l Cx Sy].
    """
    big_m, m, l, g = (vehicle.mass_quad_kg, vehicle.mass_payload_kg, vehicle.cable_length_m,
                      vehicle.gravity_m_s2)
    sx, cx = math.sin(swing[0]), math.cos(swing[0])
    sy, cy = math.sin(swing[1]), math.cos(swing[1])
    dtx, dty = float(swing_rate[0]), float(swing_rate[1])
    b = np.array([[cx * cy, -sx * sy], [0.0, cy], [sx * cy, cx * sy]])
    # dB/dt
    b_dot = np.array([
        [-sx * cy * dtx - cx * sy * dty, -cx * sy * dtx - sx * cy * dty],
        [0.0, -sy * dty],
        [cx * cy * dtx - sx * sy * dty, -sx * sy * dtx + cx * cy * dty],
    ])
    mc = np.zeros((5, 5))
    mc[:3, :3] = (big_m + m) * np.eye(3)
    mc[:3, 3:] = m * l * b
    mc[3:, :3] = m * l * b.T
    mc[3, 3] = m * l * l * cy * cy
    mc[4, 4] = m * l * l
    vc = np.zeros((5, 5))
    vc[:3, 3:] = m * l * b_dot
    # Christoffel symbols of the (Theta, Theta) block m l^2 diag(Cy^2, 1):
    # c_xx = -m l^2 Cy Sy dty, c_xy = -m l^2 Cy Sy dtx, c_yx = m l^2 Cy Sy dtx, c_yy = 0
    vc[3, 3] = -m * l * l * cy * sy * dty
    vc[3, 4] = -m * l * l * cy * sy * dtx
    vc[4, 3] = m * l * l * cy * sy * dtx
    gvec = np.array([0.0, 0.0, (big_m + m) * g, m * g * l * sx * cy, m * g * l * cx * sy])
    return mc, vc, gvec


def total_energy(vehicle: VehicleParams, state: PlantState) -> float:
    """Kinetic + potential energy of multirotor and payload, plus rotational energy [J]."""
    big_m, m, l, g = (vehicle.mass_quad_kg, vehicle.mass_payload_kg, vehicle.cable_length_m,
                      vehicle.gravity_m_s2)
    v_p = state.velocity + l * np.array(payload_offset_rate(state.swing, state.swing_rate))
    z_p = state.position[2] + l * payload_offset(state.swing)[2]
    omega = state.angular_velocity
    return float(0.5 * big_m * state.velocity @ state.velocity + 0.5 * m * v_p @ v_p
                 + big_m * g * state.position[2] + m * g * z_p
                 + 0.5 * omega @ vehicle.inertia @ omega)


class Plant:
    """The system integrated with RK4 substeps of at most :data:`MAX_SUBSTEP_S`.

    The attitude is integrated as a unit quaternion and renormalised after every substep, so R
    stays on SO(3) to machine precision.
    """

    def __init__(self, vehicle: VehicleParams, state: PlantState | None = None) -> None:
        self.vehicle = vehicle
        self._consts = plant_constants(vehicle)
        self._y: tuple[float, ...] = ()
        self.time_s = 0.0
        self.reset(state if state is not None else PlantState())

    def reset(self, state: PlantState, time_s: float = 0.0) -> None:
        """Set the state (and clock)."""
        q = rot_to_quat(np.asarray(state.rotation, dtype=float))
        self._y = (*map(float, state.position), *map(float, state.velocity),
                   *map(float, state.swing), *map(float, state.swing_rate),
                   *map(float, q), *map(float, state.angular_velocity))
        self.time_s = time_s

    @property
    def state(self) -> PlantState:
        """The current :class:`PlantState` (a fresh copy)."""
        y = self._y
        return PlantState(position=np.array(y[0:3]), velocity=np.array(y[3:6]),
                          swing=np.array(y[6:8]), swing_rate=np.array(y[8:10]),
                          rotation=quat_to_rot(np.array(y[10:14])),
                          angular_velocity=np.array(y[14:17]))

    @property
    def payload_position(self) -> np.ndarray:
        """gamma_p = gamma + l [Sx Cy, Sy, -Cx Cy] in world [m]."""
        y = self._y
        return vec3.array(vec3.axpy(self.vehicle.cable_length_m, payload_offset(y[6:8]),
                                    (y[0], y[1], y[2])))

    def accelerations(self, thrust: float, torque: np.ndarray,
                      force_disturbance_world: np.ndarray | None = None,
                      torque_disturbance_body: np.ndarray | None = None) -> np.ndarray:
        """(gamma'', Theta'', Omega') at the current state, shape (8,)."""
        d = self._disturbances(force_disturbance_world, torque_disturbance_body)
        dy = plant_deriv(self._consts, self._y, self._y, 0.0,
                         (float(thrust), *map(float, torque), *d))
        return np.array(dy[3:6] + dy[8:10] + dy[14:17])

    def step(self, thrust: float, torque: np.ndarray, dt: float, *,
             force_disturbance_world: np.ndarray | None = None,
             torque_disturbance_body: np.ndarray | None = None) -> PlantState:
        """Advance by ``dt`` [s] with the applied wrench held constant.

        Args:
            thrust: f [N] along body +z, the thrust the rotors actually produce.
            torque: tau (3,) [N m] in the body frame, actually produced.
            dt: duration [s], split into RK4 substeps of at most 1 ms.
            force_disturbance_world: optional extra force [d_x, d_y, d_z] (world, N) of (4)-(6).
            torque_disturbance_body: optional extra torque tau_dis (body, N m) of (3).
        """
        if not dt > 0.0 or not math.isfinite(dt):
            raise ValueError(f'dt must be a positive finite duration, got {dt}')
        u = (float(thrust), *map(float, torque),
             *self._disturbances(force_disturbance_world, torque_disturbance_body))
        y = rk4_advance(self._consts, self._y, u, dt)
        if not all(map(math.isfinite, y)):
            raise FloatingPointError('plant state became non-finite')
        self._y = y
        self.time_s += dt
        return self.state

    @staticmethod
    def _disturbances(force: np.ndarray | None, torque: np.ndarray | None) -> tuple[float, ...]:
        f = (0.0, 0.0, 0.0) if force is None else tuple(map(float, force))
        t = (0.0, 0.0, 0.0) if torque is None else tuple(map(float, torque))
        return f + t


def plant_constants(vehicle: VehicleParams) -> tuple[float, ...]:
    """The constants :func:`plant_deriv` takes: (M, m, l, g, M+m, m l, m l^2, J (9), J^-1 (9))."""
    big_m, m = vehicle.mass_quad_kg, vehicle.mass_payload_kg
    l, g = vehicle.cable_length_m, vehicle.gravity_m_s2  # noqa: E741
    j = vehicle.inertia
    return (big_m, m, l, g, big_m + m, m * l, m * l * l,
            *(float(v) for v in j.ravel()), *(float(v) for v in np.linalg.inv(j).ravel()))


@jitable(inline=True)
def plant_deriv(c: tuple[float, ...], y: tuple[float, ...], k: tuple[float, ...], h: float,
                u: tuple[float, ...]) -> tuple[float, ...]:
    """The state derivative of (1)-(8) at the RK4 stage y + h k (h = 0: at y; positions unused).

    y = (gamma (3), gamma' (3), Theta (2), Theta' (2), q (w, x, y, z), Omega (3)); c of
    :func:`plant_constants`; u = (f, tau (3), F_dis world (3), tau_dis body (3)).
    """
    (big_m, m, l, g, mt, mlh, ml2, j0, j1, j2, j3, j4, j5, j6, j7, j8, i0, i1, i2, i3, i4, i5, i6,
     i7, i8) = c  # noqa: E741 (paper symbols)
    f, t1, t2, t3, dx, dy, dz, e1, e2, e3 = u
    (_, _, _, vx, vy, vz, thx, thy, dtx, dty, qw, qx, qy, qz, w1, w2, w3) = y
    (_, _, _, kvx, kvy, kvz, kthx, kthy, kdtx, kdty, kqw, kqx, kqy, kqz, kw1, kw2,
     kw3) = k
    vx += h * kvx
    vy += h * kvy
    vz += h * kvz
    thx += h * kthx
    thy += h * kthy
    dtx += h * kdtx
    dty += h * kdty
    qw += h * kqw
    qx += h * kqx
    qy += h * kqy
    qz += h * kqz
    w1 += h * kw1
    w2 += h * kw2
    w3 += h * kw3
    sx, cx = math.sin(thx), math.cos(thx)
    sy, cy = math.sin(thy), math.cos(thy)
    # R e3 from the quaternion
    r13 = 2.0 * (qx * qz + qw * qy)
    r23 = 2.0 * (qy * qz - qw * qx)
    r33 = 1.0 - 2.0 * (qx * qx + qy * qy)
    # centripetal terms of (4)-(6): h = sum d^2 p / dTheta^2 Theta' Theta'
    dtx2, dty2, dtxy = dtx * dtx, dty * dty, 2.0 * dtx * dty
    hx = -(dtx2 + dty2) * sx * cy - dtxy * cx * sy
    hy = -dty2 * sy
    hz = (dtx2 + dty2) * cx * cy - dtxy * sx * sy
    # right-hand side r = u + F - V q' - G
    rx = f * r13 + dx - mlh * hx
    ry = f * r23 + dy - mlh * hy
    rz = f * r33 + dz - mlh * hz - mt * g
    rtx = 2.0 * ml2 * cy * sy * dtx * dty - m * g * l * sx * cy  # (7)
    rty = -ml2 * cy * sy * dtx2 - m * g * l * cx * sy  # (8)
    # Schur complement of the (M+m) I3 block: (m l^2 - m^2 l^2/(M+m)) D Theta'' = ...
    b1r = cx * cy * rx + sx * cy * rz
    b2r = -sx * sy * rx + cy * ry + cx * sy * rz
    scale = mt / (big_m * ml2)
    ddtx = (rtx - mlh * b1r / mt) * scale / (cy * cy)
    ddty = (rty - mlh * b2r / mt) * scale
    ax = (rx - mlh * (cx * cy * ddtx - sx * sy * ddty)) / mt
    ay = (ry - mlh * (cy * ddty)) / mt
    az = (rz - mlh * (sx * cy * ddtx + cx * sy * ddty)) / mt
    # (2): quaternion kinematics q' = 1/2 q (x) [0, Omega]
    dqw = -0.5 * (qx * w1 + qy * w2 + qz * w3)
    dqx = 0.5 * (qw * w1 + qy * w3 - qz * w2)
    dqy = 0.5 * (qw * w2 + qz * w1 - qx * w3)
    dqz = 0.5 * (qw * w3 + qx * w2 - qy * w1)
    # (3): J Omega' = tau + tau_dis - Omega x J Omega
    jw1 = j0 * w1 + j1 * w2 + j2 * w3
    jw2 = j3 * w1 + j4 * w2 + j5 * w3
    jw3 = j6 * w1 + j7 * w2 + j8 * w3
    m1 = t1 + e1 - (w2 * jw3 - w3 * jw2)
    m2 = t2 + e2 - (w3 * jw1 - w1 * jw3)
    m3 = t3 + e3 - (w1 * jw2 - w2 * jw1)
    return (vx, vy, vz, ax, ay, az, dtx, dty, ddtx, ddty, dqw, dqx, dqy, dqz,
            i0 * m1 + i1 * m2 + i2 * m3, i3 * m1 + i4 * m2 + i5 * m3, i6 * m1 + i7 * m2 + i8 * m3)


@jitable
def rk4_advance(c: tuple[float, ...], y: tuple[float, ...], u: tuple[float, ...], dt: float
                ) -> tuple[float, ...]:
    """y after ``dt`` [s] of :func:`plant_deriv` with u held, RK4 substeps of at most 1 ms.

    The quaternion is renormalised after every substep.
    """
    n = max(1, math.ceil(dt / MAX_SUBSTEP_S - 1e-9))
    h = dt / n
    h6 = h / 6.0
    for _ in range(n):
        k1 = plant_deriv(c, y, y, 0.0, u)
        k2 = plant_deriv(c, y, k1, 0.5 * h, u)
        k3 = plant_deriv(c, y, k2, 0.5 * h, u)
        k4 = plant_deriv(c, y, k3, h, u)
        y = _rk4_combine(y, k1, k2, k3, k4, h6)
    return y


@jitable(inline=True)
def _rk4_combine(y: tuple[float, ...], k1: tuple[float, ...], k2: tuple[float, ...],
                 k3: tuple[float, ...], k4: tuple[float, ...], h6: float) -> tuple[float, ...]:
    """y + h/6 (k1 + 2 k2 + 2 k3 + k4), quaternion renormalised."""
    (a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, a12, a13, a14, a15, a16) = y
    return _renormalised(
        a0 + h6 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]),
        a1 + h6 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]),
        a2 + h6 * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2]),
        a3 + h6 * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3]),
        a4 + h6 * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4]),
        a5 + h6 * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5]),
        a6 + h6 * (k1[6] + 2.0 * (k2[6] + k3[6]) + k4[6]),
        a7 + h6 * (k1[7] + 2.0 * (k2[7] + k3[7]) + k4[7]),
        a8 + h6 * (k1[8] + 2.0 * (k2[8] + k3[8]) + k4[8]),
        a9 + h6 * (k1[9] + 2.0 * (k2[9] + k3[9]) + k4[9]),
        a10 + h6 * (k1[10] + 2.0 * (k2[10] + k3[10]) + k4[10]),
        a11 + h6 * (k1[11] + 2.0 * (k2[11] + k3[11]) + k4[11]),
        a12 + h6 * (k1[12] + 2.0 * (k2[12] + k3[12]) + k4[12]),
        a13 + h6 * (k1[13] + 2.0 * (k2[13] + k3[13]) + k4[13]),
        a14 + h6 * (k1[14] + 2.0 * (k2[14] + k3[14]) + k4[14]),
        a15 + h6 * (k1[15] + 2.0 * (k2[15] + k3[15]) + k4[15]),
        a16 + h6 * (k1[16] + 2.0 * (k2[16] + k3[16]) + k4[16]))


@jitable(inline=True)
def _renormalised(a0: float, a1: float, a2: float, a3: float, a4: float, a5: float, a6: float,
                  a7: float, a8: float, a9: float, qw: float, qx: float, qy: float, qz: float,
                  a14: float, a15: float, a16: float) -> tuple[float, ...]:
    """The state with its quaternion scaled back to unit length."""
    qn = 1.0 / math.sqrt(qw ** 2 + qx ** 2 + qy ** 2 + qz ** 2)
    return (a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, qw * qn, qx * qn, qy * qn, qz * qn, a14,
            a15, a16)
