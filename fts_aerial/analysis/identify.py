"""The world's parameters from a flight log (``fts-analyze LOG --identify``).

A lab flies its own vehicle; the campaigns should fly that vehicle's world. This module reads
what a field log has (never a simulator's truth topics) and fits, each with a 95 % interval and
a fit-quality figure, or says why the log cannot give it:

- ``mocap.latency_s``: capture to delivery, the recorder's receive time minus each frame's
  capture stamp (the median; the interval of the median from the order statistics);
- ``mocap.position_noise_std_m``, ``mocap.orientation_noise_std_rad``: the frames' white noise,
  from their second differences on the frame grid (sigma^2 = mean(d2^2) / 6: a second
  difference of white noise has variance 6 sigma^2, and the motion's own is ~a dt^2, far
  below; glitches beyond 5 robust sigmas left out); the interval by a moving-block bootstrap;
- ``imu.gyro_noise_density``: the gyro's white noise at rest (before take-off: the true rate is
  zero there), std / sqrt(rate); the interval from the chi-square distribution;
- ``motors.time_constant_up_s`` and ``_down_s``: the accelerometer's specific force along the
  thrust axis against the commanded thrust through a first-order lag (tau up while rising,
  tau down = 2 tau up while falling, the sources' ratio: the collective thrust mixes rotors
  speeding up and slowing down, so a log fixes the scale, not the two apart), the model's
  response averaged over each report's period (an accelerometer reports its period's mean),
  beside the vehicle's own axial inflow and its angular acceleration, with autoregressive
  noise (the prediction-error fit); the interval where the innovations' sum of squares rises
  by chi-square(1, 95 %), joined with a bootstrap over stretches of the flight. Not identified
  where the commands are mostly the loop's answer to forces the model does not know (the
  turbulence's axial inflow): there a direct fit in closed loop is biased by any error of its
  noise model, and its interval does not know it;
- ``drag.rotor_drag_coefficient``: the accelerometer across the thrust axis against the
  smoothed velocity in the body frame, M s_xy = -k v_xy - k_b |v| v_xy + T d_xy (the frame's
  drag k_b beside, the cable's pull from the mocap payload, T = m g; k = k_r sum w at hover);
  the interval with what a slow force the model does not know (moving air) could move k; and
  ``wind.turbulence.intensity_m_s``: that slow force over k, the air speed that would explain
  it, at most (the interval from 0);
- the hover throttle: from the bridge's thrust model with ``--calibrate-thrust``'s fit (bags
  of the sitl or field graph), or from PX4's own thrust setpoint in hover (``.ulg``), beside
  PX4's ``hover_thrust_estimate`` where the log has one.

``LOG`` is one of our MCAP bags or a PX4 flight log (``.ulg``, read with pyulog: sensor_combined,
vehicle_local_position, vehicle_thrust_setpoint or actuator_controls_0, vehicle_land_detected,
hover_thrust_estimate). The result is a parameter overlay that fts-sim, fts-campaign and
fts-bringup accept (:func:`overlay_yaml`). docs/identification.md gives the methods and what the
known-parameter bags give back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

__all__ = ['Estimate', 'FlightRecord', 'identify', 'record_from_bag', 'record_from_ulg',
           'overlay_yaml', 'IdentifyError', 'first_order_response', 'world_values']

#: 97.5 % quantile of the standard normal; chi-square(1) 95 % quantile
Z_95 = 1.959963984540054
CHI2_1_95 = 3.841458820694124


class IdentifyError(ValueError):
    """The log cannot be read for an identification (no such file, no usable topics)."""


@dataclass
class Estimate:
    """One identified parameter: its value and 95 % interval, or why the log cannot give it.

    ``key``: where it goes in the overlay (``scenario.<key>`` of the plant, or
    ``mavlink_bridge.hover_throttle``); ``quality``: the fit's figure in words; ``figures``:
    the fit's figures by name, for a program (the lag's ``feedback_share``, the drag's
    ``slow_force_n``, ...).
    """

    key: str
    unit: str
    value: float | None = None
    low: float | None = None
    high: float | None = None
    quality: str = ''
    why_not: str | None = None
    figures: dict[str, float] = field(default_factory=dict)

    @property
    def identified(self) -> bool:
        """Whether the log gave a value."""
        return self.value is not None and self.why_not is None


@dataclass
class FlightRecord:
    """What an identification reads from a log: every series on one clock [ns], SI units.

    Mocap frames: capture stamps and receive (log) times, positions (world ENU, m) and
    quaternions (w, x, y, z); the IMU: stamps, body rates (FLU, rad/s), specific force (FLU,
    m/s^2, or None); commanded thrust [N, or PX4's normalised thrust for a .ulg]
    with the time it was applied; the estimator's velocity (world, m/s); the payload's mocap
    positions; the vehicle file's masses; PX4's hover samples and own hover estimate (.ulg);
    windows (start, end) [ns] where the vehicle rests on the floor.
    """

    source: str
    kind: str
    mocap_stamp_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    mocap_log_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    mocap_position_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    mocap_quaternion: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    payload_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    payload_position_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    mass_quad_kg: float | None = None
    mass_payload_kg: float | None = None
    imu_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    gyro_rad_s: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    accel_m_s2: np.ndarray | None = None
    cmd_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    thrust_cmd: np.ndarray = field(default_factory=lambda: np.zeros(0))
    odom_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    velocity_m_s: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    rest_windows_ns: list[tuple[int, int]] = field(default_factory=list)
    hover_throttle_px4: float | None = None
    hover_samples: np.ndarray | None = None  # PX4's normalised thrust in hover (.ulg)
    hover_fit: Any = None  # the bridge's calibration (an MCAP bag of the sitl/field graph)
    hover_why_not: str | None = None
    hover_speed_sum_rad_s: float | None = None  # sum of the rotors' speeds at hover (vehicle)


# ------------------------------------------------------------------------------------------
# the estimators


def _median_interval(x: np.ndarray) -> tuple[float, float, float]:
    """(median, 95 % interval of the median from the order statistics)."""
    s = np.sort(x)
    n = len(s)
    half = Z_95 * math.sqrt(n) / 2.0
    lo = int(max(0, math.floor(n / 2.0 - half)))
    hi = int(min(n - 1, math.ceil(n / 2.0 + half)))
    return float(np.median(s)), float(s[lo]), float(s[hi])


def estimate_latency(rec: FlightRecord) -> Estimate:
    """``mocap.latency_s`` from the frames' receive times minus their capture stamps."""
    est = Estimate('mocap.latency_s', 's')
    if rec.kind == 'ulg':
        est.why_not = 'a PX4 log has no motion capture'
        return est
    if len(rec.mocap_stamp_ns) < 20 or len(rec.mocap_log_ns) != len(rec.mocap_stamp_ns):
        est.why_not = 'the log has no mocap frames with both their capture and receive times'
        return est
    # in int nanoseconds, divided once: a constant latency comes back exactly, not rounded
    d = (rec.mocap_log_ns - rec.mocap_stamp_ns) / 1e9
    med, lo, hi = _median_interval(d)
    est.value, est.low, est.high = med, lo, hi
    est.quality = (f'{len(d)} frames; spread 2.5-97.5 %: {np.percentile(d, 2.5) * 1e3:.2f} .. '
                   f'{np.percentile(d, 97.5) * 1e3:.2f} ms')
    return est


def _frame_grid(stamps: np.ndarray) -> tuple[np.ndarray, float]:
    """Indices k with frames k, k+1, k+2 one period apart, and the period [s]."""
    dt = np.diff(stamps)
    if len(dt) < 3:
        return np.zeros(0, dtype=int), 0.0
    period = float(np.median(dt))
    ok = np.abs(dt - period) < 0.1 * period
    k = np.nonzero(ok[:-1] & ok[1:])[0]
    return k, period * 1e-9


#: the frames' second differences beyond this many robust standard deviations are glitches
#: (a marker swap, a reflection), not the noise: left out (a normal sample loses 6e-7 of it)
_GLITCH_SIGMAS = 5.0
#: frames per block of the noise's bootstrap (a second difference shares frames with its
#: two neighbours), and the resamples
_NOISE_BLOCK = 50
_BOOTSTRAP_RESAMPLES = 1000


def _noise_sigma(d2: np.ndarray, rng: np.random.Generator) -> tuple[float, float, float]:
    """(sigma, 95 % interval) of white noise from its second differences d2 (n, columns).

    sigma^2 = mean(d2^2) / 6 pooled over the columns (a second difference of white noise has
    variance 6 sigma^2; the motion's own, a dt^2, is ~1e-5 m at lab accelerations), over the
    rows within :data:`_GLITCH_SIGMAS` of the robust scale 1.4826 MAD / sqrt(6). The interval:
    a moving-block bootstrap of the mean square (blocks of :data:`_NOISE_BLOCK` rows). The mean
    square, not the MAD: for normal noise it needs 2.7 times fewer frames for the same
    interval, and its bootstrap is exact where the MAD's is too narrow by a quarter.
    """
    centred = d2 - np.median(d2, axis=0)
    robust = float(1.4826 * np.median(np.abs(centred)) / math.sqrt(6.0))
    if robust > 0.0:
        d2 = d2[np.all(np.abs(centred) <= _GLITCH_SIGMAS * math.sqrt(6.0) * robust, axis=1)]
    square = (d2 ** 2).sum(axis=1)
    n, columns = square.shape[0], d2.shape[1]
    value = math.sqrt(float(square.mean()) / (6.0 * columns))
    block = min(_NOISE_BLOCK, n)
    sums = np.convolve(square, np.ones(block), mode='valid')  # every block's sum
    blocks = max(1, n // block)
    starts = rng.integers(0, len(sums), (_BOOTSTRAP_RESAMPLES, blocks))
    boots = np.sqrt(sums[starts].sum(axis=1) / (6.0 * columns * block * blocks))
    return value, float(np.percentile(boots, 2.5)), float(np.percentile(boots, 97.5))


def _rotvec_of_quats(q: np.ndarray) -> np.ndarray:
    """The rotation vectors of unit quaternions (n, 4) (w, x, y, z) [rad]."""
    w = np.clip(q[:, 0], -1.0, 1.0)
    v = q[:, 1:4]
    s = np.linalg.norm(v, axis=1)
    angle = 2.0 * np.arctan2(s, w)
    scale = np.where(s > 1e-12, angle / np.maximum(s, 1e-300), 2.0)
    return v * scale[:, None]


def _quat_rel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a^-1 b for unit quaternions row by row (w, x, y, z)."""
    aw, ax, ay, az = a[:, 0], -a[:, 1], -a[:, 2], -a[:, 3]
    bw, bx, by, bz = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=1)


def estimate_mocap_noise(rec: FlightRecord) -> list[Estimate]:
    """The frames' white noise on positions and on the orientation."""
    pos = Estimate('mocap.position_noise_std_m', 'm')
    rot = Estimate('mocap.orientation_noise_std_rad', 'rad')
    k, period = _frame_grid(rec.mocap_stamp_ns)
    if rec.kind == 'ulg':
        pos.why_not = rot.why_not = 'a PX4 log has no motion capture'
        return [pos, rot]
    if len(k) < 100:
        pos.why_not = rot.why_not = 'fewer than 100 frames on the frame grid'
        return [pos, rot]
    rng = np.random.default_rng(0)
    p = rec.mocap_position_m
    d2 = p[k + 2] - 2.0 * p[k + 1] + p[k]
    pos.value, pos.low, pos.high = _noise_sigma(d2, rng)
    pos.quality = f'{len(k)} second differences at {1.0 / period:.0f} Hz'
    q = rec.mocap_quaternion
    r1 = _rotvec_of_quats(_quat_rel(q[k], q[k + 1]))
    r2 = _rotvec_of_quats(_quat_rel(q[k + 1], q[k + 2]))
    rot.value, rot.low, rot.high = _noise_sigma(r2 - r1, rng)
    rot.quality = pos.quality
    floor = 1e-6  # what the motion's own second difference leaves at lab accelerations
    for est in (pos, rot):
        if est.value is not None and est.value < floor:
            est.quality += f'; below {floor:g}: the frames carry no noise this log resolves'
    return [pos, rot]


def estimate_gyro_noise(rec: FlightRecord) -> Estimate:
    """``imu.gyro_noise_density`` from the gyro at rest."""
    est = Estimate('imu.gyro_noise_density', 'rad/s/sqrt(Hz)')
    if len(rec.imu_ns) < 20:
        est.why_not = 'the log has no IMU reports'
        return est
    rate = 1e9 / float(np.median(np.diff(rec.imu_ns)))
    parts = []
    for a, b in rec.rest_windows_ns:
        sel = (rec.imu_ns >= a) & (rec.imu_ns < b)
        if sel.sum() >= 10:
            parts.append(rec.gyro_rad_s[sel] - rec.gyro_rad_s[sel].mean(axis=0))
    if not parts:
        est.why_not = ('the log has no rest before take-off (in flight the rate\'s own motion '
                       'is as large as the gyro\'s noise)')
        return est
    r = np.concatenate(parts)
    dof = r.size - 3 * len(parts)
    var = float((r ** 2).sum() / dof)
    sigma = math.sqrt(var)
    # chi-square interval, with the normal approximation for large dof
    lo_s = sigma / math.sqrt(1.0 + Z_95 * math.sqrt(2.0 / dof))
    hi_s = sigma / math.sqrt(max(1e-9, 1.0 - Z_95 * math.sqrt(2.0 / dof)))
    est.value, est.low, est.high = (s / math.sqrt(rate) for s in (sigma, lo_s, hi_s))
    est.quality = f'{len(r)} reports at rest ({len(parts)} windows) at {rate:.0f} Hz'
    return est


def first_order_response(cmd_ns: np.ndarray, cmd: np.ndarray, at_ns: np.ndarray,
                         tau_up: float, tau_down: float) -> np.ndarray:
    """A held command through a first-order lag (tau up while rising, down while falling).

    ``cmd`` holds from each ``cmd_ns`` to the next; the output starts at the first command;
    sampled at ``at_ns`` (sorted, >= cmd_ns[0]).
    """
    t = cmd_ns * 1e-9
    y0 = np.empty(len(cmd))
    y = float(cmd[0])
    for j in range(len(cmd)):
        y0[j] = y
        if j + 1 < len(cmd):
            u = float(cmd[j])
            tau = tau_up if u > y else tau_down
            y = u + (y - u) * math.exp(-(t[j + 1] - t[j]) / tau)
    j = np.clip(np.searchsorted(cmd_ns, at_ns, side='right') - 1, 0, len(cmd) - 1)
    u = cmd[j]
    tau = np.where(u > y0[j], tau_up, tau_down)
    return u + (y0[j] - u) * np.exp(-(at_ns - cmd_ns[j]) * 1e-9 / tau)


def _highpass(x: np.ndarray, width: int = 15) -> np.ndarray:
    """``x`` less its centred moving average over ``width`` samples (the slow part out)."""
    kernel = np.ones(width) / width
    pad = np.pad(x, width // 2, mode='edge')
    return x - np.convolve(pad, kernel, mode='valid')[:len(x)]


def _airborne(rec: FlightRecord, at_ns: np.ndarray) -> np.ndarray:
    """Whether the vehicle flies at ``at_ns``.

    Commanded above half the flight's median thrust for 0.5 s, its mocap height 5 cm above the
    lowest it stood, within the commands.
    """
    if len(rec.cmd_ns) == 0:
        return np.zeros(len(at_ns), dtype=bool)
    med = float(np.median(rec.thrust_cmd))
    j = np.clip(np.searchsorted(rec.cmd_ns, at_ns, side='right') - 1, 0, len(rec.cmd_ns) - 1)
    strong = rec.thrust_cmd[j] > 0.5 * med
    # held strong for the last 0.5 s
    t_weak = rec.cmd_ns[rec.thrust_cmd <= 0.5 * med]
    last_weak = np.searchsorted(t_weak, at_ns, side='right') - 1
    since = np.where(last_weak >= 0, at_ns - t_weak[np.clip(last_weak, 0, None)]
                     if len(t_weak) else at_ns - rec.cmd_ns[0], at_ns - rec.cmd_ns[0])
    ok = strong & (since > int(0.5e9)) & (at_ns > rec.cmd_ns[0] + int(0.5e9)) & \
        (at_ns < rec.cmd_ns[-1])
    if len(rec.mocap_stamp_ns):
        z = np.interp(at_ns, rec.mocap_stamp_ns, rec.mocap_position_m[:, 2])
        ok &= z > float(rec.mocap_position_m[:, 2].min()) + 0.05
    return ok


#: points per IMU period over which the lag's response is averaged (a report is the period's
#: mean)
_PERIOD_POINTS = 8

#: tau_down / tau_up of the motors: 2 in PX4's Gazebo models, RotorS and the CTU MRS F450 model
#: (0.025 / 0.0125). The collective thrust mixes rotors that speed up with rotors that slow down
#: at every attitude correction, so a log fixes the lag's scale, not the two constants apart.
MOTOR_DOWN_UP_RATIO = 2.0

#: the loop's answer: how far back [s] the lag fit's innovations are looked for in the
#: commanded thrust's changes (the position loop and the FTDO answer a force within about half
#: a second), and the share of those changes they may explain before the fit says that the log
#: cannot tell the lag from the loop's answer (:func:`_feedback_share`)
FEEDBACK_WINDOW_S = 0.5
FEEDBACK_SHARE_LIMIT = 0.1


# ------------------------------------------------------------------------------------------
# least squares with coloured noise (the lag's fit)

#: order of the autoregressive model of the fit's noise, and its Cochrane-Orcutt iterations
_AR_ORDER = 3
_GLS_ITERATIONS = 4
#: stretches of the flight that the interval's bootstrap resamples
_STRETCHES = 8


@dataclass
class _Fit:
    """A fit of y = X b + v, v autoregressive: b, the noise's a, the innovations e."""

    coef: np.ndarray
    ar: np.ndarray
    innovations: np.ndarray
    kept: np.ndarray  # the samples the innovations belong to (bool, over y)
    design: np.ndarray  # A(q) X at the kept samples

    @property
    def sse(self) -> float:
        """Sum of the squared innovations."""
        return float(self.innovations @ self.innovations)


def _runs(index: np.ndarray) -> np.ndarray:
    """A run number per sample: the samples of one run follow each other (index steps by 1)."""
    if len(index) == 0:
        return np.zeros(0, dtype=np.int64)
    return np.concatenate([[0], np.cumsum(np.diff(index) != 1)])


def _whiten(z: np.ndarray, a: np.ndarray, runs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A(q) z, where it is defined): z_t - sum_i a_i z_(t-i), t and t - p in one run."""
    p, n = len(a), len(z)
    kept = np.zeros(n, dtype=bool)
    kept[p:] = runs[p:] == runs[:n - p]
    out = np.array(z, dtype=float)
    for i in range(1, p + 1):
        out[i:] -= a[i - 1] * z[:n - i]
    return out[kept], kept


def _ar_fit(r: np.ndarray, p: int, runs: np.ndarray) -> np.ndarray:
    """a of r_t = sum_i a_i r_(t-i) + e_t by least squares within the runs."""
    if p == 0:
        return np.zeros(0)
    n = len(r)
    kept = runs[p:] == runs[:n - p]
    lags = np.column_stack([r[p - i:n - i] for i in range(1, p + 1)])
    a, *_ = np.linalg.lstsq(lags[kept], r[p:][kept], rcond=None)
    return a


def _gls(y: np.ndarray, x: np.ndarray, runs: np.ndarray, p: int = _AR_ORDER) -> _Fit:
    """y = X b + v with v autoregressive of order p, A(q) v = e white: b and A.

    The prediction-error estimate (Ljung, System Identification, 2nd ed., Sec. 7.3) by
    Cochrane-Orcutt iterations: b the least squares of A(q) y on A(q) X, A refitted to
    y - X b, :data:`_GLS_ITERATIONS` times. The forces the model does not know are coloured:
    plain least squares of y on X is then too sure of itself; with the noise's model the
    innovations e are white.
    """
    a = np.zeros(p)
    for it in range(_GLS_ITERATIONS):
        yw, kept = _whiten(y, a, runs)
        xw, _ = _whiten(x, a, runs)
        b, *_ = np.linalg.lstsq(xw, yw, rcond=None)
        if it + 1 < _GLS_ITERATIONS:
            a = _ar_fit(y - x @ b, p, runs)
    return _Fit(b, a, yw - xw @ b, kept, xw)


def _stretch_weights(rng: np.random.Generator) -> np.ndarray:
    """Bootstrap weights (resamples, :data:`_STRETCHES`): how often each stretch is drawn."""
    b = _STRETCHES
    return rng.multinomial(b, np.full(b, 1.0 / b), size=_BOOTSTRAP_RESAMPLES).astype(float)


def _lagged(e: np.ndarray, runs: np.ndarray, lags: int) -> np.ndarray:
    """Columns e_(t-1) .. e_(t-lags) (n, lags), zero where t - k is not in t's run."""
    n = len(e)
    out = np.zeros((n, lags))
    for k in range(1, min(lags, n - 1) + 1):
        out[k:, k - 1] = np.where(runs[k:] == runs[:n - k], e[:n - k], 0.0)
    return out


def _feedback_share(response: np.ndarray, fit: _Fit, runs: np.ndarray, lags: int) -> float:
    """The share of the commanded response's changes that the fit's past innovations explain.

    The adjusted R^2 (0 at least) of  Delta x_t = c + sum_(k=1..L) g_k e_(t-k)  over the fit's
    samples (x the commanded thrust through the lag, e the innovations, L = ``lags`` reports,
    within the runs): an estimate of Phi_u^e / Phi_u, the part of the input's spectrum that the
    noise drives through the feedback. A direct fit in closed loop is biased by
    B = (H_0 - H) Phi_ue / Phi_u, and |B|^2 <= (lambda_0 / Phi_u) (Phi_u^e / Phi_u)
    |H_0 - H|^2 (Forssell and Ljung, "Closed-loop identification revisited", Automatica 35,
    1999, the direct method's bias): where the commands are mostly the loop's answer to a
    force the model does not know, a noise model H that is not exactly the air's H_0 moves
    the lag, and no interval of the fit accounts for it.
    """
    kept_runs = runs[fit.kept]
    change = np.diff(response, prepend=response[0])[fit.kept]
    first = np.concatenate([[True], kept_runs[1:] != kept_runs[:-1]])
    ok = ~first  # a change within the run
    z = np.column_stack([_lagged(fit.innovations, kept_runs, lags), np.ones(len(change))])[ok]
    target = change[ok]
    n, q = z.shape
    if n <= q + 10:
        return 0.0
    coef, *_ = np.linalg.lstsq(z, target, rcond=None)
    total = float(np.var(target))
    if total <= 0.0:
        return 0.0
    r2 = 1.0 - float(np.var(target - z @ coef)) / total
    return max(0.0, 1.0 - (1.0 - r2) * (n - 1) / (n - q))  # 0: no more than chance


# ------------------------------------------------------------------------------------------
# the vehicle's own motion from the frames and the accelerometer

#: the motion filter's process noise: what an accelerometer report misses of the acceleration
#: (its noise and the frame's vibration) [m/s^2]
_MOTION_ACCEL_STD = 0.05


def _quat_to_rot(q: np.ndarray) -> np.ndarray:
    """R (n, 3, 3) body -> world of quaternions (n, 4) (w, x, y, z)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    r = np.empty((len(q), 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - w * z)
    r[:, 0, 2] = 2 * (x * z + w * y)
    r[:, 1, 0] = 2 * (x * y + w * z)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - w * x)
    r[:, 2, 0] = 2 * (x * z - w * y)
    r[:, 2, 1] = 2 * (y * z + w * x)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return r


@dataclass
class _Motion:
    """The vehicle's velocity (world, m/s) and attitude at a stretch of IMU reports.

    ``filtered``: from the frames and reports up to each report (a Kalman filter);
    ``smoothed``: from the whole stretch (its Rauch-Tung-Striebel smoother); ``rotation``:
    R body -> world of the frame nearest each report.
    """

    filtered: np.ndarray
    smoothed: np.ndarray
    rotation: np.ndarray


def _motion(rec: FlightRecord, first: int, last: int) -> _Motion | None:
    """The vehicle's motion at IMU reports first..last; None: the log has no mocap.

    On each world axis p'' = a, the input over each report's period the accelerometer's
    a = R s - g e3 (R of the nearest frame, g the mean of (R s)_z over these reports), process
    noise :data:`_MOTION_ACCEL_STD` per report; the measurement the mocap position
    (interpolated to a report within half a period of a frame) with the frames' white noise
    (:func:`_noise_sigma`). The estimator's odometry runs its tracker's lag (tens of ms); the
    filter, driven by the accelerometer, has none, and the smoother, forward and back, uses
    the frames after each report too.
    """
    if len(rec.mocap_stamp_ns) < 100 or rec.accel_m_s2 is None:
        return None
    t = rec.imu_ns[first:last + 1]
    jm = np.clip(np.searchsorted(rec.mocap_stamp_ns, t), 0, len(rec.mocap_stamp_ns) - 1)
    jp = np.clip(jm - 1, 0, None)
    near = np.where(np.abs(rec.mocap_stamp_ns[jp] - t) < np.abs(rec.mocap_stamp_ns[jm] - t),
                    jp, jm)
    rot = _quat_to_rot(rec.mocap_quaternion[near])
    acc = np.einsum('nij,nj->ni', rot, rec.accel_m_s2[first:last + 1])
    acc[:, 2] -= float(acc[:, 2].mean())
    period = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    measured = np.abs(rec.mocap_stamp_ns[near] - t) <= 0.5 * period
    z = np.column_stack([np.interp(t, rec.mocap_stamp_ns, rec.mocap_position_m[:, i])
                         for i in range(3)])
    k, _ = _frame_grid(rec.mocap_stamp_ns)
    p = rec.mocap_position_m
    r_meas = max(_noise_sigma(p[k + 2] - 2.0 * p[k + 1] + p[k], np.random.default_rng(0))[0]
                 if len(k) >= 100 else 1e-3, 1e-5) ** 2
    q = _MOTION_ACCEL_STD ** 2
    n = len(t)
    dt = np.diff(t) / 1e9
    xf = np.zeros((n, 2, 3))  # filtered (position, velocity) x axes
    xp = np.zeros((n, 2, 3))  # predicted
    pf = np.zeros((n, 3))  # filtered covariance (p00, p01, p11), the same on every axis
    pp = np.zeros((n, 3))
    x = np.vstack([z[0], np.zeros(3)])
    c00, c01, c11 = r_meas, 0.0, 1.0
    for j in range(n):
        if j > 0:
            h = dt[j - 1]
            x = np.vstack([x[0] + h * x[1] + 0.5 * h * h * acc[j], x[1] + h * acc[j]])
            c00, c01, c11 = (c00 + 2.0 * h * c01 + h * h * c11 + q * h ** 4 / 4.0,
                             c01 + h * c11 + q * h ** 3 / 2.0, c11 + q * h * h)
        xp[j], pp[j] = x, (c00, c01, c11)
        if measured[j]:
            s = c00 + r_meas
            k0, k1 = c00 / s, c01 / s
            x = x + np.vstack([k0 * (z[j] - x[0]), k1 * (z[j] - x[0])])
            c00, c01, c11 = (1.0 - k0) * c00, (1.0 - k0) * c01, c11 - k1 * c01
        xf[j], pf[j] = x, (c00, c01, c11)
    xs = xf[-1]
    v = np.zeros((n, 3))
    v[-1] = xs[1]
    for j in range(n - 2, -1, -1):
        h = dt[j]
        f00, f01, f11 = pf[j]
        a00, a01, a11 = pp[j + 1]
        det = a00 * a11 - a01 * a01
        # C = P_f F^T P_p^-1, F = [[1, h], [0, 1]]
        m00, m01 = f00 + h * f01, f01
        m10, m11 = f01 + h * f11, f11
        c_00 = (m00 * a11 - m01 * a01) / det
        c_01 = (m01 * a00 - m00 * a01) / det
        c_10 = (m10 * a11 - m11 * a01) / det
        c_11 = (m11 * a00 - m10 * a01) / det
        d = xs - xp[j + 1]
        xs = xf[j] + np.vstack([c_00 * d[0] + c_01 * d[1], c_10 * d[0] + c_11 * d[1]])
        v[j] = xs[1]
    return _Motion(filtered=xf[:, 1].copy(), smoothed=v, rotation=rot)


# ------------------------------------------------------------------------------------------
# the motors' lag


def _profile_interval(taus: np.ndarray, sse: np.ndarray, n: int) -> tuple[float, float]:
    """Where D(tau) = n log(SSE(tau) / SSE_min) <= chi-square(1, 95 %), between grid points.

    ``taus`` ascending, ``sse`` the innovations' sum of squares at each, ``n`` their number.
    The profile's crossings interpolated linearly in (log tau, D) between the last grid point
    inside and the first outside (the grid's own step, 1.4 % near the minimum, would cut the
    interval short); the grid's end where the profile stays inside.
    """
    floor = max(float(sse.min()), 1e-300)
    d = n * np.log(np.maximum(sse, floor) / floor)
    inside = np.nonzero(d <= CHI2_1_95)[0]
    i, j = int(inside[0]), int(inside[-1])
    log_t = np.log(taus)

    def crossing(a: int, b: int) -> float:  # a outside, b inside
        w = (CHI2_1_95 - d[a]) / (d[b] - d[a])
        return float(np.exp(log_t[a] + w * (log_t[b] - log_t[a])))
    lo = float(taus[0]) if i == 0 else crossing(i - 1, i)
    hi = float(taus[-1]) if j == len(taus) - 1 else crossing(j + 1, j)
    return lo, hi


def _lag_response(rec: FlightRecord, at: np.ndarray, tau_up: float, tau_down: float
                  ) -> np.ndarray:
    """The commanded thrust through the lag, averaged over each report's period before ``at``.

    An accelerometer report is the mean over its period (a sensor's delta velocity: PX4's
    sensor_combined, the simulated IMU's core.world.imu_specific_force).
    """
    period = float(np.median(np.diff(rec.imu_ns))) if len(rec.imu_ns) > 1 else 0.0
    offsets = (np.arange(_PERIOD_POINTS)[::-1] + 0.5) * period / _PERIOD_POINTS  # ascending
    points = (at[:, None] - offsets[None, :].astype(np.int64)).ravel()
    return first_order_response(rec.cmd_ns, rec.thrust_cmd, points, tau_up, tau_down
                                ).reshape(len(at), _PERIOD_POINTS).mean(axis=1)


def _lag_nuisance(rec: FlightRecord, sel: np.ndarray) -> tuple[np.ndarray, str]:
    """The lag fit's other regressors at the reports ``sel`` (n, q), and what they are.

    An offset; the vehicle's own air speed along its thrust axis, v . b3 (the axial inflow
    takes k_z sum w of thrust per m/s: docs/world.md), where the log has mocap: the
    :func:`_motion` filter's at the report before, so that it knows nothing of the period's
    own noise (a regressor that does, the smoother's, takes a share of the noise and moves the
    lag); the body's angular acceleration over the period (3), the torques' share of the
    collective thrust (a damaged rotor's lower thrust per speed).
    """
    cols = [np.ones(len(sel))]
    what = 'offset'
    motion = _motion(rec, int(sel[0]), int(sel[-1]))
    if motion is not None:
        axial = np.einsum('ni,ni->n', motion.filtered, motion.rotation[:, :, 2])
        before = np.concatenate([axial[:1], axial[:-1]])  # at the period's start
        cols.append(before[sel - sel[0]])
        what += ', own axial inflow'
    prev = np.clip(sel - 1, 0, None)
    dt = np.maximum((rec.imu_ns[sel] - rec.imu_ns[prev]) / 1e9, 1e-6)
    cols += list(((rec.gyro_rad_s[sel] - rec.gyro_rad_s[prev]) / dt[:, None]).T)
    return np.column_stack(cols), what + ', angular acceleration'


def estimate_motor_lag(rec: FlightRecord) -> list[Estimate]:
    """``motors.time_constant_up_s`` and ``_down_s`` from the accelerometer and the commands.

    One scale fitted (tau_up; tau_down = :data:`MOTOR_DOWN_UP_RATIO` tau_up). The specific
    force along the thrust axis, s_z = c + K lag_tau(f_cmd) + k_v v.b3 + k_w . Omega' + v_t:
    the commanded thrust through the lag (the period's mean), the own axial inflow and the
    torques' share (:func:`_lag_nuisance`), v autoregressive (:func:`_gls`, the
    prediction-error fit); tau on a grid, the rest linear. The interval: where the innovations'
    sum of squares rises by chi-square(1, 95 %) (n log(SSE / SSE_min) <= 3.84), joined with
    the 2.5-97.5 % of the argmin over a bootstrap of the flight's :data:`_STRETCHES`
    stretches (the fit's own spread where its noise model is too sure of itself).

    Not identified, with the reason, where the log cannot tell: the commands are the loop's
    answer to forces the model does not know (:func:`_feedback_share` above
    :data:`FEEDBACK_SHARE_LIMIT`: the lab's turbulence through the axial inflow, where the fit's
    bias is its noise model's error times that share, and no interval of it says how large);
    the interval reaches the search's edge; the model explains under r^2 = 0.1 of the specific
    force's fast part.
    """
    up = Estimate('motors.time_constant_up_s', 's')
    down = Estimate('motors.time_constant_down_s', 's')
    if rec.accel_m_s2 is None or len(rec.imu_ns) < 100:
        up.why_not = down.why_not = ('the log has no accelerometer (the lag shows in the specific '
                                     'force; mocap at 100 Hz cannot resolve 10-30 ms)')
        return [up, down]
    if len(rec.cmd_ns) < 100:
        up.why_not = down.why_not = 'the log has fewer than 100 thrust commands'
        return [up, down]
    sel = np.nonzero(_airborne(rec, rec.imu_ns))[0]
    if len(sel) < 200:
        up.why_not = down.why_not = 'fewer than 200 IMU reports in flight'
        return [up, down]
    rate = 1e9 / float(np.median(np.diff(rec.imu_ns)))
    k = MOTOR_DOWN_UP_RATIO
    at = rec.imu_ns[sel]
    y = rec.accel_m_s2[sel, 2]
    runs = _runs(sel)
    nuisance, what = _lag_nuisance(rec, sel)
    fits: dict[float, _Fit] = {}

    def fit(tau: float) -> _Fit:
        if tau not in fits:
            x = _lag_response(rec, at, tau, k * tau)
            fits[tau] = _gls(y, np.column_stack([x, nuisance]), runs)
        return fits[tau]
    grid = np.geomspace(0.002, 0.2, 81)
    coarse = np.array([fit(float(t)).sse for t in grid])
    i = int(np.argmin(coarse))
    for t in np.geomspace(grid[max(0, i - 4)], grid[min(len(grid) - 1, i + 4)], 33):
        fit(float(t))
    taus = np.array(sorted(fits))
    sse = np.array([fits[t].sse for t in taus])
    best = float(taus[int(np.argmin(sse))])
    n = len(fits[best].innovations)
    lo, hi = _profile_interval(taus, sse, n)
    stretches = np.array_split(np.arange(n), _STRETCHES)
    squares = np.array([[float(fits[t].innovations[s] @ fits[t].innovations[s])
                         for t in taus] for s in stretches])
    boot = taus[np.argmin(_stretch_weights(np.random.default_rng(0)) @ squares, axis=1)]
    lo, hi = min(lo, float(np.percentile(boot, 2.5))), max(hi, float(np.percentile(boot, 97.5)))
    # the figures: how much of the commands is the loop's answer to what the model does not
    # know, and (as before) the share of the specific force's fast part the lag explains
    x_best = _lag_response(rec, at, best, k * best)
    window = max(1, int(round(FEEDBACK_WINDOW_S * rate)))  # reports
    share = _feedback_share(x_best, fits[best], runs, window)
    hy, hx = _highpass(y), _highpass(x_best)
    hy, hx = hy - hy.mean(), hx - hx.mean()
    r2 = float((hx @ hy) ** 2 / max((hx @ hx) * (hy @ hy), 1e-300))
    for est, scale in ((up, 1.0), (down, k)):
        est.value, est.low, est.high = best * scale, lo * scale, hi * scale
        est.figures = {'feedback_share': share, 'r2': r2, 'reports': float(n)}
        est.quality = (f'r^2 {r2:.3f} of the specific force\'s fast part, {n} IMU reports at '
                       f'{rate:.0f} Hz; AR({_AR_ORDER}) noise, with {what}; the loop\'s answer '
                       f'{share:.3f} of the commands\' changes; down / up = {k:g} (sources)')
        if share > FEEDBACK_SHARE_LIMIT:
            est.why_not = (f'{share * 100:.0f} % of the commanded thrust\'s changes are the '
                           'loop\'s answer to forces the model does not know (above '
                           f'{FEEDBACK_SHARE_LIMIT * 100:.0f} %: the air\'s axial inflow in '
                           'turbulence): the log cannot tell the lag from the loop (fly it '
                           'in still air)')
        elif lo <= grid[0] * 1.001 or hi >= grid[-1] * 0.999:
            est.why_not = (f'the interval reaches the search\'s edge ({grid[0] * 1e3:.0f} ms '
                           f'.. {grid[-1] * 1e3:.0f} ms): the log does not excite the lag '
                           'enough to bound it')
        elif r2 < 0.1:
            est.why_not = f'the lag model explains only r^2 = {r2:.2f} of the specific force'
    return [up, down]


# ------------------------------------------------------------------------------------------
# the rotors' drag and the air


def _rot_t(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R^T v row by row for quaternions (w, x, y, z) body -> world: world vectors into body."""
    return np.einsum('nji,nj->ni', _quat_to_rot(q), v)


#: samples of the drag fit's slow part: its residual's moving average over this many reports
#: (0.3 s at 100 Hz: the accelerometer's white noise out, the air's seconds in)
_SLOW_REPORTS = 31


def estimate_drag(rec: FlightRecord) -> list[Estimate]:
    """``drag.rotor_drag_coefficient`` and the turbulence it leaves, from the accelerometer.

    The drags are what the accelerometer reads across the thrust axis (body frame, the
    :func:`_motion` smoother's velocity v, d the unit vector to the payload from mocap, T = m g
    the cable's pull; docs/world.md):

        M s_xy = -k v_xy - k_b |v| v_xy + T d_xy + c_xy,   k = k_r sum w at hover,

    least squares with the frame's quadratic drag k_b and one offset per axis beside the
    rotors' k (without k_b its share at these speeds lumps into k: 5 % in the lab's F450).
    The interval: the standard error with the residuals' lag-one correlation, and beside it,
    in quadrature, what a slow force the model does not know could move k: the residual's
    slow part (its :data:`_SLOW_REPORTS` moving average) beyond what the accelerometer's white
    noise leaves there, f, moves k by at most |f| sqrt((A^T A)^-1_kk) (Cauchy-Schwarz, were
    it as aligned with the velocity as it can be: the air the vehicle flies in). Not
    identified where the interval reaches zero (a slow flight, or moving air).

    ``wind.turbulence.intensity_m_s``: |f| rms over k, the air speed that would explain it;
    its interval from 0 (the slow force may be the model's, not the air's) to the high end of
    the slow force's chi-square interval over the low end of k's.
    """
    drag = Estimate('drag.rotor_drag_coefficient', 'N/(m/s)/(rad/s)')
    turb = Estimate('wind.turbulence.intensity_m_s', 'm/s')
    if rec.accel_m_s2 is None:
        drag.why_not = turb.why_not = ('the log has no accelerometer (the rotors\' drag shows in '
                                       'the specific force across the thrust axis)')
        return [drag, turb]
    if len(rec.mocap_stamp_ns) < 200:
        drag.why_not = turb.why_not = ('the log has no motion capture (the drag\'s velocity and '
                                       'the cable\'s direction come from the frames)')
        return [drag, turb]
    if rec.hover_speed_sum_rad_s is None or rec.mass_quad_kg is None:
        drag.why_not = turb.why_not = 'no vehicle file: its mass and hover speed are unknown'
        return [drag, turb]
    idx = np.nonzero(_airborne(rec, rec.imu_ns))[0]
    motion = _motion(rec, int(idx[0]), int(idx[-1])) if len(idx) else None
    if len(idx) < 200 or motion is None:
        drag.why_not = turb.why_not = 'fewer than 200 IMU reports in flight'
        return [drag, turb]
    t = rec.imu_ns[idx]
    jm = np.clip(np.searchsorted(rec.mocap_stamp_ns, t), 0, len(rec.mocap_stamp_ns) - 1)
    q = rec.mocap_quaternion[jm]
    v_world = motion.smoothed[idx - idx[0]]
    v_body = _rot_t(q, v_world)
    pull = np.zeros((len(t), 3))
    if len(rec.payload_ns) and rec.mass_payload_kg:
        jp = np.clip(np.searchsorted(rec.payload_ns, t), 0, len(rec.payload_ns) - 1)
        d = rec.payload_position_m[jp] - rec.mocap_position_m[jm]
        d /= np.maximum(np.linalg.norm(d, axis=1), 1e-9)[:, None]
        pull = _rot_t(q, d) * rec.mass_payload_kg * 9.81
    speed = float(np.max(np.linalg.norm(v_body[:, :2], axis=1)))
    if speed < 0.3:
        drag.why_not = turb.why_not = (f'the log never flies faster than {speed:.2f} m/s: the '
                                       'drag stays below the accelerometer\'s noise')
        return [drag, turb]
    m_big = rec.mass_quad_kg
    y = (m_big * rec.accel_m_s2[idx, :2] - pull[:, :2]).T.ravel()
    x = v_body[:, :2].T.ravel()
    quadratic = (v_body[:, :2] * np.linalg.norm(v_world, axis=1)[:, None]).T.ravel()
    n = len(t)
    axis = np.repeat([0.0, 1.0], n)
    a = np.column_stack([-x, -quadratic, axis == 0, axis == 1]).astype(float)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    r = y - a @ coef
    slow = np.concatenate([r[:n] - _highpass(r[:n], _SLOW_REPORTS),
                           r[n:] - _highpass(r[n:], _SLOW_REPORTS)])
    rho = float(np.corrcoef(np.concatenate([r[:n - 1], r[n:-1]]),
                            np.concatenate([r[1:n], r[n + 1:]]))[0, 1])
    n_eff = min(float(len(y)), max(3.0, len(y) * (1.0 - rho) / (1.0 + rho)))
    s2 = float(r @ r) / (len(y) - a.shape[1])
    inv = np.linalg.inv(a.T @ a)
    k, se = float(coef[0]), math.sqrt(s2 * float(inv[0, 0]) * len(y) / n_eff)
    # the slow force the model does not know: the slow part's variance less the white
    # noise's share of it (a moving average of w white samples keeps 1/w of their variance)
    fast = r - slow
    floor = float(np.var(fast)) * _SLOW_REPORTS / (_SLOW_REPORTS - 1.0) / _SLOW_REPORTS
    excess = max(0.0, float(np.var(slow)) - floor)
    bound = math.sqrt(excess * len(y) * float(inv[0, 0]))
    half = math.hypot(Z_95 * se, bound)
    total = rec.hover_speed_sum_rad_s
    drag.value, drag.low, drag.high = k / total, (k - half) / total, (k + half) / total
    drag.figures = turb.figures = {'slope_n_s_per_m': k, 'slope_noise_half_width': Z_95 * se,
                                   'slope_slow_force_bound': bound,
                                   'body_drag_n_s2_m2': float(coef[1]),
                                   'slow_force_n': math.sqrt(excess)}
    drag.quality = (f'k = {k:.3f} N/(m/s) +- {Z_95 * se:.3f} (noise, {n_eff:.0f} independent '
                    f'of {len(y)} samples) +- {bound:.3f} (a slow force of '
                    f'{math.sqrt(excess):.3f} N rms the model does not know), with the frame\'s '
                    f'k_b = {coef[1]:.3f} N/(m/s)^2; speeds up to {speed:.2f} m/s')
    if k - half <= 0.0:
        drag.why_not = (f'the drag\'s slope is not above zero at 95 % (k = {k:.3f} +- '
                        f'{half:.3f} N/(m/s)): the flight is too slow or too short, or '
                        f'a slow force of {math.sqrt(excess):.3f} N rms the model does not '
                        'know (moving air) hides it')
        turb.why_not = 'it needs the drag coefficient (identify it on a flight in still air)'
        return [drag, turb]
    n_slow = max(3.0, len(y) / _SLOW_REPORTS)
    high_var = float(np.var(slow)) * (1.0 + Z_95 * math.sqrt(2.0 / n_slow)) - floor
    turb.value = math.sqrt(excess) / k
    turb.low, turb.high = 0.0, math.sqrt(max(0.0, high_var)) / (k - half)
    turb.quality = (f'slow force {math.sqrt(excess):.3f} N rms beyond the accelerometer\'s noise '
                    f'over k = {k:.3f} N/(m/s): an air speed equivalent, at most (the force may '
                    'be the model\'s)')
    return [drag, turb]


def estimate_hover(rec: FlightRecord) -> Estimate:
    """The hover throttle (the bridge's thrust model, or PX4's setpoint in hover)."""
    est = Estimate('mavlink_bridge.hover_throttle', '-')
    if rec.hover_fit is not None:
        fit = rec.hover_fit
        est.value, (est.low, est.high) = fit.hover_throttle, fit.interval_95
        est.quality = (f'{fit.samples} samples ({fit.effective_samples:.0f} independent), '
                       f'residual {fit.residual_rms_n:.3g} N (--calibrate-thrust\'s fit)')
        return est
    if rec.hover_samples is not None and len(rec.hover_samples) >= 50:
        u = rec.hover_samples
        med, lo, hi = _median_interval(u)
        n_blocks = max(1, len(u) // 50)
        block_meds = np.array([np.median(b) for b in np.array_split(u, n_blocks)])
        spread = Z_95 * float(np.std(block_meds)) / math.sqrt(n_blocks) if n_blocks > 1 else 0.0
        est.value, est.low, est.high = med, min(lo, med - spread), max(hi, med + spread)
        est.quality = f'{len(u)} hover samples of PX4\'s thrust setpoint'
        if rec.hover_throttle_px4 is not None:
            px4 = rec.hover_throttle_px4
            est.quality += (f'; PX4\'s hover_thrust_estimate {px4:.4f} '
                            f'({(med / px4 - 1.0) * 100:+.1f} %)')
        return est
    est.why_not = rec.hover_why_not or 'the log has no normalised thrust in hover'
    return est


def identify(rec: FlightRecord) -> list[Estimate]:
    """Every estimate this module makes, in the order docs/identification.md lists them."""
    return [estimate_latency(rec), *estimate_mocap_noise(rec), estimate_gyro_noise(rec),
            *estimate_motor_lag(rec), *estimate_drag(rec), estimate_hover(rec)]


# ------------------------------------------------------------------------------------------
# reading logs


def _rest_windows(t_ns: np.ndarray, position: np.ndarray, before_ns: int | None
                  ) -> list[tuple[int, int]]:
    """Where the vehicle rests on the floor, as (start, end) windows [ns].

    Mocap positions within 5 mm of each other for >= 0.5 s, before the first command that could
    lift it (``before_ns``; None: anywhere).
    """
    if len(t_ns) < 10:
        return []
    out = []
    start = 0
    for k in range(1, len(t_ns) + 1):
        end_here = k == len(t_ns) or np.abs(position[k] - position[start]).max() > 0.005 or \
            (before_ns is not None and t_ns[k] >= before_ns)
        if end_here:
            if t_ns[k - 1] - t_ns[start] >= int(0.5e9):
                out.append((int(t_ns[start]), int(t_ns[k - 1])))
            if k < len(t_ns) and before_ns is not None and t_ns[k] >= before_ns:
                break
            start = k
    return out


def _stamped(rows: list[tuple]) -> tuple[np.ndarray, np.ndarray]:
    """(stamps [ns], values) of (stamp, value, ...) rows."""
    return (np.array([r[0] for r in rows], dtype=np.int64),
            np.array([r[1] for r in rows], dtype=float))


def record_from_bag(path: str | Path, vehicle: Any | None) -> FlightRecord:
    """A field bag's record (mocap, IMU, commands, the estimator's odometry).

    Never the simulator's truth topics. ``vehicle``: the vehicle file's parameters (the rotor
    speeds at hover, for the drag), or None.
    """
    from fts_aerial.bag.errors import BagError
    from fts_aerial.bag.reader import BagReader
    from msg_adapters.ros import (imu_acceleration_from_msg, imu_from_msg, odom_from_msg,
                                  pose_from_msg)
    path = str(path)
    try:
        reader = BagReader(path)
    except BagError as exc:
        raise IdentifyError(str(exc)) from None
    with reader as bag:
        present = set(bag.topics())
        topics = [t for t in ('/mocap/quad/pose', '/fts/imu', '/fts/cmd', '/fts/state/odom',
                              '/mocap/payload/pose') if t in present]
        if not topics:
            raise IdentifyError(f'{path}: the bag has none of the topics an identification '
                                'reads (/mocap/quad/pose, /fts/imu, /fts/cmd, /fts/state/odom)')
        mocap, imu, cmd, odom, payload = [], [], [], [], []
        for m in bag.messages(topics):
            msg = m.message
            if m.topic == '/mocap/quad/pose':
                stamp, p, q = pose_from_msg(msg)
                mocap.append((stamp, int(m.log_time_ns), p, q))
            elif m.topic == '/fts/imu':
                stamp, w, _ = imu_from_msg(msg)
                imu.append((stamp, w, imu_acceleration_from_msg(msg)))
            elif m.topic == '/fts/cmd':
                cmd.append((int(m.log_time_ns), float(msg.wrench[0].force.z)))
            elif m.topic == '/mocap/payload/pose':
                stamp, p, _ = pose_from_msg(msg)
                payload.append((stamp, p))
            else:
                stamp, state = odom_from_msg(msg)
                odom.append((stamp, state.velocity))
    rec = FlightRecord(source=path, kind='mcap')
    mocap.sort(key=lambda r: r[0])
    rec.mocap_stamp_ns = np.array([r[0] for r in mocap], dtype=np.int64)
    rec.mocap_log_ns = np.array([r[1] for r in mocap], dtype=np.int64)
    rec.mocap_position_m = np.array([r[2] for r in mocap], dtype=float).reshape(-1, 3)
    rec.mocap_quaternion = np.array([r[3] for r in mocap], dtype=float).reshape(-1, 4)
    if imu:
        rec.imu_ns, rec.gyro_rad_s = _stamped(imu)
        if all(r[2] is not None for r in imu):
            rec.accel_m_s2 = np.array([r[2] for r in imu], dtype=float)
    if cmd:
        rec.cmd_ns, rec.thrust_cmd = _stamped(cmd)
    if odom:
        rec.odom_ns, rec.velocity_m_s = _stamped(odom)
    if payload:
        rec.payload_ns, rec.payload_position_m = _stamped(payload)
    lift = None  # the first command that could lift the vehicle: half the flight's thrust
    if len(rec.cmd_ns):
        strong = rec.cmd_ns[rec.thrust_cmd > 0.5 * float(np.median(rec.thrust_cmd))]
        lift = int(strong[0]) if len(strong) else None
    rec.rest_windows_ns = _rest_windows(rec.mocap_stamp_ns, rec.mocap_position_m, lift)
    if vehicle is not None:
        rec.mass_quad_kg, rec.mass_payload_kg = vehicle.mass_quad_kg, vehicle.mass_payload_kg
        rec.hover_speed_sum_rad_s = 4.0 * math.sqrt(vehicle.hover_thrust_n /
                                                    (4.0 * vehicle.thrust_coeff))
        try:
            from fts_aerial.analysis.calibration import calibrate, thrust_log_from_bag
            rec.hover_fit = calibrate(thrust_log_from_bag(path, vehicle, truth=False))
        except Exception as exc:  # noqa: BLE001 -- say why, as for every other parameter
            rec.hover_why_not = f'no calibration from this bag: {exc}'
    else:
        rec.hover_why_not = 'no vehicle file (give --vehicle)'
    return rec


def record_from_ulg(path: str | Path) -> FlightRecord:
    """A PX4 flight log's record: the IMU, PX4's thrust, hover and land detection.

    sensor_combined (FRD body -> FLU), vehicle_thrust_setpoint (or actuator_controls_0's
    thrust) as the command and the hover samples (airborne, |v_z| < 0.2 m/s, level within
    10 deg, tilt-corrected), vehicle_land_detected for the rests (landed), and
    hover_thrust_estimate (its valid samples' median). A .ulg has no mocap and no FTDO.
    """
    try:
        from pyulog import ULog
    except ImportError:  # pragma: no cover - a dependency of the package
        raise IdentifyError('reading a .ulg needs pyulog (pip install pyulog)') from None
    path = str(path)
    try:
        ulog = ULog(path)
    except Exception as exc:  # noqa: BLE001 -- pyulog raises anything on a bad file
        raise IdentifyError(f'{path}: not a readable PX4 log ({exc})') from None
    data = {d.name: d.data for d in ulog.data_list if d.multi_id == 0}
    rec = FlightRecord(source=path, kind='ulg')
    if 'sensor_combined' not in data:
        raise IdentifyError(f'{path}: the log has no sensor_combined (the IMU)')
    sc = data['sensor_combined']
    t_us = sc['timestamp'].astype(np.int64)
    rec.imu_ns = t_us * 1000
    frd_to_flu = np.array([1.0, -1.0, -1.0])
    rec.gyro_rad_s = np.column_stack([sc[f'gyro_rad[{i}]'] for i in range(3)]) * frd_to_flu
    rec.accel_m_s2 = np.column_stack([sc[f'accelerometer_m_s2[{i}]'] for i in range(3)]) * \
        -frd_to_flu  # the accelerometer reads -g along FRD z at rest: +g up in FLU
    if 'vehicle_thrust_setpoint' in data:
        ts = data['vehicle_thrust_setpoint']
        rec.cmd_ns = ts['timestamp'].astype(np.int64) * 1000
        rec.thrust_cmd = -np.asarray(ts['xyz[2]'], dtype=float)
    elif 'actuator_controls_0' in data:
        ac = data['actuator_controls_0']
        rec.cmd_ns = ac['timestamp'].astype(np.int64) * 1000
        rec.thrust_cmd = np.asarray(ac['control[3]'], dtype=float)
    landed = None
    if 'vehicle_land_detected' in data:
        ld = data['vehicle_land_detected']
        landed = (ld['timestamp'].astype(np.int64) * 1000, ld['landed'].astype(bool))
        rec.rest_windows_ns = _windows_where(landed[0], landed[1], int(t_us[-1]) * 1000)
        # a rest is only a rest with the motors off: before the first thrust above idle
        if len(rec.cmd_ns):
            spin = rec.cmd_ns[rec.thrust_cmd > 0.05]
            first = int(spin[0]) if len(spin) else None
            rec.rest_windows_ns = [(a, min(b, first)) for a, b in rec.rest_windows_ns
                                   if first is None or a < first]
    if 'hover_thrust_estimate' in data:
        he = data['hover_thrust_estimate']
        valid = np.asarray(he['valid'], dtype=bool) & np.isfinite(he['hover_thrust'])
        if valid.any():
            rec.hover_throttle_px4 = float(np.median(he['hover_thrust'][valid]))
    if len(rec.cmd_ns) and 'vehicle_local_position' in data and landed is not None:
        lp = data['vehicle_local_position']
        lp_ns = lp['timestamp'].astype(np.int64) * 1000
        vz = np.interp(rec.cmd_ns, lp_ns, lp['vz'])
        az = np.interp(rec.cmd_ns, lp_ns, lp['az'])
        # airborne, 1 s past the take-off and 1 s before the touchdown, the motors spinning
        air = np.zeros(len(rec.cmd_ns), dtype=bool)
        for a0, b0 in _windows_where(landed[0], ~landed[1], int(t_us[-1]) * 1000):
            air |= (rec.cmd_ns > a0 + int(1e9)) & (rec.cmd_ns < b0 - int(1e9))
        air &= rec.thrust_cmd > 0.05
        tilt = np.ones(len(rec.cmd_ns))
        if 'vehicle_attitude' in data:
            va = data['vehicle_attitude']
            va_ns = va['timestamp'].astype(np.int64) * 1000
            qx = np.interp(rec.cmd_ns, va_ns, va['q[1]'])
            qy = np.interp(rec.cmd_ns, va_ns, va['q[2]'])
            tilt = 1.0 - 2.0 * (qx * qx + qy * qy)  # cos of the tilt
        g = 9.80665
        hover = air & (np.abs(vz) < 0.2) & (np.abs(az) < 0.5) & (tilt > math.cos(0.1745))
        # thrust balances weight: u c = u_h (1 - a_z/g) (NED: a_z down)
        rec.hover_samples = rec.thrust_cmd[hover] * tilt[hover] / (1.0 - az[hover] / g)
    if rec.hover_samples is None or len(rec.hover_samples) < 50:
        rec.hover_why_not = 'the log has no hover (airborne, slow, level) with a thrust setpoint'
    return rec


def _windows_where(t_ns: np.ndarray, flag: np.ndarray, end_ns: int) -> list[tuple[int, int]]:
    """The (start, end) windows where ``flag`` (sampled at ``t_ns``, held) is true."""
    out = []
    start = None
    for t, f in zip(t_ns, flag):
        if f and start is None:
            start = int(t)
        elif not f and start is not None:
            out.append((start, int(t)))
            start = None
    if start is not None:
        out.append((start, end_ns))
    return [(a, b) for a, b in out if b - a >= int(0.5e9)]


def read_log(path: str | Path, vehicle: Any | None = None) -> FlightRecord:
    """:func:`record_from_ulg` for a ``.ulg``, else :func:`record_from_bag`."""
    if not Path(path).exists():
        raise IdentifyError(f'{path}: no such log')
    if str(path).lower().endswith('.ulg'):
        return record_from_ulg(path)
    return record_from_bag(path, vehicle)


# ------------------------------------------------------------------------------------------
# the overlay


def world_values(scenario: Any) -> dict[str, float]:
    """The world's value of each key this module identifies, from a simulated scenario.

    What a log flown in ``scenario`` (a :class:`~fts_aerial.core.scenario.Scenario`) should
    give back (SI units): the mocap's latency and noise, the motors' lag, the rotors' drag, the
    turbulence's intensity (0 in still air; the indoor model's one intensity), the gyro's noise
    density where the world has an IMU model. For the tests and the coverage benchmark.
    """
    fx = scenario.effects
    turbulence = fx.wind.turbulence if fx.wind is not None else None
    out = {
        'mocap.latency_s': scenario.mocap.latency_s,
        'mocap.position_noise_std_m': scenario.mocap.position_noise_std_m,
        'mocap.orientation_noise_std_rad': scenario.mocap.orientation_noise_std_rad,
        'wind.turbulence.intensity_m_s': 0.0 if turbulence is None else
        float(turbulence.sigma_m_s[2]),
    }
    if fx.motors is not None:
        out['motors.time_constant_up_s'] = fx.motors.time_constant_up_s
        out['motors.time_constant_down_s'] = fx.motors.time_constant_down_s
    if fx.drag is not None:
        out['drag.rotor_drag_coefficient'] = fx.drag.rotor_drag_coefficient
    if scenario.imu is not None:
        out['imu.gyro_noise_density'] = scenario.imu.gyro_noise_density
    return out


def overlay_yaml(estimates: Sequence[Estimate], source: str) -> str:
    """A parameter overlay of what was identified (fts-sim, fts-campaign, fts-bringup).

    The plant's ``scenario`` keys, and the bridge's hover throttle; what was not identified is
    a comment with the reason.
    """
    scenario: dict[str, dict[str, Any]] = {}
    bridge: dict[str, float] = {}
    notes = []
    for e in estimates:
        if not e.identified:
            notes.append(f'# {e.key}: not identified: {e.why_not}')
            continue
        section, _, name = e.key.partition('.')
        if section == 'mavlink_bridge':
            bridge[name] = round(float(e.value), 5)  # type: ignore[arg-type]
            continue
        if e.key == 'wind.turbulence.intensity_m_s':
            scenario.setdefault('wind', {})['turbulence'] = {
                'model': 'indoor', 'intensity_m_s': round(float(e.value), 4),  # type: ignore
                'length_m': 1.0}
            continue
        scenario.setdefault(section, {})[name] = float(f'{e.value:.4g}')
        if section == 'imu':  # PX4 reports its rates with its bias estimate taken out
            scenario['imu']['gyro_turn_on_bias_sigma_rad_s'] = 0.0
    lines = [f'# The world identified from {source} (fts-analyze --identify);',
             '# each value with its 95 % interval in the report. Give it with --params.']
    lines += notes
    lines.append('/fts/plant:')
    lines.append('  ros__parameters:')
    lines.append('    scenario:')
    if not scenario:
        lines.append('      {}')
    for section, values in scenario.items():
        lines.append(f'      {section}:')
        for name, value in values.items():
            if isinstance(value, dict):
                inner = ', '.join(f'{k}: {v}' for k, v in value.items())
                lines.append(f'        {name}: {{{inner}}}')
            else:
                lines.append(f'        {name}: {value!r}')
    if bridge:  # the hover model's throttle (docs/calibration.md)
        lines += ['/fts/mavlink_bridge:', '  ros__parameters:', '    thrust_model: hover']
        lines += [f'    {k}: {v!r}' for k, v in bridge.items()]
    return '\n'.join(lines) + '\n'
