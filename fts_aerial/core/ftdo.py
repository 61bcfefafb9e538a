"""Finite-time disturbance observer (FTDO), paper (9)-(16).

For a channel with measured rate v (v = chi' for the translational loop, v = Omega for the
rotational loop) and nominal acceleration a (a_chi of Sec. III-A, or J^-1 (tau - Omega x J Omega)):

    e = v - delta,                                                 (e_chi, e_omega)
    delta' = a + c_alpha e^[alpha] + c_beta e^[beta] + xi,         (9), (10)
    s = e' + c_alpha e^[alpha] + c_beta e^[beta],                  (11), (12)
    xi' = (eta + kappa) sw(s),  xi(0) = 0,                         (14), (16)

and the estimate is xi: a_dis_hat = xi_chi (13), tau_dis_hat = J xi_omega (15). sw is sgn, or
tanh(k s) as in the experiments (Sec. IV-B, Remark 7).

Discretisation at the controller period dt: see :class:`FiniteTimeObserver` (the input is held
over the period; e' is a backward difference of e, DESIGN.md section 5).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from fts_aerial.core.params import ObserverGains, VehicleParams
from fts_aerial.core.so3 import cross

__all__ = ['FiniteTimeObserver', 'Ftdo', 'sig_power', 'chi_rate', 'virtual_signal']


def sig_power(h: np.ndarray, p: float) -> np.ndarray:
    """h^[p] = sgn(h) |h|^p element-wise (paper Notation)."""
    return np.sign(h) * np.abs(h) ** p


def _solve_increasing(fun: Callable[[float], float], dfun: Callable[[float], float],
                      hi: float, start: float = math.inf, iterations: int = 60) -> float:
    """Root u in [0, hi] of an increasing ``fun`` with fun(0) <= 0 <= fun(hi).

    Safeguarded Newton from ``start`` (default: hi): a Newton step that leaves the bracket is
    replaced by bisection. From the previous step's root (the observers' warm start) it takes
    two or three iterations instead of about eight.
    """
    lo = 0.0
    u = start if 0.0 < start < hi else hi
    tol = 1e-14 * (1.0 + hi)
    for _ in range(iterations):
        val = fun(u)
        if abs(val) <= tol:
            return u
        if val < 0.0:
            lo = u
        else:
            hi = u
        slope = dfun(u)
        nxt = u - val / slope if slope > 0.0 else lo - 1.0
        u = nxt if lo < nxt < hi else 0.5 * (lo + hi)
        if hi - lo <= tol:
            return u
    return u


class FiniteTimeObserver:
    """One three-axis FTDO channel, (9)/(11)/(14) or (10)/(12)/(16).

    Discretisation at the period dt (the measurement arrives once per period):

    - (9)/(10) are integrated implicitly in the correction term, i.e. delta_k = delta_{k-1}
      + dt (a_{k-1} + xi_{k-1} + c(e_k)) with e_k = v_k - delta_k, solved per axis (e + dt c(e)
      is strictly increasing). Then s_k of (11)/(12) with the backward difference of e equals
      (v_k - v_{k-1})/dt - a_{k-1} - xi_{k-1}: the measured disturbance minus its estimate,
      exactly the identity s = a_dis - xi of Theorem 1's proof, free of the chattering that an
      explicit step of the e^[alpha] term (infinite gain at 0) would inject.
    - (14)/(16) are integrated implicitly in xi: the step Delta solves
      Delta = dt (eta + kappa) sw(s_k - Delta), using s = a_dis - xi. For sgn this is the
      projection Delta = clip(s_k, -dt (eta + kappa), dt (eta + kappa)); for tanh a monotone
      scalar equation. An explicit step chatters once dt (eta + kappa) k > 2, which the
      paper's rotational gains reach at 100 Hz (0.01 * 40 * 10 = 4).
    """

    def __init__(self, *, c_alpha: tuple[float, float, float], c_beta: tuple[float, float, float],
                 alpha: float, beta: float, eta_kappa: tuple[float, float, float],
                 switching: str = 'tanh', switching_gain: float = 10.0) -> None:
        if switching not in ('sgn', 'tanh'):
            raise ValueError(f"switching must be 'sgn' or 'tanh', got {switching!r}")
        self.c_alpha = np.asarray(c_alpha, dtype=float)
        self.c_beta = np.asarray(c_beta, dtype=float)
        self.alpha = float(alpha)
        self.beta = float(beta)
        self.eta_kappa = np.asarray(eta_kappa, dtype=float)
        self.switching = switching
        self.switching_gain = float(switching_gain)
        self.reset()

    def reset(self) -> None:
        """Forget everything; xi(0) = 0."""
        self.xi = np.zeros(3)
        self.delta = np.zeros(3)
        self.e = np.zeros(3)
        self._input = np.zeros(3)
        self.sliding = np.zeros(3)
        self._step = np.zeros(3)
        self.initialised = False

    def resync(self) -> None:
        """Restart the measurement side after a gap, keeping the estimate xi.

        delta and e only make sense along an unbroken stream of samples; the disturbance
        they have estimated does not go away with a missing sample.
        """
        self.initialised = False
        self._input = np.zeros(3)

    def correction(self, e: np.ndarray) -> np.ndarray:
        """c_alpha e^[alpha] + c_beta e^[beta]."""
        return self.c_alpha * sig_power(e, self.alpha) + self.c_beta * sig_power(e, self.beta)

    def switch(self, s: np.ndarray) -> np.ndarray:
        """sgn(s) or tanh(k s)."""
        if self.switching == 'sgn':
            return np.sign(s)
        return np.tanh(self.switching_gain * s)

    def _solve_e(self, r: np.ndarray, dt: float) -> np.ndarray:
        """e with e + dt c(e) = r, per axis."""
        a, b = self.alpha, self.beta
        out = np.empty(3)
        for i in range(3):
            ca, cb, mag = dt * self.c_alpha[i], dt * self.c_beta[i], abs(float(r[i]))
            if mag == 0.0:
                out[i] = 0.0
                continue
            u = _solve_increasing(
                lambda u: u + ca * u ** a + cb * u ** b - mag,
                lambda u: 1.0 + (ca * a * u ** (a - 1.0) if u > 0.0 else math.inf)
                + cb * b * u ** (b - 1.0), mag, abs(float(self.e[i])))
            out[i] = math.copysign(u, r[i])
        return out

    def _solve_step(self, s: np.ndarray, dt: float) -> np.ndarray:
        """Delta with Delta = dt (eta + kappa) sw(s - Delta), per axis."""
        limit = dt * self.eta_kappa
        if self.switching == 'sgn':
            return np.clip(s, -limit, limit)
        k = self.switching_gain
        out = np.empty(3)
        for i in range(3):
            lim, mag = float(limit[i]), abs(float(s[i]))
            if mag == 0.0:
                out[i] = 0.0
                continue
            u = _solve_increasing(lambda u: u - lim * math.tanh(k * (mag - u)),
                                  lambda u: 1.0 + lim * k * (1.0 - math.tanh(k * (mag - u)) ** 2),
                                  min(mag, lim), abs(float(self._step[i])))
            out[i] = math.copysign(u, s[i])
        self._step = out
        return out

    def update(self, measured_rate: np.ndarray, dt: float) -> np.ndarray:
        """Take the rate measured now, return the disturbance estimate xi (acceleration units).

        The nominal acceleration that acted since the previous call is the one given to
        :meth:`set_input` after that call.
        """
        v = np.asarray(measured_rate, dtype=float)
        if not self.initialised:
            self.delta = v.copy()
            self.e = np.zeros(3)
            self.initialised = True
            return self.xi.copy()
        if not dt > 0.0:
            raise ValueError(f'observer step must be positive, got {dt}')
        r = v - self.delta - dt * (self._input + self.xi)
        e = self._solve_e(r, dt)
        self.delta = v - e  # (9)/(10)
        s = (e - self.e) / dt + self.correction(e)  # (11)/(12)
        self.xi = self.xi + self._solve_step(s, dt)  # (14)/(16)
        self.sliding = s
        self.e = e
        return self.xi.copy()

    def set_input(self, nominal_acceleration: np.ndarray) -> None:
        """The nominal acceleration held from now until the next :meth:`update`."""
        self._input = np.asarray(nominal_acceleration, dtype=float).copy()


def virtual_signal(vehicle: VehicleParams, position: np.ndarray, swing: np.ndarray) -> np.ndarray:
    """chi = gamma + m/(M+m) l [Sx Cy, Sy, 1 - Cx Cy] (Sec. III-A) [m]."""
    sx, cx = math.sin(swing[0]), math.cos(swing[0])
    sy, cy = math.sin(swing[1]), math.cos(swing[1])
    k = vehicle.mass_payload_kg / vehicle.total_mass_kg * vehicle.cable_length_m
    return np.asarray(position) + k * np.array([sx * cy, sy, 1.0 - cx * cy])


def chi_rate(vehicle: VehicleParams, velocity: np.ndarray, swing: np.ndarray,
             swing_rate: np.ndarray) -> np.ndarray:
    """chi' [m/s], the time derivative of :func:`virtual_signal`."""
    sx, cx = math.sin(swing[0]), math.cos(swing[0])
    sy, cy = math.sin(swing[1]), math.cos(swing[1])
    dtx, dty = float(swing_rate[0]), float(swing_rate[1])
    k = vehicle.mass_payload_kg / vehicle.total_mass_kg * vehicle.cable_length_m
    return np.asarray(velocity) + k * np.array([dtx * cx * cy - dty * sx * sy, dty * cy,
                                                dtx * sx * cy + dty * cx * sy])


class Ftdo:
    """Both FTDO loops of Theorem 1 for one vehicle.

    ``update`` takes the estimated state and returns (a_dis_hat [m/s^2, world],
    tau_dis_hat [N m, body]); ``set_input`` records the nominal wrench the controller applies.
    """

    def __init__(self, vehicle: VehicleParams, gains: ObserverGains, *,
                 velocity_is_interval_mean: bool = True) -> None:
        self.vehicle = vehicle
        self.velocity_is_interval_mean = velocity_is_interval_mean
        self._a_chi_prev: np.ndarray | None = None
        self._j = vehicle.inertia
        self._jinv = np.linalg.inv(self._j)
        self.translational = FiniteTimeObserver(
            c_alpha=gains.c_alpha_chi, c_beta=gains.c_beta_chi, alpha=gains.alpha_chi,
            beta=gains.beta_chi, eta_kappa=gains.eta_kappa_chi, switching=gains.switching,
            switching_gain=gains.switching_gain)
        self.rotational = FiniteTimeObserver(
            c_alpha=gains.c_alpha_omega, c_beta=gains.c_beta_omega, alpha=gains.alpha_omega,
            beta=gains.beta_omega, eta_kappa=gains.eta_kappa_omega, switching=gains.switching,
            switching_gain=gains.switching_gain)

    def reset(self) -> None:
        """Restart both loops from xi = 0."""
        self._a_chi_prev = None
        self.translational.reset()
        self.rotational.reset()

    def resync(self) -> None:
        """After a gap in the state stream: restart both loops' integrators, keep the estimates."""
        self._a_chi_prev = None
        self.translational.resync()
        self.rotational.resync()

    def update(self, velocity: np.ndarray, swing: np.ndarray, swing_rate: np.ndarray,
               angular_velocity: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Feed the current state; return (a_dis_hat (13), tau_dis_hat (15))."""
        xi_chi = self.translational.update(chi_rate(self.vehicle, velocity, swing, swing_rate),
                                           dt)
        xi_omega = self.rotational.update(angular_velocity, dt)
        return xi_chi, self._j @ xi_omega

    def set_input(self, thrust: float, torque: np.ndarray, rotation: np.ndarray,
                  angular_velocity: np.ndarray) -> None:
        """Record the nominal wrench (f [N], tau [N m]) applied from now on.

        With ``velocity_is_interval_mean`` (velocities from backward differences of mocap
        positions, as the estimator makes them) the measured velocity change between two samples
        is produced by the inputs of the two periods before, half each; the translational channel
        then takes the mean of the last two nominal accelerations, so that a change of input is
        not mistaken for a disturbance.
        """
        veh = self.vehicle
        gravity = np.array([0.0, 0.0, veh.gravity_m_s2])
        a_chi = thrust * rotation[:, 2] / veh.total_mass_kg - gravity
        omega = np.asarray(angular_velocity, dtype=float)
        a_omega = self._jinv @ (np.asarray(torque) - cross(omega, self._j @ omega))
        held = a_chi
        if self.velocity_is_interval_mean and self._a_chi_prev is not None:
            held = 0.5 * (a_chi + self._a_chi_prev)
        self._a_chi_prev = a_chi
        self.translational.set_input(held)
        self.rotational.set_input(a_omega)
