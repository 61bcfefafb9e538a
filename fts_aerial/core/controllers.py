"""The three controllers of the paper behind one interface.

- ``proposed``: enhanced-coupling outer loop (24), (35), (36) with the FTDO estimate a_dis_hat,
  geometric inner loop (37) with tau_dis_hat.
- ``pd_ftdo``: the saturated PD f_c1 = -K_p Tanh(e_gamma) - K_d Tanh(e_gamma') + (M+m) g e3
  - (M+m) a_dis_hat (Sec. IV-A1) with the same inner loop and FTDO.
- ``ec``: the enhanced-coupling law without the FTDO, f_c2 = -K_p Tanh(varsigma)
  - K_d Tanh(varsigma') + (M+m) g e3; the inner loop (37) runs with tau_dis_hat = 0.

All share :class:`GeometricController`: from the outer-loop force f_gamma it builds
r_3d = f_gamma / |f_gamma|, r_2d = r_3d x r_1a / |r_3d x r_1a|, R_d = [r_2d x r_3d, r_2d, r_3d]
(columns, docs/design.md section 5), f = f_gamma^T R e3 (36), Omega_d and Omega_d' by a filtered
backward difference through the SO(3) log map, and tau by (37). The command is passed through the
nominal mixer so that the wrench it reports is one the rotors can produce at their speed limits;
that feasible wrench is what the FTDO takes as the nominal input.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, NamedTuple, Sequence

import numpy as np

from fts_aerial.core import vec3
from fts_aerial.core.damage import Mixer, nominal_feasible
from fts_aerial.core.ftdo import (FtdoMemory, FtdoSettings, ftdo_memory, ftdo_resync,
                                  ftdo_set_input, ftdo_settings, ftdo_step)
from fts_aerial.core.jit import jitable
from fts_aerial.core.params import ControllerGains, VehicleParams
from fts_aerial.core.plant import PlantState, payload_offset, payload_offset_rate
from fts_aerial.core.vec3 import Mat3, Vec3

__all__ = ['ControlOutput', 'ControlStep', 'GeometricController', 'inner_loop_torque',
           'ProposedController', 'PdFtdoController',
           'EnhancedCouplingController', 'CONTROLLERS', 'make_controller', 'desired_rotation',
           'OUTER_LAWS', 'outer_force', 'geometric_step', 'level_hold_step',
           'GeometricSettings', 'ControllerMemory', 'controller_memory', 'controller_resync',
           'controller_step']


@dataclass(frozen=True)
class ControlOutput:
    """One control step.

    Attributes:
        thrust_n: f [N] along body +z (feasible for the nominal rotors).
        torque_nm: tau (3,) [N m], body.
        rotation_desired: R_d, body -> world (3, 3).
        angular_velocity_desired: Omega_d (3,) [rad/s], desired body frame.
        virtual_goal_m: Gamma_d (3,) [m], world; the goal itself for ``pd_ftdo``.
        force_disturbance_hat_n: (M+m) a_dis_hat (3,) [N], world (zero without the FTDO).
        torque_disturbance_hat_nm: tau_dis_hat (3,) [N m], body (zero without the FTDO).
        f_gamma_n: the outer-loop force f_gamma (35) (3,) [N], world.
    """

    thrust_n: float
    torque_nm: np.ndarray
    rotation_desired: np.ndarray
    angular_velocity_desired: np.ndarray
    virtual_goal_m: np.ndarray
    force_disturbance_hat_n: np.ndarray
    torque_disturbance_hat_nm: np.ndarray
    f_gamma_n: np.ndarray

    def is_finite(self) -> bool:
        """Whether every number that goes on the wire is finite."""
        return math.isfinite(self.thrust_n) and vec3.all_finite(
            self.torque_nm.tolist(), self.rotation_desired.ravel().tolist(),
            self.angular_velocity_desired.tolist(), self.virtual_goal_m.tolist(),
            self.force_disturbance_hat_n.tolist(), self.torque_disturbance_hat_nm.tolist())


class ControlStep(NamedTuple):
    """One control step on floats: :class:`ControlOutput`'s fields, frames and units as tuples.

    Vectors are :data:`vec3.Vec3`, ``rotation_desired`` a :data:`vec3.Mat3` (row by row). This is
    what :meth:`GeometricController.step` returns for the live nodes, which pack it straight into
    CDR; :meth:`output` gives the numpy :class:`ControlOutput`.
    """

    thrust_n: float
    torque_nm: Vec3
    rotation_desired: Mat3
    angular_velocity_desired: Vec3
    virtual_goal_m: Vec3
    force_disturbance_hat_n: Vec3
    torque_disturbance_hat_nm: Vec3
    f_gamma_n: Vec3

    def is_finite(self) -> bool:
        """Whether every number that goes on the wire is finite."""
        return vec3.all_finite(self.thrust_n, self.torque_nm, self.rotation_desired,
                               self.angular_velocity_desired, self.virtual_goal_m,
                               self.force_disturbance_hat_n, self.torque_disturbance_hat_nm)

    def output(self) -> ControlOutput:
        """The same step as a :class:`ControlOutput` (numpy arrays)."""
        return ControlOutput(
            thrust_n=self.thrust_n, torque_nm=vec3.array(self.torque_nm),
            rotation_desired=vec3.matrix(self.rotation_desired),
            angular_velocity_desired=vec3.array(self.angular_velocity_desired),
            virtual_goal_m=vec3.array(self.virtual_goal_m),
            force_disturbance_hat_n=vec3.array(self.force_disturbance_hat_n),
            torque_disturbance_hat_nm=vec3.array(self.torque_disturbance_hat_nm),
            f_gamma_n=vec3.array(self.f_gamma_n))


def desired_rotation(f_gamma: np.ndarray, yaw_rad: float) -> np.ndarray:
    """R_d = [r_2d x r_3d, r_2d, r_3d] (columns) with r_3d = f_gamma/|f_gamma|, r_1a at yaw."""
    return vec3.matrix(_desired_rotation(vec3.vec(f_gamma), yaw_rad))


@jitable
def _desired_rotation(f_gamma: Vec3, yaw_rad: float) -> Mat3:
    norm = vec3.norm(f_gamma)
    r3 = vec3.scale(1.0 / norm, f_gamma) if norm > 1e-9 else (0.0, 0.0, 1.0)
    r2 = vec3.cross(r3, (math.cos(yaw_rad), math.sin(yaw_rad), 0.0))
    n2 = vec3.norm(r2)
    if n2 < 1e-6:  # r_3d along r_1a (thrust horizontal): use the perpendicular heading
        r2 = vec3.cross(r3, (-math.sin(yaw_rad), math.cos(yaw_rad), 0.0))
        n2 = vec3.norm(r2)
    r2 = vec3.scale(1.0 / n2, r2)
    r1 = vec3.cross(r2, r3)
    return (r1[0], r2[0], r3[0], r1[1], r2[1], r3[1], r1[2], r2[2], r3[2])


def inner_loop_torque(inertia: np.ndarray, gains: ControllerGains, rotation: np.ndarray,
                      angular_velocity: np.ndarray, rotation_desired: np.ndarray,
                      omega_d: np.ndarray, omega_d_dot: np.ndarray, tau_dis_hat: np.ndarray
                      ) -> np.ndarray:
    """Inner loop (37), in N m, body frame.

    tau = -k_R e_R - k_Omega e_Omega - tau_dis_hat + Omega x J Omega
    - J (sk(Omega) R^T R_d Omega_d - R^T R_d Omega_d').
    """
    return vec3.array(_inner_loop_torque(
        vec3.mat(inertia), gains.k_r, gains.k_omega, vec3.mat(rotation),
        vec3.vec(angular_velocity), vec3.mat(rotation_desired), vec3.vec(omega_d),
        vec3.vec(omega_d_dot), vec3.vec(tau_dis_hat)))


@jitable
def _inner_loop_torque(inertia: Mat3, k_r: float, k_w: float, rotation: Mat3, omega: Vec3,
                       rotation_desired: Mat3, omega_d: Vec3, omega_d_dot: Vec3,
                       tau_dis_hat: Vec3) -> Vec3:
    rt_rd = vec3.matmul_t(rotation, rotation_desired)
    e_r = _attitude_error(rotation, rotation_desired)
    rt_rd_omega_d = vec3.mul(rt_rd, omega_d)
    e_omega = vec3.sub(omega, rt_rd_omega_d)
    gyro = vec3.cross(omega, vec3.mul(inertia, omega))
    ff = vec3.mul(inertia, vec3.sub(vec3.cross(omega, rt_rd_omega_d),
                                    vec3.mul(rt_rd, omega_d_dot)))
    return (-k_r * e_r[0] - k_w * e_omega[0] - tau_dis_hat[0] + gyro[0] - ff[0],
            -k_r * e_r[1] - k_w * e_omega[1] - tau_dis_hat[1] + gyro[1] - ff[1],
            -k_r * e_r[2] - k_w * e_omega[2] - tau_dis_hat[2] + gyro[2] - ff[2])


@jitable
def _attitude_error(r: Mat3, r_d: Mat3) -> Vec3:
    """e_R = 1/2 vex(R_d^T R - R^T R_d) (paper Sec. II-B): the skew part of R_d^T R."""
    return vec3.vex(vec3.matmul_t(r_d, r))


@jitable
def level_hold_step(inertia: Mat3, k_r: float, k_w: float, rotation: Mat3, omega: Vec3,
                    thrust_n: float, tau_dis_hat: Vec3, mixer_inv: tuple[float, ...],
                    mixer_rows: tuple[float, ...], sq_min: float, sq_max: float
                    ) -> tuple[float, Vec3, Mat3]:
    """The failsafe command without a position: level attitude at the current yaw.

    Returns (thrust [N], torque (37) towards R_d = Rz(yaw) with Omega_d = 0 [N m], R_d), the
    wrench nominally feasible; the thrust ``thrust_n`` [N] comes from the caller
    (:func:`~fts_aerial.core.supervisor.supervisor_tick_step`: (M+m)(g - a_dis_hat_z) less the
    descent fraction).
    """
    r_d = vec3.rot_z(vec3.yaw_of(rotation))
    torque = _inner_loop_torque(inertia, k_r, k_w, rotation, omega, r_d, vec3.ZERO, vec3.ZERO,
                                tau_dis_hat)
    f, tau = nominal_feasible(mixer_inv, mixer_rows, sq_min, sq_max, max(thrust_n, 0.0), torque)
    return f, tau, r_d


#: the outer laws of :func:`outer_force` by controller name
OUTER_LAWS = {'proposed': 0, 'pd_ftdo': 1, 'ec': 0}


@jitable
def _saturated_pd(kp: Vec3, kd: Vec3, mass: float, hover_n: float, error: Vec3,
                  error_rate: Vec3, a_dis_hat: Vec3) -> Vec3:
    """-K_p Tanh(error) - K_d Tanh(error_rate) + (M+m) g e3 - (M+m) a_dis_hat [N] world."""
    tanh = math.tanh
    return (-kp[0] * tanh(error[0]) - kd[0] * tanh(error_rate[0]) - mass * a_dis_hat[0] + 0.0,
            -kp[1] * tanh(error[1]) - kd[1] * tanh(error_rate[1]) - mass * a_dis_hat[1] + 0.0,
            -kp[2] * tanh(error[2]) - kd[2] * tanh(error_rate[2]) - mass * a_dis_hat[2]
            + hover_n)


@jitable
def outer_force(law: int, kp: Vec3, kd: Vec3, mass: float, hover_n: float, vartheta: float,
                position: Vec3, velocity: Vec3, swing: tuple[float, float],
                swing_rate: tuple[float, float], goal_m: Vec3, a_dis_hat: Vec3
                ) -> tuple[Vec3, Vec3]:
    """(f_gamma [N] world, Gamma_d [m] world) of an outer law (:data:`OUTER_LAWS`).

    0: enhanced coupling (24), (25), (35); 1: the saturated PD f_c1 on gamma - gamma_d.
    ``hover_n`` is (M+m) g.
    """
    if law == 1:
        return _saturated_pd(kp, kd, mass, hover_n, vec3.sub(position, goal_m), velocity,
                             a_dis_hat), goal_m
    p = payload_offset(swing)
    mu = vec3.scale(vartheta, (p[0], p[1], p[2] + 1.0))  # vartheta [Sx Cy, Sy, 1 - Cx Cy]
    varsigma = vec3.sub(vec3.sub(position, goal_m), mu)  # (24)
    mu_dot = vec3.scale(vartheta, payload_offset_rate(swing, swing_rate))
    varsigma_dot = vec3.sub(velocity, mu_dot)  # (25)
    return _saturated_pd(kp, kd, mass, hover_n, varsigma, varsigma_dot, a_dis_hat), \
        vec3.add(goal_m, mu)  # (35)


@jitable
def _desired_rates(rd_prev: Mat3, r_d: Mat3, omega_d: Vec3, omega_d_dot: Vec3, dt: float,
                   filter_s: float) -> tuple[Vec3, Vec3]:
    """Omega_d = vex(R_d^T R_d') and Omega_d' by filtered backward differences."""
    k = dt / (filter_s + dt)
    new = vec3.low_pass(omega_d, vec3.rotation_rate(rd_prev, r_d, dt), k)
    return new, vec3.low_pass(omega_d_dot, vec3.scale(1.0 / dt, vec3.sub(new, omega_d)), k)


@jitable
def geometric_step(law: int, kp: Vec3, kd: Vec3, mass: float, hover_n: float,
                   vartheta: float, yaw_d: float, k_r: float, k_w: float, filter_s: float,
                   inertia: Mat3, mixer_inv: tuple[float, ...], mixer_rows: tuple[float, ...],
                   sq_min: float, sq_max: float, position: Vec3, velocity: Vec3,
                   rotation: Mat3, omega: Vec3, swing: tuple[float, float],
                   swing_rate: tuple[float, float], goal_m: Vec3, a_dis_hat: Vec3,
                   tau_dis_hat: Vec3, dt: float, has_rd_prev: bool, rd_prev: Mat3,
                   omega_d: Vec3, omega_d_dot: Vec3
                   ) -> tuple[float, Vec3, Mat3, Vec3, Vec3, Vec3, Vec3]:
    """The controller's step after the observer, on floats.

    (36), (37) on the outer force of ``law``: returns (f [N], tau [N m] body, both feasible
    for the nominal rotors; R_d; Omega_d [rad/s]; Omega_d' [rad/s^2]; Gamma_d [m]; f_gamma
    [N]). Without a previous R_d (``has_rd_prev`` false) the rates are kept as given.
    """
    f_gamma, gamma_d = outer_force(law, kp, kd, mass, hover_n, vartheta, position, velocity,
                                   swing, swing_rate, goal_m, a_dis_hat)
    r_d = _desired_rotation(f_gamma, yaw_d)
    thrust = vec3.dot(f_gamma, vec3.column(rotation, 2))  # (36)
    if has_rd_prev:
        omega_d, omega_d_dot = _desired_rates(rd_prev, r_d, omega_d, omega_d_dot, dt, filter_s)
    torque = _inner_loop_torque(inertia, k_r, k_w, rotation, omega, r_d, omega_d, omega_d_dot,
                                tau_dis_hat)
    thrust, torque = nominal_feasible(mixer_inv, mixer_rows, sq_min, sq_max, max(thrust, 0.0),
                                      torque)
    return thrust, torque, r_d, omega_d, omega_d_dot, gamma_d, f_gamma


class GeometricSettings(NamedTuple):
    """A controller's constants, as :func:`controller_step` reads them.

    ``law`` (:data:`OUTER_LAWS`), whether the FTDO runs; K_p, K_d; M+m [kg], (M+m) g [N];
    vartheta; the desired yaw [rad]; k_R, k_Omega; the Omega_d filter [s]; J [kg m^2]
    (row-major); the nominal mixer's inverse and rows and its (speed^2) limits; the observer's
    :class:`~fts_aerial.core.ftdo.FtdoSettings`.
    """

    law: int
    uses_observer: bool
    kp: Vec3
    kd: Vec3
    mass_kg: float
    hover_n: float
    vartheta: float
    yaw_desired_rad: float
    k_r: float
    k_omega: float
    omega_d_filter_s: float
    inertia: Mat3
    mixer_inv: tuple[float, ...]
    mixer_rows: tuple[float, ...]
    sq_min: float
    sq_max: float
    observer: FtdoSettings


class ControllerMemory(NamedTuple):
    """What a controller remembers between steps.

    The FTDO's :class:`~fts_aerial.core.ftdo.FtdoMemory`; the previous R_d (``has_rd_prev``:
    whether there is one) and the filtered Omega_d [rad/s], Omega_d' [rad/s^2] of its
    differentiator.
    """

    observer: FtdoMemory
    rd_prev: Mat3
    has_rd_prev: bool
    omega_d: Vec3
    omega_d_dot: Vec3


@jitable
def controller_memory() -> ControllerMemory:
    """A controller that has not stepped yet (observer at xi = 0, no R_d)."""
    z = (0.0, 0.0, 0.0)
    return ControllerMemory(ftdo_memory(), vec3.IDENTITY, False, z, z)


@jitable
def controller_resync(m: ControllerMemory) -> ControllerMemory:
    """After a gap in the state stream: the disturbance estimates stay.

    The observer's integrators and the R_d differentiator restart.
    """
    z = (0.0, 0.0, 0.0)
    return ControllerMemory(ftdo_resync(m.observer), vec3.IDENTITY, False, z, z)


@jitable
def controller_step(m: ControllerMemory, s: GeometricSettings, position: Vec3,
                    velocity: Vec3, rotation: Mat3, omega: Vec3, swing: tuple[float, float],
                    swing_rate: tuple[float, float], goal_m: Vec3, dt: float
                    ) -> tuple[ControllerMemory, ControlStep]:
    """One control step: the FTDO (9)-(16), :func:`geometric_step`, the FTDO's input.

    The state comes in parts: gamma [m] and gamma' [m/s] world, R body -> world, Omega
    [rad/s] body, Theta [rad], Theta' [rad/s]; gamma_d [m] world; ``dt`` [s] > 0 since the
    previous step.
    """
    observer = m.observer
    a_dis_hat, tau_dis_hat = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    if s.uses_observer:
        observer, a_dis_hat, tau_dis_hat = ftdo_step(observer, s.observer, velocity, swing,
                                                     swing_rate, omega, dt)
    thrust, torque, r_d, omega_d, omega_d_dot, gamma_d, f_gamma = geometric_step(
        s.law, s.kp, s.kd, s.mass_kg, s.hover_n, s.vartheta, s.yaw_desired_rad, s.k_r,
        s.k_omega, s.omega_d_filter_s, s.inertia, s.mixer_inv, s.mixer_rows, s.sq_min,
        s.sq_max, position, velocity, rotation, omega, swing, swing_rate, goal_m, a_dis_hat,
        tau_dis_hat, dt, m.has_rd_prev, m.rd_prev, m.omega_d, m.omega_d_dot)
    if s.uses_observer:
        observer = ftdo_set_input(observer, s.observer, thrust, torque, rotation, omega)
    return ControllerMemory(observer, r_d, True, omega_d, omega_d_dot), ControlStep(
        thrust, torque, r_d, omega_d, gamma_d, vec3.scale(s.mass_kg, a_dis_hat), tau_dis_hat,
        f_gamma)


class GeometricController:
    """Shared outer-to-inner machinery; each subclass names its outer law in :data:`OUTER_LAWS`.

    The step is :func:`controller_step` on a :class:`ControllerMemory` (which the campaign
    engine also runs compiled); :meth:`outer_force` exposes the subclass's outer law on its
    own.

    ``update(state, goal_m, dt)`` is the whole interface: ``state`` is the estimated
    :class:`PlantState`, ``goal_m`` the desired position gamma_d (world, m), ``dt`` the time
    since the previous call (s). ``reset()`` starts over (observer, filters). The step runs on
    floats (:mod:`fts_aerial.core.vec3`); its output is numpy arrays.
    """

    name = 'base'
    uses_observer = True

    def __init__(self, vehicle: VehicleParams, gains: ControllerGains) -> None:
        self.vehicle = vehicle
        self.gains = gains
        self.kp = vec3.vec(gains.kp)
        self.kd = vec3.vec(gains.kd)
        self._j = vec3.mat(vehicle.inertia)
        self._hover_n = vehicle.total_mass_kg * vehicle.gravity_m_s2
        self.mixer = mx = Mixer(vehicle)
        self.settings = GeometricSettings(
            OUTER_LAWS[self.name], self.uses_observer, self.kp, self.kd,
            float(vehicle.total_mass_kg), float(self._hover_n), float(gains.vartheta),
            float(gains.yaw_desired_rad), float(gains.k_r), float(gains.k_omega),
            float(gains.omega_d_filter_s), self._j, mx._nominal_inv_rows, mx._nominal_rows,
            float(mx._sq_min), float(mx._sq_max), ftdo_settings(vehicle, gains.observer))
        self.reset()

    def resync(self) -> None:
        """After a gap in the state stream: keep the disturbance estimates.

        The observer's integrators and the R_d differentiator restart.
        """
        self.memory = controller_resync(self.memory)

    def reset(self) -> None:
        """Forget the observer and the R_d differentiator."""
        self.memory = controller_memory()

    # subclasses ------------------------------------------------------------------------------
    def outer_force(self, position: Vec3, velocity: Vec3, swing: Sequence[float],
                    swing_rate: Sequence[float], goal_m: Vec3, a_dis_hat: Vec3
                    ) -> tuple[Vec3, Vec3]:
        """(f_gamma [N] world, Gamma_d [m] world) from the state's parts (world, m, m/s, rad)."""
        raise NotImplementedError

    # shared ----------------------------------------------------------------------------------
    def update(self, state: PlantState, goal_m: np.ndarray, dt: float) -> ControlOutput:
        """One control step on the estimated ``state`` towards ``goal_m``."""
        return self.step(vec3.vec(state.position), vec3.vec(state.velocity),
                         vec3.mat(state.rotation), vec3.vec(state.angular_velocity),
                         state.swing.tolist(), state.swing_rate.tolist(), vec3.vec(goal_m),
                         dt).output()

    def step(self, position: Vec3, velocity: Vec3, rotation: Mat3, angular_velocity: Vec3,
             swing: Sequence[float], swing_rate: Sequence[float], goal_m: Vec3, dt: float
             ) -> ControlStep:
        """:meth:`update` on floats (:mod:`fts_aerial.core.vec3`).

        The state comes in parts: gamma [m] and gamma' [m/s] world, R body -> world (a
        :data:`vec3.Mat3`), Omega [rad/s] body, Theta [rad], Theta' [rad/s]; gamma_d [m] world.
        """
        if not dt > 0.0:
            raise ValueError(f'control period must be positive, got {dt}')
        self.memory, out = controller_step(
            self.memory, self.settings, position, velocity, rotation, angular_velocity,
            (float(swing[0]), float(swing[1])), (float(swing_rate[0]), float(swing_rate[1])),
            goal_m, float(dt))
        return out


class _EnhancedCoupling(GeometricController):
    """The enhanced-coupling outer loop (24), (25), (35); a_dis_hat is zero without the FTDO."""

    def outer_force(self, position: Vec3, velocity: Vec3, swing: Sequence[float],
                    swing_rate: Sequence[float], goal_m: Vec3, a_dis_hat: Vec3
                    ) -> tuple[Vec3, Vec3]:
        return outer_force(0, self.kp, self.kd, self.vehicle.total_mass_kg, self._hover_n,
                           self.gains.vartheta, position, velocity, (swing[0], swing[1]),
                           (swing_rate[0], swing_rate[1]), goal_m, a_dis_hat)


class ProposedController(_EnhancedCoupling):
    """(24), (35)-(37) with the FTDO."""

    name = 'proposed'


class PdFtdoController(GeometricController):
    """Saturated PD f_c1 with the FTDO (Sec. IV-A1)."""

    name = 'pd_ftdo'

    def outer_force(self, position: Vec3, velocity: Vec3, swing: Sequence[float],
                    swing_rate: Sequence[float], goal_m: Vec3, a_dis_hat: Vec3
                    ) -> tuple[Vec3, Vec3]:
        return outer_force(1, self.kp, self.kd, self.vehicle.total_mass_kg, self._hover_n,
                           self.gains.vartheta, position, velocity, (swing[0], swing[1]),
                           (swing_rate[0], swing_rate[1]), goal_m, a_dis_hat)


class EnhancedCouplingController(_EnhancedCoupling):
    """Enhanced coupling f_c2 without the FTDO (Sec. IV-A1)."""

    name = 'ec'
    uses_observer = False


CONTROLLERS: dict[str, Callable[[VehicleParams, ControllerGains], GeometricController]] = {
    'proposed': ProposedController,
    'pd_ftdo': PdFtdoController,
    'ec': EnhancedCouplingController,
}


def make_controller(name: str, vehicle: VehicleParams, gains: ControllerGains
                    ) -> GeometricController:
    """Build a controller by its name: one of ``proposed``, ``pd_ftdo``, ``ec``."""
    try:
        factory = CONTROLLERS[name]
    except KeyError:
        raise ValueError(f'unknown controller {name!r}; choose one of '
                         f'{", ".join(CONTROLLERS)}') from None
    return factory(vehicle, gains)
