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
over the period; e' is a backward difference of e, docs/design.md section 5).
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np

from fts_aerial.core import vec3
from fts_aerial.core.params import ObserverGains, Switching, VehicleParams
from fts_aerial.core.plant import payload_offset_rate
from fts_aerial.core.vec3 import Mat3, Vec3

__all__ = ['FiniteTimeObserver', 'Ftdo']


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

    The arithmetic is per axis on floats (:mod:`fts_aerial.core.vec3`).
    """

    def __init__(self, *, c_alpha: Vec3, c_beta: Vec3, alpha: float, beta: float,
                 eta_kappa: Vec3, switching: Switching | str = Switching.TANH,
                 switching_gain: float = 10.0) -> None:
        self.switching = Switching(switching)
        self.c_alpha = vec3.vec(c_alpha)
        self.c_beta = vec3.vec(c_beta)
        self.alpha = float(alpha)
        self.beta = float(beta)
        self.eta_kappa = vec3.vec(eta_kappa)
        self.switching_gain = float(switching_gain)
        self.reset()

    def reset(self) -> None:
        """Forget everything; xi(0) = 0."""
        self._xi: Vec3 = vec3.ZERO
        self._delta: Vec3 = vec3.ZERO
        self._e: Vec3 = vec3.ZERO
        self._input: Vec3 = vec3.ZERO
        self._step: Vec3 = vec3.ZERO
        self.initialised = False

    def resync(self) -> None:
        """Restart the measurement side after a gap, keeping the estimate xi.

        delta and e only make sense along an unbroken stream of samples; the disturbance
        they have estimated does not go away with a missing sample.
        """
        self.initialised = False
        self._input = vec3.ZERO

    def _solve_e(self, i: int, r: float, dt: float) -> float:
        """e with e + dt c(e) = r on axis i."""
        if r == 0.0:
            return 0.0
        a, b = self.alpha, self.beta
        ca, cb, mag = dt * self.c_alpha[i], dt * self.c_beta[i], abs(r)
        u = _solve_increasing(
            lambda u: u + ca * u ** a + cb * u ** b - mag,
            lambda u: 1.0 + (ca * a * u ** (a - 1.0) if u > 0.0 else math.inf)
            + cb * b * u ** (b - 1.0), mag, abs(self._e[i]))
        return math.copysign(u, r)

    def _solve_step(self, i: int, s: float, dt: float) -> float:
        """Delta with Delta = dt (eta + kappa) sw(s - Delta) on axis i."""
        lim = dt * self.eta_kappa[i]
        if self.switching is Switching.SGN:
            return max(-lim, min(lim, s))
        if s == 0.0:
            return 0.0
        k, mag = self.switching_gain, abs(s)
        u = _solve_increasing(lambda u: u - lim * math.tanh(k * (mag - u)),
                              lambda u: 1.0 + lim * k * (1.0 - math.tanh(k * (mag - u)) ** 2),
                              min(mag, lim), abs(self._step[i]))
        return math.copysign(u, s)

    def step(self, v: Vec3, dt: float) -> Vec3:
        """Take the rate v measured now, return the disturbance estimate xi (acceleration units).

        The nominal acceleration that acted since the previous call is the one given to
        :meth:`set_input` after that call.
        """
        if not self.initialised:
            self._delta = v
            self._e = vec3.ZERO
            self.initialised = True
            return self._xi
        if not dt > 0.0:
            raise ValueError(f'observer step must be positive, got {dt}')
        a, b, ca, cb = self.alpha, self.beta, self.c_alpha, self.c_beta
        xi, e, delta, step = [0.0] * 3, [0.0] * 3, [0.0] * 3, [0.0] * 3
        for i in range(3):
            e_i = self._solve_e(i, v[i] - self._delta[i] - dt * (self._input[i] + self._xi[i]),
                                dt)
            delta[i] = v[i] - e_i  # (9)/(10)
            # (11)/(12): s = e' + c_alpha e^[alpha] + c_beta e^[beta]
            s_i = (e_i - self._e[i]) / dt + ca[i] * _sig(e_i, a) + cb[i] * _sig(e_i, b)
            step[i] = self._solve_step(i, s_i, dt)
            xi[i] = self._xi[i] + step[i]  # (14)/(16)
            e[i] = e_i
        self._xi, self._delta, self._e = tuple(xi), tuple(delta), tuple(e)  # type: ignore
        if self.switching is not Switching.SGN:
            self._step = tuple(step)  # type: ignore[assignment]
        return self._xi

    def set_input(self, nominal_acceleration: np.ndarray | Vec3) -> None:
        """The nominal acceleration held from now until the next :meth:`step`."""
        self._input = vec3.vec(nominal_acceleration)


def _sig(h: float, p: float) -> float:
    """h^[p] for one number."""
    return math.copysign(abs(h) ** p, h) if h != 0.0 else 0.0


class Ftdo:
    """Both FTDO loops of Theorem 1 for one vehicle.

    :meth:`step` takes the estimated state and returns (a_dis_hat [m/s^2, world],
    tau_dis_hat [N m, body]); :meth:`set_input` records the nominal wrench the controller
    applies. Both work on floats (:mod:`fts_aerial.core.vec3`); ``set_input`` also takes arrays.

    The translational loop observes the virtual signal of Sec. III-A,
    chi = gamma + m/(M+m) l (p + e3) with the payload offset p of
    :func:`~fts_aerial.core.plant.payload_offset`, through its rate chi' = gamma' + m/(M+m) l p'.
    """

    def __init__(self, vehicle: VehicleParams, gains: ObserverGains, *,
                 velocity_is_interval_mean: bool = True) -> None:
        self.vehicle = vehicle
        self.velocity_is_interval_mean = velocity_is_interval_mean
        self._a_chi_prev: Vec3 | None = None
        self._chi_gain = vehicle.mass_payload_kg / vehicle.total_mass_kg * vehicle.cable_length_m
        self._j = vec3.mat(vehicle.inertia)
        self._jinv = vec3.mat(np.linalg.inv(vehicle.inertia))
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

    def step(self, velocity: Vec3, swing: Sequence[float], swing_rate: Sequence[float],
             angular_velocity: Vec3, dt: float) -> tuple[Vec3, Vec3]:
        """Feed the current state; return (a_dis_hat (13), tau_dis_hat (15)).

        gamma' [m/s] world, Theta [rad], Theta' [rad/s], Omega [rad/s] body; dt [s].
        """
        chi_rate = vec3.axpy(self._chi_gain, payload_offset_rate(swing, swing_rate), velocity)
        xi_chi = self.translational.step(chi_rate, dt)
        xi_omega = self.rotational.step(angular_velocity, dt)
        return xi_chi, vec3.mul(self._j, xi_omega)

    def set_input(self, thrust: float, torque: np.ndarray | Vec3, rotation: np.ndarray | Mat3,
                  angular_velocity: np.ndarray | Vec3) -> None:
        """Record the nominal wrench (f [N], tau [N m]) applied from now on.

        ``rotation`` is R (body -> world), as a (3, 3) array or a :data:`vec3.Mat3`.

        With ``velocity_is_interval_mean`` (velocities from backward differences of mocap
        positions, as the estimator makes them) the measured velocity change between two samples
        is produced by the inputs of the two periods before, half each; the translational channel
        then takes the mean of the last two nominal accelerations, so that a change of input is
        not mistaken for a disturbance.
        """
        mass = self.vehicle.total_mass_kg
        rot = vec3.mat(rotation)
        g = self.vehicle.gravity_m_s2
        a_chi = (thrust * rot[2] / mass, thrust * rot[5] / mass, thrust * rot[8] / mass - g)
        omega = vec3.vec(angular_velocity)
        a_omega = vec3.mul(self._jinv, vec3.sub(vec3.vec(torque),
                                                vec3.cross(omega, vec3.mul(self._j, omega))))
        held = a_chi
        if self.velocity_is_interval_mean and self._a_chi_prev is not None:
            prev = self._a_chi_prev
            held = (0.5 * (a_chi[0] + prev[0]), 0.5 * (a_chi[1] + prev[1]),
                    0.5 * (a_chi[2] + prev[2]))
        self._a_chi_prev = a_chi
        self.translational.set_input(held)
        self.rotational.set_input(a_omega)
