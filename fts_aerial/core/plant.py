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

__all__ = ['PlantState', 'StateFloats', 'Plant', 'GroundParams', 'outer_loop_matrices',
           'payload_offset', 'payload_offset_rate', 'total_energy', 'MAX_SUBSTEP_S',
           'plant_constants', 'ground_constants', 'plant_deriv', 'rk4_advance', 'swing_angles',
           'cable_tension', 'payload_state', 'hybrid_advance',
           'hybrid_energy', 'with_cable_direction', 'CABLE_MODES', 'VEHICLE_MODES', 'EVENTS',
           'W_LENGTH', 'W_TOUCHDOWN', 'W_ON_FLOOR_S']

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


@dataclass(frozen=True)
class GroundParams:
    """The floor of the hybrid plant (a scenario's ``ground`` mapping).

    Attributes:
        floor_z_m: height of the floor in world ENU [m]; the payload rests on it.
        vehicle_contact_height_m: height of the vehicle's centre of mass above the floor when it
            stands on its landing gear [m].
        crash_speed_m_s: a touchdown faster than this (downwards) is a crash [m/s].
        crash_tilt_rad: a touchdown tilted more than this from upright is a crash [rad].
        payload_friction: Coulomb friction coefficient mu between payload and floor.
        payload_lift_speed_m_s: a jerk of the cable that would lift a resting payload slower
            than this leaves it on the floor, the cable taut (a stand-in for the cable's
            stretch) [m/s].
    """

    floor_z_m: float = 0.0
    vehicle_contact_height_m: float = 0.1
    crash_speed_m_s: float = 1.0
    crash_tilt_rad: float = math.radians(30.0)
    payload_friction: float = 0.5
    payload_lift_speed_m_s: float = 0.25


def ground_constants(ground: GroundParams | None) -> tuple[float, ...]:
    """The floor's constants as :func:`hybrid_advance` takes them; None: no floor.

    (floor on, floor z, contact height, crash speed, cos crash tilt, mu, lift speed); without a
    floor the vehicle flies in free space, as the paper's.
    """
    g = ground if ground is not None else GroundParams()
    return (1.0 if ground is not None else 0.0, g.floor_z_m, g.vehicle_contact_height_m,
            g.crash_speed_m_s, math.cos(g.crash_tilt_rad), g.payload_friction,
            g.payload_lift_speed_m_s)


#: the names of the cable's and the vehicle's modes, and of the switches, as logs print them
CABLE_MODES = ('taut', 'slack', 'resting', 'grounded')
VEHICLE_MODES = ('airborne', 'landed', 'crashed')
EVENTS = ((1, 'cable slack'), (2, 'cable taut'), (4, 'payload on the floor'),
          (8, 'payload lifted off'), (16, 'vehicle landed'), (32, 'vehicle crashed'),
          (64, 'vehicle lifted off'))


class Plant:
    """The hybrid system integrated with substeps of at most :data:`MAX_SUBSTEP_S`.

    Taut cable and flying vehicle: RK4 on (1)-(8). The attitude is integrated as a unit
    quaternion and renormalised after every substep, so R stays on SO(3) to machine precision.
    A slack cable and the floor (``ground``; None: free space) as :func:`hybrid_advance`.
    """

    def __init__(self, vehicle: VehicleParams, state: PlantState | None = None, *,
                 ground: GroundParams | None = None,
                 payload_position_m: Sequence[float] | None = None) -> None:
        self.vehicle = vehicle
        self.ground = ground
        self._consts = plant_constants(vehicle)
        self._ground = ground_constants(ground)
        self._y: tuple[float, ...] = ()
        self._w: tuple[float, ...] = ()
        self._u: tuple[float, ...] = (0.0,) * 13
        self.time_s = 0.0
        #: (time [s], what) of every switch of the cable's or the vehicle's mode
        self.transitions: list[tuple[float, str]] = []
        self.reset(state if state is not None else PlantState(),
                   payload_position_m=payload_position_m)

    def reset(self, state: PlantState, time_s: float = 0.0, *,
              payload_position_m: Sequence[float] | None = None,
              payload_velocity_m_s: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        """Set the state (and clock).

        Without ``payload_position_m`` the cable is taut at ``state.swing``; with it the payload
        is there (world, m), the cable slack: on the floor if it is at the floor's height.
        A vehicle at its contact height above the floor stands on it.

        Raises:
            ValueError: the payload farther than the cable's length, or vehicle or payload
                below the floor.
        """
        q = rot_to_quat(np.asarray(state.rotation, dtype=float))
        y = (*map(float, state.position), *map(float, state.velocity),
             *map(float, state.swing), *map(float, state.swing_rate),
             *map(float, q), *map(float, state.angular_velocity))
        gc = self._ground
        floor_on, floor_z, contact = gc[0] > 0.5, gc[1], gc[2]
        vehicle = VEHICLE_AIRBORNE
        if floor_on and y[2] < floor_z + contact - 1e-9:
            raise ValueError(f'the vehicle at z = {y[2]:.3f} m is below its standing height '
                             f'{floor_z + contact:.3f} m above the floor')
        if floor_on and y[2] <= floor_z + contact + 1e-9:
            vehicle = VEHICLE_LANDED
        l = self.vehicle.cable_length_m  # noqa: E741
        if payload_position_m is None:
            w: tuple[float, ...] = (float(CABLE_TAUT), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                    float(vehicle), 0.0, 0.0, 0.0, 0.0)
            p, _ = payload_state(self._consts, y, w)
            if floor_on and p[2] < floor_z - 1e-9:
                raise ValueError(f'the hanging payload at z = {p[2]:.3f} m is below the floor '
                                 f'({floor_z:.3f} m): give its position on the floor')
        else:
            p = tuple(map(float, payload_position_m))
            d = vec3.sub(p, (y[0], y[1], y[2]))
            if vec3.norm(d) > l + 1e-9:
                raise ValueError(f'the payload is {vec3.norm(d):.3f} m from the vehicle, farther '
                                 f'than the cable ({l:.3f} m)')
            if floor_on and p[2] < floor_z - 1e-9:
                raise ValueError(f'the payload at z = {p[2]:.3f} m is below the floor')
            on_floor = floor_on and p[2] <= floor_z + 1e-9
            v = tuple(map(float, payload_velocity_m_s))
            w = (float(CABLE_RESTING if on_floor else CABLE_FREE), p[0], p[1],
                 floor_z if on_floor else p[2], v[0], v[1], 0.0 if on_floor else v[2],
                 float(vehicle), 0.0, 0.0, 0.0, 0.0)
            y = with_cable_direction(y, d, vec3.sub(v, (y[3], y[4], y[5])))
        self._y, self._w = y, w
        self.time_s = time_s
        self.transitions = []

    @property
    def state(self) -> PlantState:
        """The current :class:`PlantState` (a fresh copy).

        With the cable slack, ``swing`` and ``swing_rate`` are the direction of the cable and
        its rate.
        """
        y = self._y
        return PlantState(position=np.array(y[0:3]), velocity=np.array(y[3:6]),
                          swing=np.array(y[6:8]), swing_rate=np.array(y[8:10]),
                          rotation=quat_to_rot(np.array(y[10:14])),
                          angular_velocity=np.array(y[14:17]))

    @property
    def payload_position(self) -> np.ndarray:
        """gamma_p in world [m]: gamma + l [Sx Cy, Sy, -Cx Cy] while the cable is taut."""
        return np.array(payload_state(self._consts, self._y, self._w)[0])

    @property
    def payload_velocity(self) -> np.ndarray:
        """gamma_p' in world [m/s]."""
        return np.array(payload_state(self._consts, self._y, self._w)[1])

    @property
    def hybrid_state(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(y, w) of :func:`hybrid_advance`: the state as the compiled engine takes it."""
        return self._y, self._w

    @property
    def cable_mode(self) -> str:
        """``taut``, ``slack`` (payload in the air), ``resting`` or ``grounded`` (taut)."""
        return CABLE_MODES[int(self._w[0])]

    @property
    def vehicle_mode(self) -> str:
        """``airborne``, ``landed`` or ``crashed``."""
        return VEHICLE_MODES[int(self._w[7])]

    @property
    def crashed(self) -> bool:
        """Whether the vehicle hit the floor too fast or too tilted (it stays there)."""
        return self._w[7] == VEHICLE_CRASHED

    @property
    def touchdown_velocity(self) -> np.ndarray:
        """gamma' [m/s], world, as the vehicle last met the floor (zeros until it has)."""
        return np.array(self._w[W_TOUCHDOWN:W_TOUCHDOWN + 3])

    def tension(self) -> float:
        """The cable's tension under the last wrench applied [N]; 0 unless taut and hanging."""
        if self._w[0] != CABLE_TAUT:
            return 0.0
        return max(0.0, cable_tension(self._consts, self._y, self._u))

    def energy(self) -> float:
        """Kinetic, potential and rotational energy of vehicle and payload [J]."""
        return hybrid_energy(self._consts, self._y, self._w)

    def momentum(self) -> np.ndarray:
        """M gamma' + m gamma_p' [kg m/s], world."""
        v_p = payload_state(self._consts, self._y, self._w)[1]
        return (self.vehicle.mass_quad_kg * np.array(self._y[3:6])
                + self.vehicle.mass_payload_kg * np.array(v_p))

    def accelerations(self, thrust: float, torque: np.ndarray,
                      force_disturbance_world: np.ndarray | None = None,
                      torque_disturbance_body: np.ndarray | None = None) -> np.ndarray:
        """(gamma'', Theta'', Omega') of the taut model (1)-(8) at the current state, (8,)."""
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
            dt: duration [s], split into substeps of at most 1 ms.
            force_disturbance_world: optional extra force [d_x, d_y, d_z] (world, N) of (4)-(6).
            torque_disturbance_body: optional extra torque tau_dis (body, N m) of (3).
        """
        if not dt > 0.0 or not math.isfinite(dt):
            raise ValueError(f'dt must be a positive finite duration, got {dt}')
        u = (float(thrust), *map(float, torque),
             *self._disturbances(force_disturbance_world, torque_disturbance_body))
        y, w, events = hybrid_advance(self._consts, self._ground, self._y, self._w, u, dt)
        self.commit(y, w, u, dt, events)
        return self.state

    @property
    def last_input(self) -> tuple[float, ...]:
        """u of the last step (:func:`plant_deriv`'s; zeros before the first)."""
        return self._u

    @property
    def constants(self) -> tuple[float, ...]:
        """:func:`plant_constants` of the vehicle."""
        return self._consts

    @property
    def ground_consts(self) -> tuple[float, ...]:
        """:func:`ground_constants` of the floor."""
        return self._ground

    def commit(self, y: tuple[float, ...], w: tuple[float, ...], u: tuple[float, ...],
               dt: float, events: int) -> None:
        """Take the state (y, w) reached ``dt`` [s] later under u, with its switches.

        Raises:
            FloatingPointError: the state is not finite (kept as it was).
        """
        if not all(map(math.isfinite, y)) or not all(map(math.isfinite, w)):
            raise FloatingPointError('plant state became non-finite')
        self._y, self._w, self._u = y, w, u
        self.time_s += dt
        if events:
            self.transitions.extend((self.time_s, name) for bit, name in EVENTS if events & bit)

    @staticmethod
    def _disturbances(force: np.ndarray | None, torque: np.ndarray | None) -> tuple[float, ...]:
        """u's F_dis (world), tau_dis (body) and payload force (none here; world.py's)."""
        f = (0.0, 0.0, 0.0) if force is None else tuple(map(float, force))
        t = (0.0, 0.0, 0.0) if torque is None else tuple(map(float, torque))
        return f + t + (0.0, 0.0, 0.0)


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
    :func:`plant_constants`; u = (f, tau (3), F_dis world (3), tau_dis body (3), F_p (3)),
    F_p a force on the payload (world, N; its drag), whose generalised force of (1) is
    J_p^T F_p = (F_p, l B^T F_p) with gamma_p = gamma + l p(Theta).
    """
    big_m, m, l, g, mt, mlh, ml2 = c[0], c[1], c[2], c[3], c[4], c[5], c[6]  # noqa: E741
    f, t1, t2, t3, dx, dy, dz, e1, e2, e3, px, py, pz = u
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
    rx = f * r13 + dx + px - mlh * hx
    ry = f * r23 + dy + py - mlh * hy
    rz = f * r33 + dz + pz - mlh * hz - mt * g
    rtx = 2.0 * ml2 * cy * sy * dtx * dty - m * g * l * sx * cy \
        + l * (cx * cy * px + sx * cy * pz)  # (7)
    rty = -ml2 * cy * sy * dtx2 - m * g * l * cx * sy \
        + l * (-sx * sy * px + cy * py + cx * sy * pz)  # (8)
    # Schur complement of the (M+m) I3 block: (m l^2 - m^2 l^2/(M+m)) D Theta'' = ...
    b1r = cx * cy * rx + sx * cy * rz
    b2r = -sx * sy * rx + cy * ry + cx * sy * rz
    scale = mt / (big_m * ml2)
    ddtx = (rtx - mlh * b1r / mt) * scale / (cy * cy)
    ddty = (rty - mlh * b2r / mt) * scale
    ax = (rx - mlh * (cx * cy * ddtx - sx * sy * ddty)) / mt
    ay = (ry - mlh * (cy * ddty)) / mt
    az = (rz - mlh * (sx * cy * ddtx + cx * sy * ddty)) / mt
    dqw, dqx, dqy, dqz, dw1, dw2, dw3 = _rotation_deriv(c, qw, qx, qy, qz, w1, w2, w3,
                                                        t1 + e1, t2 + e2, t3 + e3)
    return (vx, vy, vz, ax, ay, az, dtx, dty, ddtx, ddty, dqw, dqx, dqy, dqz, dw1, dw2, dw3)


@jitable(inline=True)
def _rotation_deriv(c: tuple[float, ...], qw: float, qx: float, qy: float, qz: float, w1: float,
                    w2: float, w3: float, m1: float, m2: float, m3: float
                    ) -> tuple[float, float, float, float, float, float, float]:
    """(q', Omega') of (2)-(3) under the body torque tau + tau_dis = (m1, m2, m3) [N m]."""
    j0, j1, j2, j3, j4, j5, j6, j7, j8 = c[7], c[8], c[9], c[10], c[11], c[12], c[13], c[14], \
        c[15]
    i0, i1, i2, i3, i4, i5, i6, i7, i8 = c[16], c[17], c[18], c[19], c[20], c[21], c[22], \
        c[23], c[24]
    # (2): quaternion kinematics q' = 1/2 q (x) [0, Omega]
    dqw = -0.5 * (qx * w1 + qy * w2 + qz * w3)
    dqx = 0.5 * (qw * w1 + qy * w3 - qz * w2)
    dqy = 0.5 * (qw * w2 + qz * w1 - qx * w3)
    dqz = 0.5 * (qw * w3 + qx * w2 - qy * w1)
    # (3): J Omega' = tau + tau_dis - Omega x J Omega
    jw1 = j0 * w1 + j1 * w2 + j2 * w3
    jw2 = j3 * w1 + j4 * w2 + j5 * w3
    jw3 = j6 * w1 + j7 * w2 + j8 * w3
    m1 = m1 - (w2 * jw3 - w3 * jw2)
    m2 = m2 - (w3 * jw1 - w1 * jw3)
    m3 = m3 - (w1 * jw2 - w2 * jw1)
    return (dqw, dqx, dqy, dqz, i0 * m1 + i1 * m2 + i2 * m3, i3 * m1 + i4 * m2 + i5 * m3,
            i6 * m1 + i7 * m2 + i8 * m3)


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


# -- the hybrid plant: a cable that can go slack, a floor ----------------------------------------
#
# The paper's model (1)-(8) holds while the cable is taut (its Remark 1). Beyond it the payload is
# a point mass: in free fall, or resting on the floor. The hybrid state is y (the 17 floats above)
# and w = (cable mode, payload position (3) [m], payload velocity (3) [m/s], vehicle mode, the
# vehicle's velocity gamma' as it last met the floor (3) [m/s], the time it has stood on the floor
# since [s]), world ENU. In CABLE_TAUT y alone is the state (w's payload entries are stale); in
# the other modes the payload is w's, and y's Theta, Theta' are kept as the direction of the
# cable and the rate of that direction, for the logs. The touchdown's entries are a record (the
# impact a crash reports), not dynamics: they are zeros until the vehicle first meets the floor.

#: cable modes (w[0]): taut, payload hanging (the paper's model); slack, payload in the air;
#: slack, payload on the floor; taut, payload on the floor (pulled, not lifted)
CABLE_TAUT, CABLE_FREE, CABLE_RESTING, CABLE_GROUNDED = 0, 1, 2, 3
#: vehicle modes (w[7]): flying; resting on the floor; crashed into it (frozen there)
VEHICLE_AIRBORNE, VEHICLE_LANDED, VEHICLE_CRASHED = 0, 1, 2
#: bits of the events :func:`hybrid_advance` reports
EVENT_SLACK, EVENT_TAUT, EVENT_PAYLOAD_DOWN, EVENT_PAYLOAD_UP = 1, 2, 4, 8
EVENT_LANDED, EVENT_CRASHED, EVENT_LIFTOFF = 16, 32, 64
#: the length of w; the index of its touchdown velocity (3 entries) and of its time on the floor
W_LENGTH, W_TOUCHDOWN, W_ON_FLOOR_S = 12, 8, 11


@jitable
def _modes(w: tuple[float, ...], cable: float, px: float, py: float, pz: float, vx: float,
           vy: float, vz: float, vehicle: float) -> tuple[float, ...]:
    """w with this cable mode, payload position and velocity and vehicle mode; touchdown kept."""
    return (cable, px, py, pz, vx, vy, vz, vehicle, w[8], w[9], w[10], w[11])


@jitable
def cable_tension(c: tuple[float, ...], y: tuple[float, ...], u: tuple[float, ...]) -> float:
    """T [N], the taut cable's tension at y under u (:func:`plant_deriv`'s arguments).

    From the payload's m a_p = -m g e3 - T p and the vehicle's M gamma'' = F - M g e3 + T p
    with F = f R e3 + F_dis, and p . p'' = -|p'|^2 of the unit offset p:
    T = M m / (M + m) (l |p'|^2 - F . p / M), with |p'|^2 = Cy^2 thx'^2 + thy'^2
    (B^T B = diag(Cy^2, 1)); a force F_p on the payload (u[10:13]) adds M m / (M + m)
    F_p . p / m. Negative: the cable cannot hold, it goes slack.
    """
    big_m, m, l = c[0], c[1], c[2]  # noqa: E741
    sx, cx = math.sin(y[6]), math.cos(y[6])
    sy, cy = math.sin(y[7]), math.cos(y[7])
    qw, qx, qy, qz = y[10], y[11], y[12], y[13]
    f = u[0]
    fx = f * 2.0 * (qx * qz + qw * qy) + u[4]
    fy = f * 2.0 * (qy * qz - qw * qx) + u[5]
    fz = f * (1.0 - 2.0 * (qx * qx + qy * qy)) + u[6]
    rate2 = cy * cy * y[8] * y[8] + y[9] * y[9]
    f_along = fx * sx * cy + fy * sy - fz * cx * cy
    p_along = u[10] * sx * cy + u[11] * sy - u[12] * cx * cy
    return big_m * m / (big_m + m) * (l * rate2 - f_along / big_m + p_along / m)


@jitable
def payload_state(c: tuple[float, ...], y: tuple[float, ...], w: tuple[float, ...]
                  ) -> tuple[Vec3, Vec3]:
    """(gamma_p [m], gamma_p' [m/s]) in world ENU, in every cable mode."""
    if w[0] != CABLE_TAUT:
        return (w[1], w[2], w[3]), (w[4], w[5], w[6])
    l = c[2]  # noqa: E741
    p = payload_offset((y[6], y[7]))
    dp = payload_offset_rate((y[6], y[7]), (y[8], y[9]))
    return ((y[0] + l * p[0], y[1] + l * p[1], y[2] + l * p[2]),
            (y[3] + l * dp[0], y[4] + l * dp[1], y[5] + l * dp[2]))


@jitable
def with_cable_direction(y: tuple[float, ...], d: Vec3, d_rate: Vec3) -> tuple[float, ...]:
    """y with Theta, Theta' of the offset d = gamma_p - gamma [m] and its rate d' [m/s].

    Theta = :func:`swing_angles` (d); Theta' = diag(1/Cy^2, 1) B^T d' / |d|, the least-squares
    inverse of d' = |d| B Theta' (exact for a d' normal to d, as a taut cable's is).
    """
    length = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    if length < 1e-9:  # payload at the vehicle: no direction, the last one stays
        return y
    thx, thy = swing_angles(d, length)
    sx, cx = math.sin(thx), math.cos(thx)
    sy, cy = math.sin(thy), math.cos(thy)
    b1 = cx * cy * d_rate[0] + sx * cy * d_rate[2]
    b2 = -sx * sy * d_rate[0] + cy * d_rate[1] + cx * sy * d_rate[2]
    rate_x = b1 / (length * cy * cy) if cy * cy > 1e-12 else 0.0
    return (y[0], y[1], y[2], y[3], y[4], y[5], thx, thy, rate_x, b2 / length, y[10], y[11],
            y[12], y[13], y[14], y[15], y[16])


@jitable(inline=True)
def _body_deriv(c: tuple[float, ...], y: tuple[float, ...], k: tuple[float, ...], h: float,
                u: tuple[float, ...], pull: Vec3) -> tuple[float, ...]:
    """The vehicle alone, (2)-(3) and M gamma'' = f R e3 + F_dis - M g e3 + pull, at y + h k.

    ``pull``: the cable's force on the vehicle (world, N), held; Theta's slots do not move.
    """
    big_m, g = c[0], c[3]
    vx, vy, vz = y[3] + h * k[3], y[4] + h * k[4], y[5] + h * k[5]
    qw, qx, qy, qz = y[10] + h * k[10], y[11] + h * k[11], y[12] + h * k[12], y[13] + h * k[13]
    w1, w2, w3 = y[14] + h * k[14], y[15] + h * k[15], y[16] + h * k[16]
    f = u[0]
    ax = (f * 2.0 * (qx * qz + qw * qy) + u[4] + pull[0]) / big_m
    ay = (f * 2.0 * (qy * qz - qw * qx) + u[5] + pull[1]) / big_m
    az = (f * (1.0 - 2.0 * (qx * qx + qy * qy)) + u[6] + pull[2]) / big_m - g
    dqw, dqx, dqy, dqz, dw1, dw2, dw3 = _rotation_deriv(c, qw, qx, qy, qz, w1, w2, w3,
                                                        u[1] + u[7], u[2] + u[8], u[3] + u[9])
    return (vx, vy, vz, ax, ay, az, 0.0, 0.0, 0.0, 0.0, dqw, dqx, dqy, dqz, dw1, dw2, dw3)


@jitable
def _body_rk4(c: tuple[float, ...], y: tuple[float, ...], u: tuple[float, ...], pull: Vec3,
              h: float) -> tuple[float, ...]:
    """One RK4 substep of :func:`_body_deriv`, quaternion renormalised."""
    k1 = _body_deriv(c, y, y, 0.0, u, pull)
    k2 = _body_deriv(c, y, k1, 0.5 * h, u, pull)
    k3 = _body_deriv(c, y, k2, 0.5 * h, u, pull)
    k4 = _body_deriv(c, y, k3, h, u, pull)
    return _rk4_combine(y, k1, k2, k3, k4, h / 6.0)


@jitable
def _to_cartesian(c: tuple[float, ...], y: tuple[float, ...], w: tuple[float, ...],
                  mode: float) -> tuple[float, ...]:
    """w in cable mode ``mode`` with the payload of the taut state y."""
    p, v = payload_state(c, y, w)
    return _modes(w, mode, p[0], p[1], p[2], v[0], v[1], v[2], w[7])


@jitable
def _vehicle_moves(c: tuple[float, ...], y: tuple[float, ...], w: tuple[float, ...],
                   u: tuple[float, ...], pull_z: float) -> bool:
    """Whether the vehicle flies this substep: airborne, or landed with more lift than weight."""
    if w[7] == VEHICLE_AIRBORNE:
        return True
    if w[7] == VEHICLE_CRASHED:
        return False
    qx, qy = y[11], y[12]
    lift = u[0] * (1.0 - 2.0 * (qx * qx + qy * qy)) + u[6] + pull_z
    return lift > c[0] * c[3]


@jitable
def _touchdown(gc: tuple[float, ...], y: tuple[float, ...], w: tuple[float, ...]
               ) -> tuple[tuple[float, ...], tuple[float, ...], int]:
    """The vehicle meets the floor: landed (slow, upright, levelled at its yaw) or crashed.

    Either way it rests on the floor with no velocity (a crash is not integrated through it);
    w records its velocity gamma' as it met the floor (the end of the substep whose step took
    it below its contact height, the switch's own resolution) and starts its time on the floor.
    """
    qw, qx, qy, qz = y[10], y[11], y[12], y[13]
    upright = 1.0 - 2.0 * (qx * qx + qy * qy)
    z = gc[1] + gc[2]
    if -y[5] > gc[3] or upright < gc[4]:
        w = (w[0], w[1], w[2], w[3], w[4], w[5], w[6], float(VEHICLE_CRASHED), y[3], y[4], y[5],
             0.0)
        y = (y[0], y[1], z, 0.0, 0.0, 0.0, y[6], y[7], y[8], y[9], qw, qx, qy, qz, 0.0, 0.0,
             0.0)
        return y, w, EVENT_CRASHED
    w = (w[0], w[1], w[2], w[3], w[4], w[5], w[6], float(VEHICLE_LANDED), y[3], y[4], y[5], 0.0)
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    y = (y[0], y[1], z, 0.0, 0.0, 0.0, y[6], y[7], y[8], y[9], math.cos(0.5 * yaw), 0.0, 0.0,
         math.sin(0.5 * yaw), 0.0, 0.0, 0.0)
    return y, w, EVENT_LANDED


@jitable
def _jerk(c: tuple[float, ...], gc: tuple[float, ...], y: tuple[float, ...],
          w: tuple[float, ...]) -> tuple[tuple[float, ...], tuple[float, ...], int]:
    """The cable comes taut (|gamma_p - gamma| >= l, separating): the inelastic jerk.

    An impulse J along the cable takes out the separation speed s = (gamma_p' - gamma')_r:
    J = s M m / (M + m), gamma' += J/M e_r, gamma_p' -= J/m e_r (momentum kept, energy loss
    1/2 M m / (M + m) s^2). A payload on the floor that this would lift slower than
    ``payload_lift_speed_m_s`` stays there and the vehicle alone loses s (the floor takes the
    rest): taut, payload on the floor. A vehicle on the floor does not move: the payload loses s.
    Else the taut coordinates take over.
    """
    big_m, m, l = c[0], c[1], c[2]  # noqa: E741
    dx, dy, dz = w[1] - y[0], w[2] - y[1], w[3] - y[2]
    dist = math.sqrt(dx * dx + dy * dy + dz * dz)
    ex, ey, ez = dx / dist, dy / dist, dz / dist
    s = (w[4] - y[3]) * ex + (w[5] - y[4]) * ey + (w[6] - y[5]) * ez
    px, py, pz = y[0] + l * ex, y[1] + l * ey, y[2] + l * ez
    if w[7] != VEHICLE_AIRBORNE:
        vpx, vpy, vpz = w[4] - s * ex, w[5] - s * ey, w[6] - s * ez
        if w[0] == CABLE_RESTING and vpz < 0.0:
            vpz = 0.0
        return y, _modes(w, w[0], w[1], w[2], w[3], vpx, vpy, vpz, w[7]), 0
    j = s * big_m * m / (big_m + m)
    vpz = w[6] - j / m * ez
    if w[0] == CABLE_RESTING and vpz < gc[6]:
        y = (y[0], y[1], y[2], y[3] + s * ex, y[4] + s * ey, y[5] + s * ez, y[6], y[7], y[8],
             y[9], y[10], y[11], y[12], y[13], y[14], y[15], y[16])
        return y, _modes(w, float(CABLE_GROUNDED), w[1], w[2], gc[1], w[4], w[5], 0.0, w[7]), \
            EVENT_TAUT
    y = (y[0], y[1], y[2], y[3] + j / big_m * ex, y[4] + j / big_m * ey, y[5] + j / big_m * ez,
         y[6], y[7], y[8], y[9], y[10], y[11], y[12], y[13], y[14], y[15], y[16])
    vpx, vpy = w[4] - j / m * ex, w[5] - j / m * ey
    y = with_cable_direction(y, (px - y[0], py - y[1], pz - y[2]),
                             (vpx - y[3], vpy - y[4], vpz - y[5]))
    events = EVENT_TAUT
    if w[0] == CABLE_RESTING:
        events |= EVENT_PAYLOAD_UP
    return y, _modes(w, float(CABLE_TAUT), px, py, pz, vpx, vpy, vpz, w[7]), events


@jitable
def _grounded_pull(c: tuple[float, ...], gc: tuple[float, ...], y: tuple[float, ...],
                   w: tuple[float, ...], u: tuple[float, ...]
                   ) -> tuple[float, float, float, float, float]:
    """Taut cable, payload on the floor: (T [N], normal force N [N], sliding a_p (x, y), slide).

    The payload sticks (Coulomb friction, coefficient mu) while the cable's horizontal pull
    T |e_h| is at most mu N, N = m g + T e_z; else it slides with friction mu N against its
    motion. T keeps |gamma_p - gamma| = l: e . (gamma_p'' - gamma'') = -|d'|^2 / l with the
    vehicle's M gamma'' = F - M g e3 + T e (F = f R e3 + F_dis) and the payload's
    m a_h = -T e_h - mu N s_h, which is linear in T.
    """
    big_m, m, l, g = c[0], c[1], c[2], c[3]  # noqa: E741
    mu = gc[5]
    dx, dy, dz = w[1] - y[0], w[2] - y[1], w[3] - y[2]
    dist = math.sqrt(dx * dx + dy * dy + dz * dz)
    ex, ey, ez = dx / dist, dy / dist, dz / dist
    qw, qx, qy, qz = y[10], y[11], y[12], y[13]
    f = u[0]
    fx = f * 2.0 * (qx * qz + qw * qy) + u[4]
    fy = f * 2.0 * (qy * qz - qw * qx) + u[5]
    fz = f * (1.0 - 2.0 * (qx * qx + qy * qy)) + u[6]
    rx, ry, rz = w[4] - y[3], w[5] - y[4], w[6] - y[5]
    rate2 = rx * rx + ry * ry + rz * rz
    f_along = (fx * ex + fy * ey + fz * ez) / big_m - g * ez
    speed = math.sqrt(w[4] * w[4] + w[5] * w[5])
    if speed < 1e-9:  # at rest: does friction hold it?
        t = big_m * (rate2 / l - f_along)
        n = m * g + t * ez
        pull = t * math.sqrt(ex * ex + ey * ey)
        if t < 0.0 or n <= 0.0 or pull <= mu * n:
            return t, n, 0.0, 0.0, 0.0
        sx_, sy_ = -ex / math.sqrt(ex * ex + ey * ey), -ey / math.sqrt(ex * ex + ey * ey)
    else:
        sx_, sy_ = w[4] / speed, w[5] / speed
    eh = ex * sx_ + ey * sy_
    t = (rate2 / l - mu * g * eh - f_along) / ((ex * ex + ey * ey) / m + mu * ez * eh / m
                                               + 1.0 / big_m)
    n = m * g + t * ez
    return t, n, (-t * ex - mu * n * sx_) / m, (-t * ey - mu * n * sy_) / m, 1.0


@jitable(inline=True)
def _taut_substep(c: tuple[float, ...], gc: tuple[float, ...], y: tuple[float, ...],
                  w: tuple[float, ...], u: tuple[float, ...], h: float
                  ) -> tuple[tuple[float, ...], tuple[float, ...], int]:
    """One substep of ``h`` [s] with the cable taut and the vehicle flying (the common case).

    The RK4 substep of :func:`rk4_advance`, then the switches: tension below zero (slack),
    payload below the floor (it lands: its vertical velocity goes), vehicle at the floor
    (:func:`_touchdown`). Returns (y, w, events).
    """
    events = 0
    floor = gc[0] > 0.5
    k1 = plant_deriv(c, y, y, 0.0, u)
    k2 = plant_deriv(c, y, k1, 0.5 * h, u)
    k3 = plant_deriv(c, y, k2, 0.5 * h, u)
    k4 = plant_deriv(c, y, k3, h, u)
    y = _rk4_combine(y, k1, k2, k3, k4, h / 6.0)
    if cable_tension(c, y, u) < 0.0:
        w = _to_cartesian(c, y, w, float(CABLE_FREE))
        events |= EVENT_SLACK
    elif floor and y[2] - c[2] * math.cos(y[6]) * math.cos(y[7]) < gc[1]:
        w = _to_cartesian(c, y, w, float(CABLE_RESTING))
        w = _modes(w, w[0], w[1], w[2], gc[1], w[4], w[5], 0.0, w[7])
        events |= EVENT_PAYLOAD_DOWN | EVENT_SLACK
    if floor and y[2] < gc[1] + gc[2]:
        if w[0] == CABLE_TAUT:
            w = _to_cartesian(c, y, w, float(CABLE_FREE))
            events |= EVENT_SLACK
        y, w, ev = _touchdown(gc, y, w)
        events |= ev
    return y, w, events


@jitable
def _loose_substep(c: tuple[float, ...], gc: tuple[float, ...], y: tuple[float, ...],
                   w: tuple[float, ...], u: tuple[float, ...], h: float
                   ) -> tuple[tuple[float, ...], tuple[float, ...], int]:
    """One substep with the cable slack or grounded, or the vehicle on the floor.

    The vehicle alone by RK4 (with the cable's pull when it is taut on a grounded payload), the
    payload in free fall or sliding to rest on the floor, then the jerk if the cable reached
    its length. Returns (y, w, events).
    """
    events = 0
    floor = gc[0] > 0.5
    if w[7] != VEHICLE_AIRBORNE:  # its time on the floor
        w = (w[0], w[1], w[2], w[3], w[4], w[5], w[6], w[7], w[8], w[9], w[10], w[11] + h)
    mode = w[0]
    if mode == CABLE_TAUT:  # a vehicle on the floor holds no hanging payload
        w = _to_cartesian(c, y, w, float(CABLE_FREE))
        mode = w[0]
        events |= EVENT_SLACK
    l, g = c[2], c[3]  # noqa: E741
    pull = (0.0, 0.0, 0.0)
    ax_p, ay_p, sliding = 0.0, 0.0, 0.0
    if mode == CABLE_GROUNDED:
        t, n, ax_p, ay_p, sliding = _grounded_pull(c, gc, y, w, u)
        # slack once pushing by more than 1 % of the payload's weight (no chatter at T ~ 0)
        if t < -0.01 * c[1] * c[3] or w[7] != VEHICLE_AIRBORNE:
            mode = float(CABLE_RESTING)
            events |= EVENT_SLACK
        elif n <= 0.0:  # the tension lifts it: taut, hanging
            y = with_cable_direction(y, (w[1] - y[0], w[2] - y[1], w[3] - y[2]),
                                     (w[4] - y[3], w[5] - y[4], w[6] - y[5]))
            w = _modes(w, float(CABLE_TAUT), w[1], w[2], w[3], w[4], w[5], w[6], w[7])
            events |= EVENT_PAYLOAD_UP
            return y, w, events
        else:
            dx, dy, dz = w[1] - y[0], w[2] - y[1], w[3] - y[2]
            dist = math.sqrt(dx * dx + dy * dy + dz * dz)
            pull = (t * dx / dist, t * dy / dist, t * dz / dist)
    if _vehicle_moves(c, y, w, u, pull[2]):
        if w[7] == VEHICLE_LANDED:
            w = _modes(w, w[0], w[1], w[2], w[3], w[4], w[5], w[6], float(VEHICLE_AIRBORNE))
            events |= EVENT_LIFTOFF
        y = _body_rk4(c, y, u, pull, h)
    # the payload
    px, py, pz, vx, vy, vz = w[1], w[2], w[3], w[4], w[5], w[6]
    if mode == CABLE_FREE:  # ballistic, with the force u[10:13] on it held (its drag)
        apx, apy, apz = u[10] / c[1], u[11] / c[1], u[12] / c[1] - g
        px, py, pz = px + (vx + 0.5 * apx * h) * h, py + (vy + 0.5 * apy * h) * h, \
            pz + (vz + 0.5 * apz * h) * h
        vx, vy, vz = vx + apx * h, vy + apy * h, vz + apz * h
        if floor and pz < gc[1]:
            pz, vz = gc[1], 0.0
            mode = float(CABLE_RESTING)
            events |= EVENT_PAYLOAD_DOWN
    else:
        speed = math.sqrt(vx * vx + vy * vy)
        if mode == CABLE_RESTING:
            if speed > 0.0:  # sliding to rest under friction mu m g
                ax_p, ay_p, sliding = -gc[5] * g * vx / speed, -gc[5] * g * vy / speed, 1.0
            else:
                sliding = 0.0
        if sliding > 0.5:
            nvx, nvy = vx + ax_p * h, vy + ay_p * h
            if speed > 0.0 and nvx * vx + nvy * vy <= 0.0:  # friction stops it, no reversal
                nvx, nvy = 0.0, 0.0
            px, py = px + 0.5 * (vx + nvx) * h, py + 0.5 * (vy + nvy) * h
            vx, vy = nvx, nvy
        pz, vz = gc[1], 0.0
    w = _modes(w, mode, px, py, pz, vx, vy, vz, w[7])
    # the cable's length: taut on a grounded payload it is kept; else it may come taut
    dx, dy, dz = px - y[0], py - y[1], pz - y[2]
    dist = math.sqrt(dx * dx + dy * dy + dz * dz)
    if mode == CABLE_GROUNDED:
        ex, ey, ez = dx / dist, dy / dist, dz / dist
        s = (vx - y[3]) * ex + (vy - y[4]) * ey + (vz - y[5]) * ez
        y = (px - l * ex, py - l * ey, pz - l * ez, y[3] + s * ex, y[4] + s * ey, y[5] + s * ez,
             y[6], y[7], y[8], y[9], y[10], y[11], y[12], y[13], y[14], y[15], y[16])
    elif dist >= l and (vx - y[3]) * dx + (vy - y[4]) * dy + (vz - y[5]) * dz > 0.0:
        y, w, ev = _jerk(c, gc, y, w)
        events |= ev
        if w[0] == CABLE_TAUT:
            return y, w, events
    if floor and w[7] == VEHICLE_AIRBORNE and y[2] < gc[1] + gc[2]:
        if w[0] == CABLE_GROUNDED:
            w = _modes(w, float(CABLE_RESTING), w[1], w[2], w[3], w[4], w[5], w[6], w[7])
        y, w, ev = _touchdown(gc, y, w)
        events |= ev
    return y, w, events


@jitable
def hybrid_advance(c: tuple[float, ...], gc: tuple[float, ...], y: tuple[float, ...],
                   w: tuple[float, ...], u: tuple[float, ...], dt: float
                   ) -> tuple[tuple[float, ...], tuple[float, ...], int]:
    """(y, w, events) after ``dt`` [s] with u held, substeps of at most 1 ms.

    gc of :func:`ground_constants`; each substep is :func:`_taut_substep` or
    :func:`_loose_substep` by the modes in w.

    While the cable stays taut and the vehicle flies, y is exactly :func:`rk4_advance`'s.
    ``events``: the EVENT_* bits of every switch on the way. Out of the taut mode, y's Theta
    and Theta' are left as the cable's direction and its rate (:func:`with_cable_direction`).
    """
    n = max(1, math.ceil(dt / MAX_SUBSTEP_S - 1e-9))
    h = dt / n
    events = 0
    for _ in range(n):
        if w[0] == CABLE_TAUT and w[7] == VEHICLE_AIRBORNE:  # inline: the 1 kHz common case
            y, w, ev = _taut_substep(c, gc, y, w, u, h)
        else:
            y, w, ev = _loose_substep(c, gc, y, w, u, h)
        events |= ev
    if w[0] != CABLE_TAUT:
        y = with_cable_direction(y, (w[1] - y[0], w[2] - y[1], w[3] - y[2]),
                                 (w[4] - y[3], w[5] - y[4], w[6] - y[5]))
    return y, w, events


@jitable
def hybrid_energy(c: tuple[float, ...], y: tuple[float, ...], w: tuple[float, ...]) -> float:
    """Kinetic and potential energy of vehicle and payload, and rotational energy [J]."""
    big_m, m, g = c[0], c[1], c[3]
    p, v = payload_state(c, y, w)
    w1, w2, w3 = y[14], y[15], y[16]
    rot = (w1 * (c[7] * w1 + c[8] * w2 + c[9] * w3) + w2 * (c[10] * w1 + c[11] * w2 + c[12] * w3)
           + w3 * (c[13] * w1 + c[14] * w2 + c[15] * w3))
    return (0.5 * big_m * (y[3] * y[3] + y[4] * y[4] + y[5] * y[5])
            + 0.5 * m * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
            + big_m * g * y[2] + m * g * p[2] + 0.5 * rot)
