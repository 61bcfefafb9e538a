"""The world's parameters from a flight log (``fts-analyze LOG --identify``).

A lab flies its own vehicle; the campaigns should fly that vehicle's world. This module reads
what a field log has (never a simulator's truth topics) and fits, each with a 95 % interval and
a fit-quality figure, or says why the log cannot give it:

- ``mocap.latency_s``: capture to delivery, the recorder's receive time minus each frame's
  capture stamp (the median; the interval of the median from the order statistics);
- ``mocap.position_noise_std_m``, ``mocap.orientation_noise_std_rad``: the frames' white noise,
  from their second differences on the frame grid (sigma = 1.4826 MAD / sqrt(6): a second
  difference of white noise has std sqrt(6) sigma, and the motion's own is ~a dt^2, far below);
  the interval by a block bootstrap;
- ``imu.gyro_noise_density``: the gyro's white noise at rest (before take-off: the true rate is
  zero there), std / sqrt(rate); the interval from the chi-square distribution;
- ``motors.time_constant_up_s`` and ``_down_s``: the accelerometer's specific force along the
  thrust axis against the commanded thrust through a first-order lag (tau up while rising,
  tau down = 2 tau up while falling, the sources' ratio: the collective thrust mixes rotors
  speeding up and slowing down, so a log fixes the scale, not the two apart), both high-passed
  (less their 0.15 s moving average: the payload's slow swing drops out, the lag's tens of
  milliseconds stay), the model's response averaged over each report's period (an
  accelerometer reports its period's mean), the scale by least squares on a grid of tau; the
  interval where the residual rises by chi-square(1, 95 %) / n_eff, widened to the fits on six
  stretches of the flight, mean +- t(0.975) standard errors (the one-lag model's misfit);
- ``drag.rotor_drag_coefficient``: the accelerometer across the thrust axis against the
  estimated velocity in the body frame, M s_xy = -k v_xy + T d_xy (the cable's pull from the
  mocap payload, T = m g; k = k_r sum w at hover), and what the fit leaves, slow, as
  ``wind.turbulence.intensity_m_s`` = std / k, the air speed that would explain it;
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
           'overlay_yaml', 'IdentifyError', 'first_order_response']

#: 97.5 % quantile of the standard normal; chi-square(1) 95 % quantile
Z_95 = 1.959963984540054
CHI2_1_95 = 3.841458820694124


class IdentifyError(ValueError):
    """The log cannot be read for an identification (no such file, no usable topics)."""


@dataclass
class Estimate:
    """One identified parameter: its value and 95 % interval, or why the log cannot give it.

    ``key``: where it goes in the overlay (``scenario.<key>`` of the plant, or
    ``mavlink_bridge.hover_throttle``); ``quality``: the fit's figure in words.
    """

    key: str
    unit: str
    value: float | None = None
    low: float | None = None
    high: float | None = None
    quality: str = ''
    why_not: str | None = None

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
    d = (rec.mocap_log_ns - rec.mocap_stamp_ns) * 1e-9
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


def _robust_sigma(d2: np.ndarray, rng: np.random.Generator, block: int = 50
                  ) -> tuple[float, float, float]:
    """sigma = 1.4826 MAD(d2) / sqrt(6) pooled over columns, and its 95 % block bootstrap."""
    def sigma(x: np.ndarray) -> float:
        return float(1.4826 * np.median(np.abs(x - np.median(x, axis=0))) / math.sqrt(6.0))
    value = sigma(d2)
    n = len(d2)
    blocks = max(1, n // block)
    boots = []
    for _ in range(200):
        starts = rng.integers(0, max(1, n - block), blocks)
        boots.append(sigma(np.concatenate([d2[s:s + block] for s in starts])))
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
    pos.value, pos.low, pos.high = _robust_sigma(d2, rng)
    pos.quality = f'{len(k)} second differences at {1.0 / period:.0f} Hz'
    q = rec.mocap_quaternion
    r1 = _rotvec_of_quats(_quat_rel(q[k], q[k + 1]))
    r2 = _rotvec_of_quats(_quat_rel(q[k + 1], q[k + 2]))
    rot.value, rot.low, rot.high = _robust_sigma(r2 - r1, rng)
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


def _lag_fit(rec: FlightRecord, sel: np.ndarray, tau_up: float, tau_down: float
             ) -> tuple[float, np.ndarray]:
    """SSE and residuals of hp(accel_z) = s hp(lag(thrust)) over the selected reports.

    hp: :func:`_highpass` (the payload's swing and the slow drags drop out; the lag's few
    tens of milliseconds stay).
    """
    at = rec.imu_ns[sel]
    # an accelerometer report is the mean over its period (a sensor's delta velocity: PX4's
    # sensor_combined, the simulated IMU's core.world.imu_specific_force): the lag's response
    # averaged over the period before each report
    period = float(np.median(np.diff(rec.imu_ns))) if len(rec.imu_ns) > 1 else 0.0
    offsets = (np.arange(_PERIOD_POINTS)[::-1] + 0.5) * period / _PERIOD_POINTS  # ascending
    points = (at[:, None] - offsets[None, :].astype(np.int64)).ravel()
    f = first_order_response(rec.cmd_ns, rec.thrust_cmd, points, tau_up, tau_down
                             ).reshape(len(at), _PERIOD_POINTS).mean(axis=1)
    a = rec.accel_m_s2[sel, 2]  # type: ignore[index]
    x, y = _highpass(f), _highpass(a)
    xm, ym = x - x.mean(), y - y.mean()
    s = float((xm * ym).sum() / max((xm * xm).sum(), 1e-300))
    r = ym - s * xm
    return float((r * r).sum()), r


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
#: stretches of the flight the lag is also fitted on alone (its interval's spread), and
#: Student's t(0.975) by degrees of freedom
_LAG_BLOCKS = 6
_T_975 = {5: 2.571}

#: tau_down / tau_up of the motors: 2 in PX4's Gazebo models, RotorS and the CTU MRS F450 model
#: (0.025 / 0.0125). The collective thrust mixes rotors that speed up with rotors that slow down
#: at every attitude correction, so a log fixes the lag's scale, not the two constants apart.
MOTOR_DOWN_UP_RATIO = 2.0


def estimate_motor_lag(rec: FlightRecord) -> list[Estimate]:
    """``motors.time_constant_up_s`` and ``_down_s`` from the accelerometer and the commands.

    One scale fitted (tau_up; tau_down = :data:`MOTOR_DOWN_UP_RATIO` tau_up).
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
    grid = np.geomspace(0.002, 0.2, 81)
    sse = np.array([_lag_fit(rec, sel, t, k * t)[0] for t in grid])
    i = int(np.argmin(sse))
    fine = np.geomspace(grid[max(0, i - 1)], grid[min(len(grid) - 1, i + 1)], 21)
    sse_f = np.array([_lag_fit(rec, sel, t, k * t)[0] for t in fine])
    best = float(fine[int(np.argmin(sse_f))])
    sse_min, resid = _lag_fit(rec, sel, best, k * best)
    n = len(resid)
    rho = float(np.corrcoef(resid[:-1], resid[1:])[0, 1]) if n > 3 else 0.0
    n_eff = min(n, max(1.0, n * (1.0 - rho) / (1.0 + rho))) if rho < 0.99 else 1.0
    limit = sse_min * (1.0 + CHI2_1_95 / n_eff)
    taus = np.concatenate([grid, fine])
    inside = taus[np.concatenate([sse, sse_f]) <= limit]
    lo, hi = (float(inside.min()), float(inside.max())) if len(inside) else (best, best)
    # the model's own misfit (one lag for four rotors' collective) varies over the flight:
    # the fit on each of _LAG_BLOCKS stretches of it, mean +- t(0.975) standard errors,
    # widens the interval where the residual's chi-square is too sure of itself
    blocks = [b for b in np.array_split(sel, _LAG_BLOCKS) if len(b) >= 50]
    if len(blocks) == _LAG_BLOCKS:
        each = np.array([grid[int(np.argmin([_lag_fit(rec, b, t, k * t)[0] for t in grid]))]
                         for b in blocks])
        half = _T_975[_LAG_BLOCKS - 1] * float(each.std(ddof=1)) / math.sqrt(_LAG_BLOCKS)
        lo, hi = min(lo, float(each.mean()) - half), max(hi, float(each.mean()) + half)
    y = _highpass(rec.accel_m_s2[sel, 2])  # type: ignore[index]
    r2 = 1.0 - sse_min / float(((y - y.mean()) ** 2).sum())
    for est, scale in ((up, 1.0), (down, k)):
        est.value, est.low, est.high = best * scale, min(lo, best) * scale, max(hi, best) * scale
        est.quality = (f'r^2 {r2:.3f} of the specific force\'s fast part, {n} IMU reports at '
                       f'{rate:.0f} Hz ({n_eff:.0f} independent); down / up = {k:g} (sources)')
        if lo <= grid[0] * 1.001 or hi >= grid[-1] * 0.999:
            est.why_not = (f'the interval reaches the search\'s edge ({grid[0] * 1e3:.0f} ms '
                           f'.. {grid[-1] * 1e3:.0f} ms): the log does not excite the lag '
                           'enough to bound it')
        elif r2 < 0.1:
            est.why_not = f'the lag model explains only r^2 = {r2:.2f} of the specific force'
    return [up, down]


def _rot_t(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R^T v row by row for quaternions (w, x, y, z) body -> world: world vectors into body."""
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
    return np.einsum('nji,nj->ni', r, v)


def estimate_drag(rec: FlightRecord) -> list[Estimate]:
    """``drag.rotor_drag_coefficient`` and the turbulence it leaves, from the accelerometer.

    The rotors' in-plane drag is what the accelerometer reads across the thrust axis:
    M s_xy = -k v_xy + T d_xy (body; v the estimated velocity, d the unit vector to the payload
    from mocap, T = m g the cable's pull), k = k_r sum w at hover; least squares with one
    offset per axis, the interval with the residuals' correlation. What the fit leaves, slow
    (its 0.3 s moving average: the accelerometer's white noise out), over k is the air speed that
    would explain it: ``wind.turbulence.intensity_m_s``.
    """
    drag = Estimate('drag.rotor_drag_coefficient', 'N/(m/s)/(rad/s)')
    turb = Estimate('wind.turbulence.intensity_m_s', 'm/s')
    if rec.accel_m_s2 is None or len(rec.odom_ns) < 200 or len(rec.mocap_stamp_ns) < 200:
        drag.why_not = turb.why_not = ('the log has no accelerometer, odometry or mocap (the '
                                       'rotors\' drag shows in the specific force across the '
                                       'thrust axis)')
        return [drag, turb]
    if rec.hover_speed_sum_rad_s is None or rec.mass_quad_kg is None:
        drag.why_not = turb.why_not = 'no vehicle file: its mass and hover speed are unknown'
        return [drag, turb]
    sel = _airborne(rec, rec.imu_ns)
    t = rec.imu_ns[sel]
    jm = np.clip(np.searchsorted(rec.mocap_stamp_ns, t), 0, len(rec.mocap_stamp_ns) - 1)
    jo = np.clip(np.searchsorted(rec.odom_ns, t), 0, len(rec.odom_ns) - 1)
    q = rec.mocap_quaternion[jm]
    v_body = _rot_t(q, rec.velocity_m_s[jo])
    pull = np.zeros((len(t), 3))
    if len(rec.payload_ns) and rec.mass_payload_kg:
        jp = np.clip(np.searchsorted(rec.payload_ns, t), 0, len(rec.payload_ns) - 1)
        d = rec.payload_position_m[jp] - rec.mocap_position_m[jm]
        d /= np.maximum(np.linalg.norm(d, axis=1), 1e-9)[:, None]
        pull = _rot_t(q, d) * rec.mass_payload_kg * 9.81
    speed = float(np.max(np.linalg.norm(v_body[:, :2], axis=1))) if len(t) else 0.0
    if len(t) < 200 or speed < 0.3:
        drag.why_not = turb.why_not = (f'the log never flies faster than {speed:.2f} m/s: the '
                                       'drag stays below the accelerometer\'s noise')
        return [drag, turb]
    m_big = rec.mass_quad_kg
    y = (m_big * rec.accel_m_s2[sel, :2] - pull[:, :2]).T.ravel()
    x = v_body[:, :2].T.ravel()
    n = len(t)
    axis = np.repeat([0.0, 1.0], n)
    a = np.column_stack([-x, axis == 0, axis == 1]).astype(float)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    r = y - a @ coef
    slow = np.concatenate([r[:n] - _highpass(r[:n], 31), r[n:] - _highpass(r[n:], 31)])
    rho = float(np.corrcoef(np.concatenate([r[:n - 1], r[n:-1]]),
                            np.concatenate([r[1:n], r[n + 1:]]))[0, 1])
    n_eff = max(3.0, len(y) * (1.0 - rho) / (1.0 + rho))
    s2 = float(r @ r) / (len(y) - 3)
    cov = s2 * np.linalg.inv(a.T @ a) * len(y) / n_eff
    k, se = float(coef[0]), math.sqrt(float(cov[0, 0]))
    total = rec.hover_speed_sum_rad_s
    drag.value, drag.low, drag.high = k / total, (k - Z_95 * se) / total, (k + Z_95 * se) / total
    drag.quality = (f'k = {k:.3f} N/(m/s) over {len(y)} samples ({n_eff:.0f} independent), '
                    f'speeds up to {speed:.2f} m/s, residual {math.sqrt(s2):.3f} N rms')
    if k - Z_95 * se <= 0.0:
        drag.why_not = (f'the drag\'s slope is not above zero at 95 % (k = {k:.3f} +- '
                        f'{Z_95 * se:.3f} N/(m/s)): the flight is too slow or too short')
        turb.why_not = 'it needs the drag coefficient'
        return [drag, turb]
    sigma_slow = float(np.std(slow))
    turb.value = sigma_slow / k
    n_slow = max(3.0, len(y) / 31.0)
    half = Z_95 * math.sqrt(1.0 / (2.0 * n_slow))
    turb.low, turb.high = turb.value * (1.0 - half), turb.value * (1.0 + half)
    turb.quality = (f'slow residual force {sigma_slow:.3f} N rms over k = {k:.3f} N/(m/s): an '
                    'air speed equivalent')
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
