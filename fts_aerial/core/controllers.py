"""The three controllers of the paper behind one interface.

- ``proposed``: enhanced-coupling outer loop (24), (35), (36) with the FTDO estimate a_dis_hat,
  geometric inner loop (37) with tau_dis_hat.
- ``pd_ftdo``: the saturated PD f_c1 = -K_p Tanh(e_gamma) - K_d Tanh(e_gamma') + (M+m) g e3
  - (M+m) a_dis_hat (Sec. IV-A1) with the same inner loop and FTDO.
- ``ec``: the enhanced-coupling law without the FTDO, f_c2 = -K_p Tanh(varsigma)
  - K_d Tanh(varsigma') + (M+m) g e3; the inner loop (37) runs with tau_dis_hat = 0.

All share :class:`GeometricController`: from the outer-loop force f_gamma it builds
r_3d = f_gamma / |f_gamma|, r_2d = r_3d x r_1a / |r_3d x r_1a|, R_d = [r_2d x r_3d, r_2d, r_3d]
(columns, DESIGN.md section 5), f = f_gamma^T R e3 (36), Omega_d and Omega_d' by a filtered
backward difference through the SO(3) log map, and tau by (37). The command is passed through the
nominal mixer so that the wrench it reports is one the rotors can produce at their speed limits;
that feasible wrench is what the FTDO takes as the nominal input.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from fts_aerial.core.damage import Mixer
from fts_aerial.core.ftdo import Ftdo
from fts_aerial.core.params import ControllerGains, VehicleParams
from fts_aerial.core.plant import PlantState
from fts_aerial.core.so3 import attitude_error, cross, log_so3, rot_z, sk, yaw_of

__all__ = ['ControlOutput', 'GeometricController', 'inner_loop_torque', 'level_hold',
           'hover_thrust_estimate',
           'ProposedController', 'PdFtdoController',
           'EnhancedCouplingController', 'CONTROLLERS', 'make_controller', 'swing_term',
           'swing_term_rate', 'desired_rotation']

E3 = np.array([0.0, 0.0, 1.0])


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
        return bool(math.isfinite(self.thrust_n) and np.all(np.isfinite(self.torque_nm))
                    and np.all(np.isfinite(self.rotation_desired))
                    and np.all(np.isfinite(self.angular_velocity_desired))
                    and np.all(np.isfinite(self.virtual_goal_m))
                    and np.all(np.isfinite(self.force_disturbance_hat_n))
                    and np.all(np.isfinite(self.torque_disturbance_hat_nm)))


def swing_term(vartheta: float, swing: np.ndarray) -> np.ndarray:
    """mu = vartheta [Sx Cy, Sy, 1 - Cx Cy] of (24) [m]."""
    sx, cx = math.sin(swing[0]), math.cos(swing[0])
    sy, cy = math.sin(swing[1]), math.cos(swing[1])
    return vartheta * np.array([sx * cy, sy, 1.0 - cx * cy])


def swing_term_rate(vartheta: float, swing: np.ndarray, swing_rate: np.ndarray) -> np.ndarray:
    """mu' of (25) [m/s]."""
    sx, cx = math.sin(swing[0]), math.cos(swing[0])
    sy, cy = math.sin(swing[1]), math.cos(swing[1])
    dtx, dty = float(swing_rate[0]), float(swing_rate[1])
    return vartheta * np.array([dtx * cx * cy - dty * sx * sy, dty * cy,
                                dtx * sx * cy + dty * cx * sy])


def desired_rotation(f_gamma: np.ndarray, yaw_rad: float) -> np.ndarray:
    """R_d = [r_2d x r_3d, r_2d, r_3d] (columns) with r_3d = f_gamma/|f_gamma|, r_1a at yaw."""
    norm = float(np.linalg.norm(f_gamma))
    r3 = f_gamma / norm if norm > 1e-9 else E3.copy()
    r1a = np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
    r2 = cross(r3, r1a)
    n2 = float(np.linalg.norm(r2))
    if n2 < 1e-6:  # r_3d along r_1a (thrust horizontal): use the perpendicular heading
        r2 = cross(r3, np.array([-math.sin(yaw_rad), math.cos(yaw_rad), 0.0]))
        n2 = float(np.linalg.norm(r2))
    r2 = r2 / n2
    return np.column_stack([cross(r2, r3), r2, r3])


def inner_loop_torque(inertia: np.ndarray, gains: ControllerGains, rotation: np.ndarray,
                      angular_velocity: np.ndarray, rotation_desired: np.ndarray,
                      omega_d: np.ndarray, omega_d_dot: np.ndarray, tau_dis_hat: np.ndarray
                      ) -> np.ndarray:
    """Inner loop (37), in N m, body frame.

    tau = -k_R e_R - k_Omega e_Omega - tau_dis_hat + Omega x J Omega
    - J (sk(Omega) R^T R_d Omega_d - R^T R_d Omega_d').
    """
    omega = angular_velocity
    rt_rd = rotation.T @ rotation_desired
    e_r = attitude_error(rotation, rotation_desired)
    e_omega = omega - rt_rd @ omega_d
    return (-gains.k_r * e_r - gains.k_omega * e_omega - tau_dis_hat
            + cross(omega, inertia @ omega)
            - inertia @ (sk(omega) @ rt_rd @ omega_d - rt_rd @ omega_d_dot))


def hover_thrust_estimate(vehicle: VehicleParams, force_disturbance_hat_n: np.ndarray) -> float:
    """(M+m)(g - a_dis_hat_z) [N]: the thrust that holds the vehicle with the estimated loss."""
    return vehicle.hover_thrust_n - float(force_disturbance_hat_n[2])


def level_hold(vehicle: VehicleParams, gains: ControllerGains, rotation: np.ndarray,
               angular_velocity: np.ndarray, thrust_n: float, tau_dis_hat: np.ndarray
               ) -> tuple[float, np.ndarray, np.ndarray]:
    """The failsafe command without a position: level attitude at the current yaw.

    Returns (thrust [N], torque (37) towards R_d = Rz(yaw) with Omega_d = 0 [N m], R_d).
    """
    r_d = rot_z(yaw_of(rotation))
    torque = inner_loop_torque(vehicle.inertia, gains, rotation, angular_velocity, r_d,
                               np.zeros(3), np.zeros(3), tau_dis_hat)
    f, tau = Mixer(vehicle).nominal_feasible(max(thrust_n, 0.0), torque)
    return f, tau, r_d


class GeometricController:
    """Shared outer-to-inner machinery; subclasses supply the outer-loop force.

    ``update(state, goal_m, dt)`` is the whole interface: ``state`` is the estimated
    :class:`PlantState`, ``goal_m`` the desired position gamma_d (world, m), ``dt`` the time
    since the previous call (s). ``reset()`` starts over (observer, filters).
    """

    name = 'base'
    uses_observer = True

    def __init__(self, vehicle: VehicleParams, gains: ControllerGains) -> None:
        self.vehicle = vehicle
        self.gains = gains
        self.kp = np.asarray(gains.kp)
        self.kd = np.asarray(gains.kd)
        self._j = vehicle.inertia
        self.mixer = Mixer(vehicle)
        self.observer = Ftdo(vehicle, gains.observer)
        self.reset()

    def resync(self) -> None:
        """After a gap in the state stream: keep the disturbance estimates.

        The observer's integrators and the R_d differentiator restart.
        """
        self.observer.resync()
        self._rd_prev = None
        self._omega_d = np.zeros(3)
        self._omega_d_dot = np.zeros(3)

    def reset(self) -> None:
        """Forget the observer and the R_d differentiator."""
        self.observer.reset()
        self._rd_prev: np.ndarray | None = None
        self._omega_d = np.zeros(3)
        self._omega_d_dot = np.zeros(3)

    # subclasses ------------------------------------------------------------------------------
    def outer_force(self, state: PlantState, goal_m: np.ndarray, a_dis_hat: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        """(f_gamma [N] world, Gamma_d [m] world)."""
        raise NotImplementedError

    # shared ----------------------------------------------------------------------------------
    def update(self, state: PlantState, goal_m: np.ndarray, dt: float) -> ControlOutput:
        """One control step on the estimated ``state`` towards ``goal_m``."""
        if not dt > 0.0:
            raise ValueError(f'control period must be positive, got {dt}')
        veh = self.vehicle
        rot = state.rotation
        omega = state.angular_velocity
        if self.uses_observer:
            a_dis_hat, tau_dis_hat = self.observer.update(state.velocity, state.swing,
                                                          state.swing_rate, omega, dt)
        else:
            a_dis_hat, tau_dis_hat = np.zeros(3), np.zeros(3)
        f_gamma, gamma_d = self.outer_force(state, np.asarray(goal_m, dtype=float), a_dis_hat)
        r_d = desired_rotation(f_gamma, self.gains.yaw_desired_rad)
        thrust = float(f_gamma @ rot[:, 2])  # (36)
        omega_d, omega_d_dot = self._desired_rates(r_d, dt)
        torque = inner_loop_torque(self._j, self.gains, rot, omega, r_d, omega_d, omega_d_dot,
                                   tau_dis_hat)
        thrust, torque = self.mixer.nominal_feasible(max(thrust, 0.0), torque)
        if self.uses_observer:
            self.observer.set_input(thrust, torque, rot, omega)
        return ControlOutput(
            thrust_n=thrust, torque_nm=torque, rotation_desired=r_d,
            angular_velocity_desired=omega_d, virtual_goal_m=gamma_d,
            force_disturbance_hat_n=veh.total_mass_kg * a_dis_hat,
            torque_disturbance_hat_nm=np.asarray(tau_dis_hat, dtype=float), f_gamma_n=f_gamma)

    def _desired_rates(self, r_d: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Omega_d = vex(R_d^T R_d') and Omega_d' by filtered backward differences."""
        if self._rd_prev is None:
            self._rd_prev = r_d
            return self._omega_d.copy(), self._omega_d_dot.copy()
        k = dt / (self.gains.omega_d_filter_s + dt)
        raw = log_so3(self._rd_prev.T @ r_d) / dt
        omega_prev = self._omega_d
        self._omega_d = omega_prev + k * (raw - omega_prev)
        self._omega_d_dot = self._omega_d_dot + k * ((self._omega_d - omega_prev) / dt
                                                     - self._omega_d_dot)
        self._rd_prev = r_d
        return self._omega_d.copy(), self._omega_d_dot.copy()

    def _hover_force(self) -> np.ndarray:
        return self.vehicle.total_mass_kg * self.vehicle.gravity_m_s2 * E3


class ProposedController(GeometricController):
    """(24), (35)-(37) with the FTDO."""

    name = 'proposed'

    def outer_force(self, state: PlantState, goal_m: np.ndarray, a_dis_hat: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        mu = swing_term(self.gains.vartheta, state.swing)
        varsigma = state.position - goal_m - mu  # (24)
        varsigma_dot = state.velocity - swing_term_rate(self.gains.vartheta, state.swing,
                                                        state.swing_rate)  # (25)
        f_gamma = (-self.kp * np.tanh(varsigma) - self.kd * np.tanh(varsigma_dot)
                   - self.vehicle.total_mass_kg * a_dis_hat + self._hover_force())  # (35)
        return f_gamma, goal_m + mu


class PdFtdoController(GeometricController):
    """Saturated PD f_c1 with the FTDO (Sec. IV-A1)."""

    name = 'pd_ftdo'

    def outer_force(self, state: PlantState, goal_m: np.ndarray, a_dis_hat: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        e_gamma = state.position - goal_m
        f_gamma = (-self.kp * np.tanh(e_gamma) - self.kd * np.tanh(state.velocity)
                   + self._hover_force() - self.vehicle.total_mass_kg * a_dis_hat)
        return f_gamma, goal_m.copy()


class EnhancedCouplingController(GeometricController):
    """Enhanced coupling f_c2 without the FTDO (Sec. IV-A1)."""

    name = 'ec'
    uses_observer = False

    def outer_force(self, state: PlantState, goal_m: np.ndarray, a_dis_hat: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        mu = swing_term(self.gains.vartheta, state.swing)
        varsigma = state.position - goal_m - mu
        varsigma_dot = state.velocity - swing_term_rate(self.gains.vartheta, state.swing,
                                                        state.swing_rate)
        f_gamma = -self.kp * np.tanh(varsigma) - self.kd * np.tanh(varsigma_dot) \
            + self._hover_force()
        return f_gamma, goal_m + mu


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
