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
from typing import NamedTuple, Sequence

import numpy as np

from fts_aerial.core import vec3
from fts_aerial.core.jit import jitable
from fts_aerial.core.params import ObserverGains, Switching, VehicleParams
from fts_aerial.core.plant import payload_offset_rate
from fts_aerial.core.vec3 import Mat3, Vec3

__all__ = ['FiniteTimeObserver', 'Ftdo', 'observer_channel_step', 'nominal_accelerations',
           'ChannelGains', 'ChannelMemory', 'channel_memory', 'channel_resync', 'channel_step',
           'channel_input', 'FtdoSettings', 'ftdo_settings', 'FtdoMemory', 'ftdo_memory',
           'ftdo_resync', 'ftdo_step', 'ftdo_set_input']


#: what :func:`_solve_increasing` solves: e + dt c(e) = |r| of (9)/(10) ...
_E = 0
#: ... or Delta = lim tanh(k (|s| - Delta)) of (14)/(16)
_TANH = 1


@jitable
def _residual(kind: int, u: float, mag: float, p1: float, p2: float, p3: float, p4: float
              ) -> tuple[float, float]:
    """(value, slope) at u of the increasing function whose root :func:`_solve_increasing` seeks.

    ``_E``: u + p1 u^p3 + p2 u^p4 - mag (p1 = dt c_alpha, p2 = dt c_beta, p3 = alpha,
    p4 = beta); ``_TANH``: u - p1 tanh(p2 (mag - u)) (p1 = lim, p2 = k).
    """
    if kind == _E:
        ua, ub = u ** p3, u ** p4
        val = u + p1 * ua + p2 * ub - mag
        if not u > 0.0:
            return val, math.inf
        return val, 1.0 + (p1 * p3 * ua + p2 * p4 * ub) / u
    th = math.tanh(p2 * (mag - u))
    return u - p1 * th, 1.0 + p1 * p2 * (1.0 - th * th)


@jitable
def _solve_increasing(kind: int, mag: float, hi: float, start: float, p1: float, p2: float,
                      p3: float, p4: float) -> float:
    """Root u in [0, hi] of the increasing :func:`_residual` (value <= 0 at 0, >= 0 at hi).

    Safeguarded Newton from ``start`` (hi if outside (0, hi)): a Newton step that leaves the
    bracket is replaced by bisection. From the previous step's root (the observers' warm
    start) it takes two or three iterations instead of about eight.
    """
    lo = 0.0
    u = start if 0.0 < start < hi else hi
    tol = 1e-14 * (1.0 + hi)
    for _ in range(60):
        val, slope = _residual(kind, u, mag, p1, p2, p3, p4)
        if abs(val) <= tol:
            return u
        if val < 0.0:
            lo = u
        else:
            hi = u
        nxt = u - val / slope if slope > 0.0 else lo - 1.0
        u = nxt if lo < nxt < hi else 0.5 * (lo + hi)
        if hi - lo <= tol:
            return u
    return u


@jitable
def _sig(h: float, p: float) -> float:
    """h^[p] for one number."""
    return math.copysign(abs(h) ** p, h) if h != 0.0 else 0.0


@jitable
def _observer_axis(v: float, delta: float, e_prev: float, held: float, xi: float,
                   step_prev: float, dt: float, c_alpha: float, c_beta: float, alpha: float,
                   beta: float, eta_kappa: float, k: float, sgn: bool
                   ) -> tuple[float, float, float, float]:
    """One axis of :meth:`FiniteTimeObserver.step`: (xi, delta, e, Delta) after rate v."""
    r = v - delta - dt * (held + xi)
    e = 0.0
    if r != 0.0:  # e + dt c(e) = r
        e = math.copysign(_solve_increasing(_E, abs(r), abs(r), abs(e_prev), dt * c_alpha,
                                            dt * c_beta, alpha, beta), r)
    # (11)/(12): s = e' + c_alpha e^[alpha] + c_beta e^[beta]
    s = (e - e_prev) / dt + c_alpha * _sig(e, alpha) + c_beta * _sig(e, beta)
    lim = dt * eta_kappa
    if sgn:  # Delta = dt (eta + kappa) sgn(s - Delta)
        step = max(-lim, min(lim, s))
    elif s == 0.0:
        step = 0.0
    else:  # Delta = dt (eta + kappa) tanh(k (s - Delta))
        mag = abs(s)
        step = math.copysign(_solve_increasing(_TANH, mag, min(mag, lim), abs(step_prev), lim,
                                               k, 0.0, 0.0), s)
    return xi + step, v - e, e, step  # (14)/(16), (9)/(10)


@jitable
def observer_channel_step(v: Vec3, delta: Vec3, e_prev: Vec3, held: Vec3, xi: Vec3,
                          step_prev: Vec3, dt: float, c_alpha: Vec3, c_beta: Vec3,
                          alpha: float, beta: float, eta_kappa: Vec3, k: float, sgn: bool
                          ) -> tuple[Vec3, Vec3, Vec3, Vec3]:
    """One period of a three-axis FTDO channel: (xi, delta, e, Delta) after the rate v.

    The discretisation of :class:`FiniteTimeObserver` on floats; ``held`` is the nominal
    acceleration of the period, ``step_prev`` the previous Delta (the Newton warm start).
    """
    x0, d0, e0, s0 = _observer_axis(v[0], delta[0], e_prev[0], held[0], xi[0], step_prev[0], dt,
                                    c_alpha[0], c_beta[0], alpha, beta, eta_kappa[0], k, sgn)
    x1, d1, e1, s1 = _observer_axis(v[1], delta[1], e_prev[1], held[1], xi[1], step_prev[1], dt,
                                    c_alpha[1], c_beta[1], alpha, beta, eta_kappa[1], k, sgn)
    x2, d2, e2, s2 = _observer_axis(v[2], delta[2], e_prev[2], held[2], xi[2], step_prev[2], dt,
                                    c_alpha[2], c_beta[2], alpha, beta, eta_kappa[2], k, sgn)
    return (x0, x1, x2), (d0, d1, d2), (e0, e1, e2), (s0, s1, s2)


@jitable
def nominal_accelerations(thrust: float, torque: Vec3, rotation: Mat3, omega: Vec3,
                          mass: float, g: float, j: Mat3, jinv: Mat3) -> tuple[Vec3, Vec3]:
    """(a_chi [m/s^2] world, J^-1 (tau - Omega x J Omega) [rad/s^2] body) of a nominal wrench.

    a_chi = f R e3 / (M+m) - g e3 (Sec. III-A); f [N], tau [N m] body, R body -> world.
    """
    a_chi = (thrust * rotation[2] / mass, thrust * rotation[5] / mass,
             thrust * rotation[8] / mass - g)
    return a_chi, vec3.mul(jinv, vec3.sub(torque, vec3.cross(omega, vec3.mul(j, omega))))


class ChannelGains(NamedTuple):
    """One channel's gains: c_alpha, c_beta (per axis), alpha, beta, eta + kappa (per axis)."""

    c_alpha: Vec3
    c_beta: Vec3
    alpha: float
    beta: float
    eta_kappa: Vec3


class ChannelMemory(NamedTuple):
    """One FTDO channel's memory between periods, per axis (rate units: m/s or rad/s).

    ``xi`` the estimate (13)/(15) in acceleration units, ``delta`` and ``e`` of (9)/(10) after
    the last rate, ``held`` the nominal acceleration held over the period, ``step`` the last
    Delta (the tanh solve's warm start), ``started`` whether a first rate set ``delta``.
    """

    xi: Vec3
    delta: Vec3
    e: Vec3
    held: Vec3
    step: Vec3
    started: bool


@jitable
def channel_memory() -> ChannelMemory:
    """A channel that has seen nothing: xi(0) = 0."""
    z = (0.0, 0.0, 0.0)
    return ChannelMemory(z, z, z, z, z, False)


@jitable
def channel_resync(c: ChannelMemory) -> ChannelMemory:
    """After a gap: the measurement side restarts, the estimate xi stays.

    delta and e only make sense along an unbroken stream of samples; the disturbance they
    have estimated does not go away with a missing sample.
    """
    return ChannelMemory(c.xi, c.delta, c.e, (0.0, 0.0, 0.0), c.step, False)


@jitable
def channel_step(c: ChannelMemory, g: ChannelGains, v: Vec3, dt: float, k: float, sgn: bool
                 ) -> ChannelMemory:
    """The channel after the rate ``v`` measured now, ``dt`` [s] after the previous one.

    ``k`` the tanh gain, ``sgn`` whether sw is sgn.
    """
    if not c.started:
        return ChannelMemory(c.xi, v, (0.0, 0.0, 0.0), c.held, c.step, True)
    xi, delta, e, step = observer_channel_step(v, c.delta, c.e, c.held, c.xi, c.step, dt,
                                               g.c_alpha, g.c_beta, g.alpha, g.beta,
                                               g.eta_kappa, k, sgn)
    return ChannelMemory(xi, delta, e, c.held, c.step if sgn else step, True)


@jitable
def channel_input(c: ChannelMemory, held: Vec3) -> ChannelMemory:
    """The channel with ``held`` as the nominal acceleration from now to the next rate."""
    return ChannelMemory(c.xi, c.delta, c.e, held, c.step, c.started)


class FtdoSettings(NamedTuple):
    """The constants of both loops.

    From :class:`~fts_aerial.core.params.ObserverGains` and the vehicle: the gains of the chi
    and the Omega channel; the tanh gain k and whether sw is sgn; chi's gain m/(M+m) l [m];
    M+m [kg]; g [m/s^2]; J and J^-1 (row-major); whether velocities are interval means
    (:func:`ftdo_set_input`).
    """

    chi: ChannelGains
    omega: ChannelGains
    switching_gain: float
    sgn: bool
    chi_gain_m: float
    mass_kg: float
    gravity_m_s2: float
    inertia: Mat3
    inertia_inv: Mat3
    velocity_is_interval_mean: bool


def ftdo_settings(vehicle: VehicleParams, gains: ObserverGains, *,
                  velocity_is_interval_mean: bool = True) -> FtdoSettings:
    """The settings of ``vehicle``'s observer with ``gains``."""
    g = gains
    return FtdoSettings(
        ChannelGains(vec3.vec(g.c_alpha_chi), vec3.vec(g.c_beta_chi), float(g.alpha_chi),
                     float(g.beta_chi), vec3.vec(g.eta_kappa_chi)),
        ChannelGains(vec3.vec(g.c_alpha_omega), vec3.vec(g.c_beta_omega), float(g.alpha_omega),
                     float(g.beta_omega), vec3.vec(g.eta_kappa_omega)),
        float(g.switching_gain), Switching(g.switching) is Switching.SGN,
        vehicle.mass_payload_kg / vehicle.total_mass_kg * vehicle.cable_length_m,
        float(vehicle.total_mass_kg), float(vehicle.gravity_m_s2), vec3.mat(vehicle.inertia),
        vec3.mat(np.linalg.inv(vehicle.inertia)), bool(velocity_is_interval_mean))


class FtdoMemory(NamedTuple):
    """Both loops' memory.

    The chi channel, the Omega channel and the last a_chi [m/s^2, world] (the interval mean's
    other half).
    """

    chi: ChannelMemory
    omega: ChannelMemory
    a_chi_prev: Vec3
    has_a_chi_prev: bool


@jitable
def ftdo_memory() -> FtdoMemory:
    """Both loops from xi = 0."""
    return FtdoMemory(channel_memory(), channel_memory(), (0.0, 0.0, 0.0), False)


@jitable
def ftdo_resync(m: FtdoMemory) -> FtdoMemory:
    """After a gap in the state stream: both loops' integrators restart, the estimates stay."""
    return FtdoMemory(channel_resync(m.chi), channel_resync(m.omega), m.a_chi_prev, False)


@jitable
def ftdo_step(m: FtdoMemory, s: FtdoSettings, velocity: Vec3, swing: tuple[float, float],
              swing_rate: tuple[float, float], omega: Vec3, dt: float
              ) -> tuple[FtdoMemory, Vec3, Vec3]:
    """Feed the state: (memory, a_dis_hat (13) [m/s^2] world, tau_dis_hat (15) [N m] body).

    gamma' [m/s] world, Theta [rad], Theta' [rad/s], Omega [rad/s] body; dt [s]. The chi
    channel observes chi' = gamma' + m/(M+m) l p' (Sec. III-A).
    """
    chi_rate = vec3.axpy(s.chi_gain_m, payload_offset_rate(swing, swing_rate), velocity)
    chi = channel_step(m.chi, s.chi, chi_rate, dt, s.switching_gain, s.sgn)
    om = channel_step(m.omega, s.omega, omega, dt, s.switching_gain, s.sgn)
    return FtdoMemory(chi, om, m.a_chi_prev, m.has_a_chi_prev), chi.xi, \
        vec3.mul(s.inertia, om.xi)


@jitable
def ftdo_set_input(m: FtdoMemory, s: FtdoSettings, thrust: float, torque: Vec3,
                   rotation: Mat3, omega: Vec3) -> FtdoMemory:
    """The memory with the nominal wrench (f [N], tau [N m] body) applied from now on.

    R body -> world. With interval-mean velocities (backward differences of mocap positions,
    as the estimator makes them) the measured velocity change between two samples is made by
    the inputs of the two periods before, half each: the chi channel then holds the mean of
    the last two nominal accelerations, so that a change of input is not taken for a
    disturbance.
    """
    a_chi, a_omega = nominal_accelerations(thrust, torque, rotation, omega, s.mass_kg,
                                           s.gravity_m_s2, s.inertia, s.inertia_inv)
    held = a_chi
    if s.velocity_is_interval_mean and m.has_a_chi_prev:
        prev = m.a_chi_prev
        held = (0.5 * (a_chi[0] + prev[0]), 0.5 * (a_chi[1] + prev[1]),
                0.5 * (a_chi[2] + prev[2]))
    return FtdoMemory(channel_input(m.chi, held), channel_input(m.omega, a_omega), a_chi, True)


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
        self.gains = ChannelGains(vec3.vec(c_alpha), vec3.vec(c_beta), float(alpha),
                                  float(beta), vec3.vec(eta_kappa))
        self.switching_gain = float(switching_gain)
        self.reset()

    def reset(self) -> None:
        """Forget everything; xi(0) = 0."""
        self.memory = channel_memory()

    def resync(self) -> None:
        """Restart the measurement side after a gap, keeping the estimate xi."""
        self.memory = channel_resync(self.memory)

    def step(self, v: Vec3, dt: float) -> Vec3:
        """Take the rate v measured now, return the disturbance estimate xi (acceleration units).

        The nominal acceleration that acted since the previous call is the one given to
        :meth:`set_input` after that call.
        """
        if self.memory.started and not dt > 0.0:
            raise ValueError(f'observer step must be positive, got {dt}')
        self.memory = channel_step(self.memory, self.gains, vec3.vec(v), dt,
                                   self.switching_gain, self.switching is Switching.SGN)
        return self.memory.xi

    def set_input(self, nominal_acceleration: np.ndarray | Vec3) -> None:
        """The nominal acceleration held from now until the next :meth:`step`."""
        self.memory = channel_input(self.memory, vec3.vec(nominal_acceleration))


class Ftdo:
    """Both FTDO loops of Theorem 1 for one vehicle.

    :meth:`step` takes the estimated state and returns (a_dis_hat [m/s^2, world],
    tau_dis_hat [N m, body]); :meth:`set_input` records the nominal wrench the controller
    applies. Both work on floats (:mod:`fts_aerial.core.vec3`); ``set_input`` also takes arrays.
    The memory is an :class:`FtdoMemory` advanced by :func:`ftdo_step` and
    :func:`ftdo_set_input` (those the campaign's kernel compiles).

    The translational loop observes the virtual signal of Sec. III-A,
    chi = gamma + m/(M+m) l (p + e3) with the payload offset p of
    :func:`~fts_aerial.core.plant.payload_offset`, through its rate chi' = gamma' + m/(M+m) l p'.
    """

    def __init__(self, vehicle: VehicleParams, gains: ObserverGains, *,
                 velocity_is_interval_mean: bool = True) -> None:
        self.vehicle = vehicle
        self.settings = ftdo_settings(vehicle, gains,
                                      velocity_is_interval_mean=velocity_is_interval_mean)
        self.memory = ftdo_memory()

    def reset(self) -> None:
        """Restart both loops from xi = 0."""
        self.memory = ftdo_memory()

    def resync(self) -> None:
        """After a gap in the state stream: restart both loops' integrators, keep the estimates."""
        self.memory = ftdo_resync(self.memory)

    def step(self, velocity: Vec3, swing: Sequence[float], swing_rate: Sequence[float],
             angular_velocity: Vec3, dt: float) -> tuple[Vec3, Vec3]:
        """Feed the current state; return (a_dis_hat (13), tau_dis_hat (15)).

        gamma' [m/s] world, Theta [rad], Theta' [rad/s], Omega [rad/s] body; dt [s].
        """
        if not dt > 0.0 and (self.memory.chi.started or self.memory.omega.started):
            raise ValueError(f'observer step must be positive, got {dt}')
        self.memory, a_dis, tau_dis = ftdo_step(
            self.memory, self.settings, vec3.vec(velocity), (float(swing[0]), float(swing[1])),
            (float(swing_rate[0]), float(swing_rate[1])), vec3.vec(angular_velocity), dt)
        return a_dis, tau_dis

    def set_input(self, thrust: float, torque: np.ndarray | Vec3, rotation: np.ndarray | Mat3,
                  angular_velocity: np.ndarray | Vec3) -> None:
        """Record the nominal wrench (f [N], tau [N m]) applied from now on.

        ``rotation`` is R (body -> world), as a (3, 3) array or a :data:`vec3.Mat3`
        (:func:`ftdo_set_input`).
        """
        self.memory = ftdo_set_input(self.memory, self.settings, float(thrust),
                                     vec3.vec(torque), vec3.mat(rotation),
                                     vec3.vec(angular_velocity))
