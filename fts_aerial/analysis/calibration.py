"""Thrust calibration of the MAVLink bridge from a flight log (``fts-analyze --calibrate-thrust``).

The bridge turns the commanded collective thrust f_cmd [N] into PX4's normalised thrust u with
its model (``thrust_model``, ``hover_throttle``); the vehicle turns u back into the thrust it
really gives. Near hover the emulated PX4 and a real one are modelled as

    f_true = u W / u_h                                     [N]   (hover model)
    f_true = u^2 F                                          [N]   (quadratic model)

with W = (M + m) g the weight [N], u_h the vehicle's true hover throttle [-] and F the thrust
at full throttle [N]. Along world z, with c = (R e3)_z the vertical component of the thrust
axis, the system obeys (M + m)(g + a_z) = f_true c + d_ext, and the FTDO estimates what the
controller's model f_cmd c misses: d_z = (M + m) a_dis_hat_z -> (M + m)(g + a_z) - f_cmd c
(/fts/disturbance/force, world, N). With no other vertical disturbance (d_ext = 0: no wind, no
damage), every converged sample gives one measurement of the thrust the vehicle gave,

    f_i = (f_cmd,i c_i + d_z,i) / c_i = u_i W x        [N],  x = 1 / u_h  [-]

which is linear in x, so x is fitted by least squares over the samples in hover and slow climbs:
x_hat = sum(z_i f_i) / sum(z_i^2), z_i = u_i W. The standard error takes the residuals'
correlation from one sample to the next into account (the FTDO's estimate is smooth, so 100 Hz
samples are not independent): s^2 = sum(r_i^2) / (n - 1), se(x_hat) = s / sqrt(sum(z_i^2)) *
sqrt(n / n_eff), n_eff = n (1 - rho) / (1 + rho), rho the lag-one autocorrelation of r. Then
u_h = 1 / x_hat and its 95 % interval is [1 / (x_hat + 1.96 se), 1 / (x_hat - 1.96 se)].
The vertical acceleration gives an independent measurement of the same thrust,
f_i^acc = (M + m)(g + a_z,i) / c_i, fitted the same way as a cross-check.

Samples used (:class:`HoverWindow`): the vehicle flying (OFFBOARD on, when the log says) for at
least ``settle_s``, before the first damage event, with |v_z|, |a_z| and the tilt small, the
FTDO's estimate slowly varying, and u away from its clamps.

This module's maths needs numpy only; :func:`thrust_log_from_bag` reads a bag (imported lazily).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fts_aerial.bag.errors import BagError
from fts_aerial.core.autopilot import (THRUST_HOVER, THRUST_QUADRATIC, thrust_normalise)

__all__ = ['HoverWindow', 'ThrustLog', 'ThrustFit', 'CalibrationError', 'select_hover',
           'fit_linear_gain', 'fit_hover_throttle', 'calibrate', 'thrust_log_from_bag',
           'overlay_yaml', 'BRIDGE_NODE']

#: the bridge's node name (its /diagnostics status and its parameter section)
BRIDGE_NODE = '/fts/mavlink_bridge'
#: 97.5 % quantile of the standard normal distribution
Z_95 = 1.959963984540054


class CalibrationError(ValueError):
    """The log cannot give a calibration (too few usable samples, a degenerate fit)."""


@dataclass(frozen=True)
class HoverWindow:
    """What makes a sample usable: hover or a slow climb, converged FTDO, no clamp.

    Attributes:
        settle_s: skipped after the flight starts (FTDO and climb-out) [s].
        max_speed_m_s: |v_z| bound [m/s].
        max_accel_m_s2: |a_z| bound, a_z smoothed over ``smooth_s`` [m/s^2].
        max_tilt_rad: tilt of the thrust axis from vertical [rad].
        max_disturbance_rate: |d(d_z)/dt| bound as a fraction of W per second [1/s].
        smooth_s: width of the moving average applied to a_z and d(d_z)/dt [s].
        min_samples: fewer usable samples than this is an error.
    """

    settle_s: float = 2.0
    max_speed_m_s: float = 0.25
    max_accel_m_s2: float = 0.25
    max_tilt_rad: float = math.radians(10.0)
    max_disturbance_rate: float = 0.05
    smooth_s: float = 0.2
    min_samples: int = 200


@dataclass(frozen=True)
class ThrustLog:
    """One flight's samples on one time base (each array (n,), time in seconds).

    Attributes:
        t_s: sample times [s].
        thrust_cmd_n: commanded collective thrust f_cmd (/fts/cmd) [N].
        normalised: u the bridge sent, [0, 1].
        disturbance_z_n: the FTDO's d_z (/fts/disturbance/force, world z) [N].
        velocity_z_m_s: v_z (world) [m/s].
        thrust_axis_z: c = (R e3)_z [-].
        flying: the vehicle under offboard control (and not yet damaged).
        flight_start_s: when it started flying [s].
        hover_thrust_n: W = (M + m) g [N].
        total_mass_kg: M + m [kg].
        gravity_m_s2: g [m/s^2].
        thrust_model: the bridge's model in the log ('hover' or 'quadratic').
        hover_throttle: the bridge's hover throttle in the log.
        max_thrust_n: the bridge's quadratic-model F [N].
        thrust_clamp_n: the bridge's thrust clamp [N].
        source: where the log came from (a bag path).
        damage_s: the first damage event [s] (``flying`` ends there), None without one.
    """

    t_s: np.ndarray
    thrust_cmd_n: np.ndarray
    normalised: np.ndarray
    disturbance_z_n: np.ndarray
    velocity_z_m_s: np.ndarray
    thrust_axis_z: np.ndarray
    flying: np.ndarray
    flight_start_s: float
    hover_thrust_n: float
    total_mass_kg: float
    gravity_m_s2: float
    thrust_model: str
    hover_throttle: float
    max_thrust_n: float
    thrust_clamp_n: float
    source: str = ''
    damage_s: float | None = None

    def acceleration_z(self, smooth_s: float) -> np.ndarray:
        """a_z = dv_z/dt [m/s^2], central differences, moving average over ``smooth_s``."""
        return _smooth(self.t_s, np.gradient(self.velocity_z_m_s, self.t_s), smooth_s)

    def thrust_from_ftdo(self) -> np.ndarray:
        """f_i = (f_cmd c + d_z) / c [N], the thrust the vehicle gave by the FTDO."""
        return (self.thrust_cmd_n * self.thrust_axis_z + self.disturbance_z_n) / \
            self.thrust_axis_z

    def thrust_from_acceleration(self, smooth_s: float) -> np.ndarray:
        """f_i^acc = (M + m)(g + a_z) / c [N], the same by the vertical acceleration."""
        return self.total_mass_kg * (self.gravity_m_s2 + self.acceleration_z(smooth_s)) / \
            self.thrust_axis_z


@dataclass(frozen=True)
class LinearGain:
    """Least-squares fit of y = x z: x_hat, its standard error, the residuals' figures."""

    x: float
    standard_error: float
    samples: int
    effective_samples: float
    residual_rms: float


@dataclass(frozen=True)
class ThrustFit:
    """The calibration: the hover throttle with its confidence, and the cross-checks.

    Attributes:
        hover_throttle: fitted u_h [-].
        standard_error: se(u_h) [-] (delta method, correlation-corrected).
        interval_95: 95 % interval of u_h.
        samples, effective_samples: samples used, and their independent equivalent.
        residual_rms_n: rms of f_i - u_i W / u_h [N].
        hover_throttle_acc: u_h from the vertical acceleration instead of the FTDO.
        max_thrust_n: F of the quadratic model fitted to the same samples [N].
        residual_rms_quadratic_n: rms residual of that fit [N].
        old_model, old_hover_throttle: the bridge's model in the log.
        disturbance_before: mean d_z / W over the samples (the thrust error the FTDO saw).
        source: the log's path.
    """

    hover_throttle: float
    standard_error: float
    interval_95: tuple[float, float]
    samples: int
    effective_samples: float
    residual_rms_n: float
    hover_throttle_acc: float
    max_thrust_n: float
    residual_rms_quadratic_n: float
    old_model: str
    old_hover_throttle: float
    disturbance_before: float
    source: str = ''


def _smooth(t_s: np.ndarray, y: np.ndarray, width_s: float) -> np.ndarray:
    """Centred moving average of ``y`` over ``width_s`` (samples about evenly spaced)."""
    if len(t_s) < 3 or width_s <= 0.0:
        return y
    dt = float(np.median(np.diff(t_s)))
    k = max(1, int(round(width_s / dt))) if dt > 0.0 else 1
    if k <= 1:
        return y
    kernel = np.ones(k) / k
    padded = np.pad(y, (k // 2, k - 1 - k // 2), mode='edge')
    return np.convolve(padded, kernel, mode='valid')


def select_hover(log: ThrustLog, window: HoverWindow = HoverWindow()) -> np.ndarray:
    """Boolean mask of the samples in hover and slow climbs (:class:`HoverWindow`)."""
    a_z = log.acceleration_z(window.smooth_s)
    d_rate = _smooth(log.t_s, np.gradient(log.disturbance_z_n, log.t_s), window.smooth_s)
    finite = np.isfinite(log.thrust_cmd_n) & np.isfinite(log.disturbance_z_n) & \
        np.isfinite(log.velocity_z_m_s) & np.isfinite(a_z) & np.isfinite(log.thrust_axis_z)
    return (finite & log.flying & (log.t_s >= log.flight_start_s + window.settle_s)
            & (np.abs(log.velocity_z_m_s) <= window.max_speed_m_s)
            & (np.abs(a_z) <= window.max_accel_m_s2)
            & (log.thrust_axis_z >= math.cos(window.max_tilt_rad))
            & (np.abs(d_rate) <= window.max_disturbance_rate * log.hover_thrust_n)
            & (log.normalised > 1e-3) & (log.normalised < 1.0 - 1e-3)
            & (log.thrust_cmd_n < log.thrust_clamp_n))


def fit_linear_gain(z: np.ndarray, y: np.ndarray) -> LinearGain:
    """Least squares of y = x z through the origin, with a correlation-corrected error.

    x_hat = sum(z y) / sum(z^2); r = y - x_hat z; s^2 = sum(r^2) / (n - 1);
    se = s / sqrt(sum(z^2)) * sqrt(n / n_eff), n_eff = n (1 - rho) / (1 + rho), rho the
    lag-one autocorrelation of r (clipped to [0, 0.999]).
    """
    z = np.asarray(z, dtype=float)
    y = np.asarray(y, dtype=float)
    n = len(z)
    szz = float(np.dot(z, z))
    if n < 2 or not szz > 0.0:
        raise CalibrationError(f'cannot fit with {n} samples')
    x = float(np.dot(z, y)) / szz
    r = y - x * z
    s2 = float(np.dot(r, r)) / (n - 1)
    rc = r - r.mean()
    den = float(np.dot(rc, rc))
    rho = float(np.dot(rc[1:], rc[:-1])) / den if den > 0.0 else 0.0
    rho = min(0.999, max(0.0, rho))
    n_eff = n * (1.0 - rho) / (1.0 + rho)
    se = math.sqrt(s2 / szz) * math.sqrt(n / max(n_eff, 1.0))
    return LinearGain(x=x, standard_error=se, samples=n, effective_samples=n_eff,
                      residual_rms=math.sqrt(float(np.mean(r * r))))


def fit_hover_throttle(normalised: np.ndarray, thrust_n: np.ndarray, hover_thrust_n: float
                       ) -> tuple[float, float, tuple[float, float], LinearGain]:
    """(u_h, se(u_h), 95 % interval, the fit of x = 1 / u_h) from f_i = u_i W x.

    se(u_h) = se(x) / x^2 (delta method); the interval is the image of x_hat -+ 1.96 se.
    """
    g = fit_linear_gain(np.asarray(normalised) * hover_thrust_n, thrust_n)
    if not g.x > 0.0:
        raise CalibrationError(f'the fitted 1/u_h is {g.x:.4g}, not positive')
    u_h = 1.0 / g.x
    lo_x, hi_x = g.x + Z_95 * g.standard_error, g.x - Z_95 * g.standard_error
    interval = (1.0 / lo_x, 1.0 / hi_x if hi_x > 0.0 else math.inf)
    return u_h, g.standard_error / g.x ** 2, interval, g


def calibrate(log: ThrustLog, window: HoverWindow = HoverWindow()) -> ThrustFit:
    """Fit the hover model (and the quadratic one, as a cross-check) to a log."""
    mask = select_hover(log, window)
    n = int(mask.sum())
    if n < window.min_samples:
        why = 'fly a longer hover' if log.damage_s is None else \
            (f'the rotor damage at {log.damage_s - log.flight_start_s:.1f} s into the flight '
             'ends the usable part: calibrate from a flight with healthy rotors')
        raise CalibrationError(f'{n} samples in hover or slow climbs, {window.min_samples} '
                               f'needed ({why})')
    u = log.normalised[mask]
    f_ftdo = log.thrust_from_ftdo()[mask]
    f_acc = log.thrust_from_acceleration(window.smooth_s)[mask]
    u_h, se, interval, g = fit_hover_throttle(u, f_ftdo, log.hover_thrust_n)
    u_h_acc = fit_hover_throttle(u, f_acc, log.hover_thrust_n)[0]
    quad = fit_linear_gain(u * u, f_ftdo)
    return ThrustFit(
        hover_throttle=u_h, standard_error=se, interval_95=interval, samples=n,
        effective_samples=g.effective_samples, residual_rms_n=g.residual_rms,
        hover_throttle_acc=u_h_acc, max_thrust_n=quad.x,
        residual_rms_quadratic_n=quad.residual_rms, old_model=log.thrust_model,
        old_hover_throttle=log.hover_throttle,
        disturbance_before=float(np.mean(log.disturbance_z_n[mask])) / log.hover_thrust_n,
        source=log.source)


def overlay_yaml(fit: ThrustFit) -> str:
    """The bridge's parameter overlay (ROS 2 YAML) with where it came from."""
    lo, hi = fit.interval_95
    return (f'# Thrust model of the MAVLink bridge, fitted by fts-analyze --calibrate-thrust\n'
            f'# from {fit.source}\n'
            f'# was: {fit.old_model}, hover_throttle {fit.old_hover_throttle:.4f}; fitted '
            f'{fit.hover_throttle:.4f} (95 %: {lo:.4f} .. {hi:.4f}) from {fit.samples} '
            f'samples in hover and slow climbs\n'
            f'{BRIDGE_NODE}:\n'
            f'  ros__parameters:\n'
            f'    thrust_model: hover\n'
            f'    hover_throttle: {fit.hover_throttle:.4f}\n')


def _hold(base_ns: np.ndarray, stamps_ns: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Zero-order hold of ``values`` at the base times (the first one before the series)."""
    order = np.argsort(stamps_ns, kind='stable')
    idx = np.searchsorted(stamps_ns[order], base_ns, side='right') - 1
    return values[order][np.clip(idx, 0, len(values) - 1)]


def _bridge_model(status_values: dict[str, str], path: str) -> tuple[str, float, float]:
    """(thrust_model, hover_throttle, thrust_max_n) from the bridge's /diagnostics values."""
    try:
        kind = status_values['thrust_model']
        hover = float(status_values['hover_throttle'])
        clamp = float(status_values['thrust_max_n'])
    except (KeyError, ValueError) as exc:
        raise BagError(path, f'the bridge\'s /diagnostics lack its thrust model ({exc})') \
            from None
    if kind not in ('hover', 'quadratic'):
        raise BagError(path, f'the bridge reports an unknown thrust model {kind!r}')
    return kind, hover, clamp


def thrust_log_from_bag(path: str | Path, vehicle: Any, *, truth: bool = True) -> ThrustLog:
    """Read what the calibration needs from a bag, on the FTDO's time base.

    /fts/cmd (f_cmd), /fts/disturbance/force (d_z), /sim/truth/odom or else /fts/state/odom
    (v_z and the attitude), the bridge's /diagnostics (its thrust model: u is that model applied
    to f_cmd, clamped as the bridge clamps it), /fts/vehicle/offboard_active (flying; without it
    the flight starts at the first command), /sim/rotor_health or the bag's damage record (the
    first damage event ends the usable part). ``vehicle`` is a
    :class:`fts_aerial.core.params.VehicleParams`; ``truth=False`` takes the estimator's
    odometry even where the simulated plant's is there (as in the field). BagError names a
    missing topic.
    """
    from fts_aerial.bag.reader import BagReader
    from msg_adapters.ros import float_array_from_msg, odom_from_msg, time_to_ns, \
        vector3_from_msg

    path = str(path)
    with BagReader(path) as bag:
        present = set(bag.topics())
        meta = bag.metadata('fts_aerial') or {}
        odom_topic = '/sim/truth/odom' if truth and '/sim/truth/odom' in present \
            else '/fts/state/odom'
        need = ['/fts/cmd', '/fts/disturbance/force', odom_topic, '/diagnostics']
        missing = [t for t in need if t not in present]
        if missing:
            raise BagError(path, f'bag lacks {", ".join(missing)} (a calibration needs the '
                           'commands, the FTDO estimate, odometry and the bridge\'s diagnostics)')
        cmd: list[tuple[int, float]] = []
        dist: list[tuple[int, float]] = []
        odom: list[tuple[int, float, float]] = []
        offboard: list[tuple[int, bool]] = []
        health: list[tuple[int, np.ndarray]] = []
        bridge: dict[str, str] | None = None
        topics = need + [t for t in ('/fts/vehicle/offboard_active', '/sim/rotor_health')
                         if t in present]
        for m in bag.messages(topics):
            msg = m.message
            if m.topic == '/fts/cmd':
                cmd.append((time_to_ns(msg.header.stamp), float(msg.wrench[0].force.z)))
            elif m.topic == '/fts/disturbance/force':
                stamp, vec, _ = vector3_from_msg(msg)
                dist.append((stamp, float(vec[2])))
            elif m.topic == odom_topic:
                stamp, state = odom_from_msg(msg)
                odom.append((stamp, float(state.velocity[2]), float(state.rotation[2, 2])))
            elif m.topic == '/diagnostics':
                for status in msg.status:
                    if status.name == BRIDGE_NODE:
                        bridge = {kv.key: kv.value for kv in status.values}
            elif m.topic == '/fts/vehicle/offboard_active':
                offboard.append((int(m.log_time_ns), bool(msg.data)))
            else:
                health.append((int(m.log_time_ns), float_array_from_msg(msg)))
    if bridge is None:
        raise BagError(path, f'bag holds no /diagnostics of {BRIDGE_NODE} (the thrust model '
                       'in use): was the bridge in the graph?')
    for name, rows in (('/fts/cmd', cmd), ('/fts/disturbance/force', dist), (odom_topic, odom)):
        if len(rows) < 2:
            raise BagError(path, f'bag holds {len(rows)} messages on {name}')
    kind, hover, clamp = _bridge_model(bridge, path)
    base = np.array([s for s, _ in dist], dtype=np.int64)
    order = np.argsort(base, kind='stable')
    base = base[order]
    d_z = np.array([v for _, v in dist])[order]
    keep = np.concatenate(([True], np.diff(base) > 0))  # one sample per stamp
    base, d_z = base[keep], d_z[keep]
    f_cmd = _hold(base, np.array([s for s, _ in cmd], dtype=np.int64),
                  np.array([v for _, v in cmd]))
    o_ns = np.array([s for s, _, _ in odom], dtype=np.int64)
    v_z = _hold(base, o_ns, np.array([v for _, v, _ in odom]))
    c = _hold(base, o_ns, np.array([v for _, _, v in odom]))
    model = THRUST_HOVER if kind == 'hover' else THRUST_QUADRATIC
    w = vehicle.hover_thrust_n
    u = np.array([thrust_normalise(model, w, hover, vehicle.max_thrust_n,
                                   min(max(f, 0.0), clamp)) for f in f_cmd])
    t0 = int(base[0])
    t_s = (base - t0) * 1e-9
    if offboard:
        on_ns = np.array([s for s, _ in offboard], dtype=np.int64)
        flying = _hold(base, on_ns, np.array([v for _, v in offboard])) & (base >= on_ns[0])
    else:
        flying = base >= int(min(s for s, _ in cmd))
    if not flying.any():
        raise BagError(path, 'the vehicle never flew under offboard control in this bag')
    start_s = float(t_s[np.argmax(flying)])
    damage_ns = _first_damage_ns(meta, health)
    if damage_ns is not None:
        flying = flying & (base < damage_ns)
    damage_s = None if damage_ns is None else (damage_ns - t0) * 1e-9
    return ThrustLog(t_s=t_s, thrust_cmd_n=f_cmd, normalised=u, disturbance_z_n=d_z,
                     velocity_z_m_s=v_z, thrust_axis_z=c, flying=flying,
                     flight_start_s=start_s, hover_thrust_n=w,
                     total_mass_kg=vehicle.total_mass_kg, gravity_m_s2=vehicle.gravity_m_s2,
                     thrust_model=kind, hover_throttle=hover, max_thrust_n=vehicle.max_thrust_n,
                     thrust_clamp_n=clamp, source=path, damage_s=damage_s)


def _first_damage_ns(meta: dict[str, Any], health: list[tuple[int, np.ndarray]]
                     ) -> int | None:
    """When the first damage event happened (bag clock, ns), None without one."""
    if isinstance(meta.get('damage'), list) and meta['damage']:
        return min(int(d['stamp_ns']) for d in meta['damage'])
    for stamp, z in health:
        if np.any(np.abs(np.asarray(z, dtype=float) - 1.0) > 1e-12):
            return stamp
    return None
