"""The fusing estimator: the vehicle's IMU at its own rate, mocap fixes at their capture time.

``estimator.kind: fusing`` (docs/estimation.md). Between mocap frames the state is propagated
from the vehicle's own IMU stream (``/fts/imu``: the gyro's body rate and the accelerometer's
specific force f, body FLU), so the controller gets a fresh state at the IMU's rate however
slowly the frames come; each frame is fused at its capture stamp, however late it arrives.

States (world ENU, SI):

- per axis i a linear Kalman filter on (gamma_i, gamma'_i, b_i): gamma'' = (R f)_i - g e3_i
  - b_i, with b a world-frame accelerometer bias (a random walk); process noise the
  acceleration's white noise; measurement the mocap position;
- the swing Theta = (theta_x, theta_y) and Theta' of the payload's pendulum hung from the
  vehicle, driven by the suspension point's specific force s = R f = gamma'' + g e3 (the
  pendulum of (1)-(8) with the vehicle's motion measured rather than modelled):
  theta_x'' = 2 tan(theta_y) theta_x' theta_y' - (s . e_x) / (l cos theta_y),
  theta_y'' = -sin(theta_y) cos(theta_y) theta_x'^2 - (s . e_y) / l,
  e_x = (cos theta_x, 0, sin theta_x), e_y = (-sin theta_x sin theta_y, cos theta_y,
  cos theta_x sin theta_y) (the tangents of p(Theta) = [Sx Cy, Sy, -Cx Cy]); the mean
  propagated through the nonlinear model (midpoint steps of at most 5 ms), the covariance per
  axis through its small-angle linearisation theta'' = -(s_z / l) theta; measurement the swing
  of one frame's two markers;
- the attitude R (body -> world), integrated from the gyro, R <- R exp(omega dt), and taken
  from each frame's orientation (0.1 deg of mocap noise beats any IMU-only attitude).

Delay: the last ``history_s`` of states and IMU inputs are kept (:data:`HISTORY` rows at
most). A frame captured at t_c is fused into the state at t_c (the row before it propagated
to t_c) and the rows after it are propagated again from it with their own inputs, so a late
frame corrects the present as if it had come on time. A frame older than the history is
dropped and counted; frames must come in increasing stamp order (as the alpha-beta
estimator's).

Outliers (a marker swap, a reflection): a position fix whose innovation's squared
Mahalanobis distance exceeds ``gate_chi2`` (3 dof), a swing fix beyond its 2-dof gate, an
orientation more than ``orientation_gate_rad`` from the propagated one are rejected and
counted; ``reset_after`` rejections in a row restart that part from the measurement (a
filter that is wrong must not reject the truth for ever). Through payload occlusions the
swing is predicted from the pendulum model with its covariance growing; once its standard
deviation passes ``swing_trust_std_rad`` it is reported lost (not trustworthy). With no frame
for ``coast_timeout_s`` the estimator stops its output (the controller's stale-state failsafe
takes over) and restarts from the next frame.

Without an IMU stream (none yet, or none for ``imu_timeout_s``) it propagates at each frame
with a constant-velocity model (acceleration noise ten times larger) and outputs there.

Everything is plain data in three arrays (:class:`FusionMemory`) advanced in place by
:func:`fusion_imu_step` and :func:`fusion_frame_step`, marked :func:`jitable`: the estimator
node and ``fts-sim`` call them interpreted, the campaign's kernel compiled.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple, Sequence

import numpy as np

from fts_aerial.core import vec3
from fts_aerial.core.jit import jitable
from fts_aerial.core.plant import StateFloats, swing_angles

if TYPE_CHECKING:
    from fts_aerial.core.estimator import EstimatorOutput, EstimatorParams

__all__ = ['FusionMemory', 'fusion_memory', 'fusion_imu_step', 'fusion_frame_step',
           'fusion_output', 'FusingEstimator', 'HISTORY', 'X_N', 'K_N', 'SETTINGS_N', 'COUNTERS']

#: rows of history at most (the history is also cut to ``history_s``)
HISTORY = 96
#: the state row's layout
X_P, X_V, X_B = 0, 3, 6  # position [m], velocity [m/s], accelerometer bias (world) [m/s^2]
X_PP = 9  # per axis i at X_PP + 6 i: P00, P01, P02, P11, P12, P22 of (gamma, gamma', b)
X_TH, X_THD = 27, 29  # swing [rad], swing rate [rad/s]
X_SP = 31  # per swing axis j at X_SP + 3 j: P00, P01, P11 of (theta, theta')
X_R = 37  # rotation body -> world, row-major (9)
X_W, X_F = 46, 49  # the IMU input held from this row on: gyro [rad/s], specific force [m/s^2]
X_HAS_F = 52  # 1.0: the input has a specific force (else: constant velocity)
X_CABLE = 53  # |gamma_p - gamma| of the last frame that saw the payload [m]
X_N = 54
#: the integer memory's layout
K_ROWS, K_INIT, K_LAST_FRAME, K_LAST_SWING, K_HAS_SWING, K_FRAME_PAYLOAD, K_LAST_IMU, \
    K_HAS_IMU, K_SLACK = 0, 1, 2, 3, 4, 5, 6, 7, 8
K_TOO_OLD, K_GATED_POS, K_GATED_SWING, K_GATED_ROT, K_RESETS, K_RESTARTS, K_RUN_POS, \
    K_RUN_SWING, K_RUN_ROT, K_FUSED, K_NOT_INCREASING, K_NON_FINITE, K_NON_UNIT = \
    9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21
K_N = 22
#: the counters a node reports, by name: their slots in the integer memory
COUNTERS = {'frames_fused': K_FUSED, 'dropped_too_old': K_TOO_OLD,
            'gated_position': K_GATED_POS, 'gated_swing': K_GATED_SWING,
            'gated_orientation': K_GATED_ROT, 'resets_after_gating': K_RESETS,
            'restarts_after_dropout': K_RESTARTS, 'rejected_stamp_not_increasing':
            K_NOT_INCREASING, 'rejected_non_finite': K_NON_FINITE,
            'rejected_non_unit_quaternion': K_NON_UNIT}
#: the settings' layout (:func:`fusion_settings` in core.estimator builds them)
S_POS_STD, S_ACC_STD, S_BIAS_WALK, S_SWING_STD, S_SWING_PROC, S_GATE3, S_GATE2, S_ROT_GATE, \
    S_RESET_AFTER, S_HISTORY_S, S_TRUST, S_COAST, S_IMU_TIMEOUT, S_CABLE, S_SLACK, S_G, \
    S_QUAT_TOL, S_VEL0, S_BIAS0 = range(19)
SETTINGS_N = 19
_G_FALLBACK = 9.81
#: what a step did
FUSED, INITIALISED, NO_OUTPUT, OUTPUT, REJECTED_NON_FINITE, REJECTED_NON_UNIT, \
    REJECTED_NOT_INCREASING, DROPPED_TOO_OLD = 0, 1, 2, 3, 4, 5, 6, 7
#: the swing's status (as core.estimator's)
SWING_MEASURED, SWING_PREDICTED, SWING_LOST = 0, 1, 2


class FusionMemory(NamedTuple):
    """The fusing estimator's memory: the history, its stamps, the integers.

    ``rows`` (HISTORY, X_N) float: state and held input per row, oldest first; ``stamps_ns``
    (HISTORY,) int64 their stamps (mocap clock); ``k`` (K_N,) int64: the number of rows, flags,
    the last stamps and the counters (layout ``K_*``).
    """

    rows: np.ndarray
    stamps_ns: np.ndarray
    k: np.ndarray


@jitable
def fusion_memory() -> FusionMemory:
    """The memory of a fusing estimator that has seen nothing yet."""
    return FusionMemory(np.zeros((HISTORY, X_N)), np.zeros(HISTORY, np.int64),
                        np.zeros(K_N, np.int64))


@jitable
def _pendulum_accel(th0, th1, thd0, thd1, sx, sy, sz, cable):
    """(theta_x'', theta_y'') of the pendulum hung from a point of specific force s [rad/s^2]."""
    cx, snx, cy, sny = math.cos(th0), math.sin(th0), math.cos(th1), math.sin(th1)
    cy = cy if abs(cy) > 1e-3 else (1e-3 if cy >= 0.0 else -1e-3)
    s_ex = sx * cx + sz * snx
    s_ey = -sx * snx * sny + sy * cy + sz * cx * sny
    return (2.0 * (sny / cy) * thd0 * thd1 - s_ex / (cable * cy),
            -sny * cy * thd0 * thd0 - s_ey / cable)


@jitable
def _propagate(x, dt, s):
    """Row ``x`` (X_N floats, its held input) advanced by ``dt`` [s] in place; ``s`` settings."""
    if dt <= 0.0:
        return
    g, cable = s[S_G], s[S_CABLE]
    has_f = x[X_HAS_F] > 0.5
    r = (x[X_R], x[X_R + 1], x[X_R + 2], x[X_R + 3], x[X_R + 4], x[X_R + 5], x[X_R + 6],
         x[X_R + 7], x[X_R + 8])
    if has_f:
        f = (x[X_F], x[X_F + 1], x[X_F + 2])
        sw = vec3.mul(r, f)  # s = R f = gamma'' + g e3
        q_acc = s[S_ACC_STD] * s[S_ACC_STD]
    else:
        sw = (0.0, 0.0, g)
        q_acc = 100.0 * s[S_ACC_STD] * s[S_ACC_STD]
    q_bias = s[S_BIAS_WALK] * s[S_BIAS_WALK]
    for i in range(3):
        a = (sw[i] - (g if i == 2 else 0.0) - x[X_B + i]) if has_f else 0.0
        x[X_P + i] += x[X_V + i] * dt + 0.5 * a * dt * dt
        x[X_V + i] += a * dt
        # P <- F P F^T + Q, F = [[1, dt, -dt^2/2], [0, 1, -dt], [0, 0, 1]] (the bias enters
        # the acceleration with a minus sign; without the accelerometer it does not enter)
        o = X_PP + 6 * i
        p00, p01, p02, p11, p12, p22 = x[o], x[o + 1], x[o + 2], x[o + 3], x[o + 4], x[o + 5]
        c = -0.5 * dt * dt if has_f else 0.0
        d = -dt if has_f else 0.0
        # rows of F P
        a00 = p00 + dt * p01 + c * p02
        a01 = p01 + dt * p11 + c * p12
        a02 = p02 + dt * p12 + c * p22
        a11 = p11 + d * p12
        a12 = p12 + d * p22
        n00 = a00 + dt * a01 + c * a02
        n01 = a01 + d * a02
        n02 = a02
        n11 = a11 + d * a12
        n12 = a12
        x[o] = n00 + q_acc * dt * dt * dt / 3.0
        x[o + 1] = n01 + q_acc * dt * dt / 2.0
        x[o + 2] = n02
        x[o + 3] = n11 + q_acc * dt
        x[o + 4] = n12
        x[o + 5] = p22 + q_bias * dt
    # the swing: midpoint steps of at most 5 ms through the nonlinear pendulum
    steps = int(math.ceil(dt / 0.005))
    h = dt / steps
    th0, th1, thd0, thd1 = x[X_TH], x[X_TH + 1], x[X_THD], x[X_THD + 1]
    for _k in range(steps):
        a0, a1 = _pendulum_accel(th0, th1, thd0, thd1, sw[0], sw[1], sw[2], cable)
        m0, m1 = th0 + 0.5 * h * thd0, th1 + 0.5 * h * thd1
        md0, md1 = thd0 + 0.5 * h * a0, thd1 + 0.5 * h * a1
        b0, b1 = _pendulum_accel(m0, m1, md0, md1, sw[0], sw[1], sw[2], cable)
        th0, th1 = th0 + h * md0, th1 + h * md1
        thd0, thd1 = thd0 + h * b0, thd1 + h * b1
    x[X_TH], x[X_TH + 1], x[X_THD], x[X_THD + 1] = th0, th1, thd0, thd1
    stiff = max(sw[2], 0.0) / cable  # theta'' = -(s_z / l) theta, small angles
    q_sw = s[S_SWING_PROC] * s[S_SWING_PROC]
    for j in range(2):
        o = X_SP + 3 * j
        p00, p01, p11 = x[o], x[o + 1], x[o + 2]
        # F = [[1, dt], [-stiff dt, 1]]
        a00 = p00 + dt * p01
        a01 = p01 + dt * p11
        a10 = -stiff * dt * p00 + p01
        a11 = -stiff * dt * p01 + p11
        x[o] = a00 + dt * a01 + q_sw * dt * dt * dt / 3.0
        x[o + 1] = -stiff * dt * a00 + a01 + q_sw * dt * dt / 2.0
        x[o + 2] = -stiff * dt * a10 + a11 + q_sw * dt
    # the attitude
    w = (x[X_W], x[X_W + 1], x[X_W + 2])
    rn = vec3.matmul(r, vec3.exp_so3((w[0] * dt, w[1] * dt, w[2] * dt)))
    for i in range(9):
        x[X_R + i] = rn[i]


@jitable
def _start_position(x, p, s):
    """Position from a fix ``p`` [m]: velocity zero, bias zero, their initial variances."""
    for i in range(3):
        o = X_PP + 6 * i
        x[X_P + i], x[X_V + i], x[X_B + i] = p[i], 0.0, 0.0
        x[o], x[o + 1], x[o + 2] = s[S_POS_STD] * s[S_POS_STD], 0.0, 0.0
        x[o + 3], x[o + 4], x[o + 5] = s[S_VEL0] * s[S_VEL0], 0.0, s[S_BIAS0] * s[S_BIAS0]


@jitable
def _start_swing(x, theta, s):
    """Swing from a fix ``theta`` [rad]: rate zero, rate variance of a hanging payload's."""
    for j in range(2):
        o = X_SP + 3 * j
        x[X_TH + j], x[X_THD + j] = theta[j], 0.0
        x[o], x[o + 1], x[o + 2] = s[S_SWING_STD] * s[S_SWING_STD], 0.0, 1.0


@jitable
def _fuse_position(x, p, s):
    """The position fix ``p`` [m]; whether it passed the gate."""
    r = s[S_POS_STD] * s[S_POS_STD]
    d2 = 0.0
    for i in range(3):
        nu = p[i] - x[X_P + i]
        d2 += nu * nu / (x[X_PP + 6 * i] + r)
    if d2 > s[S_GATE3]:
        return False
    for i in range(3):
        o = X_PP + 6 * i
        p00, p01, p02, p11, p12, p22 = x[o], x[o + 1], x[o + 2], x[o + 3], x[o + 4], x[o + 5]
        sn = p00 + r
        k0, k1, k2 = p00 / sn, p01 / sn, p02 / sn
        nu = p[i] - x[X_P + i]
        x[X_P + i] += k0 * nu
        x[X_V + i] += k1 * nu
        x[X_B + i] += k2 * nu
        # P <- (I - K H) P, H = [1, 0, 0]
        x[o], x[o + 1], x[o + 2] = p00 - k0 * p00, p01 - k0 * p01, p02 - k0 * p02
        x[o + 3], x[o + 4], x[o + 5] = p11 - k1 * p01, p12 - k1 * p02, p22 - k2 * p02
    return True


@jitable
def _fuse_swing(x, theta, s):
    """The swing fix ``theta`` [rad]; whether it passed the gate."""
    r = s[S_SWING_STD] * s[S_SWING_STD]
    d2 = 0.0
    for j in range(2):
        nu = theta[j] - x[X_TH + j]
        d2 += nu * nu / (x[X_SP + 3 * j] + r)
    if d2 > s[S_GATE2]:
        return False
    for j in range(2):
        o = X_SP + 3 * j
        p00, p01, p11 = x[o], x[o + 1], x[o + 2]
        sn = p00 + r
        k0, k1 = p00 / sn, p01 / sn
        nu = theta[j] - x[X_TH + j]
        x[X_TH + j] += k0 * nu
        x[X_THD + j] += k1 * nu
        x[o], x[o + 1], x[o + 2] = p00 - k0 * p00, p01 - k0 * p01, p11 - k1 * p01
    return True


@jitable
def _set_rotation(x, rot):
    for i in range(9):
        x[X_R + i] = rot[i]


@jitable
def _set_input(x, w, f, has_f):
    for i in range(3):
        x[X_W + i] = w[i]
        x[X_F + i] = f[i]
    x[X_HAS_F] = 1.0 if has_f else 0.0


@jitable
def _append(m, stamp_ns, x, s):
    """Append row ``x`` at ``stamp_ns`` (the newest), cutting the history to ``history_s``."""
    rows, stamps, k = m
    n = k[K_ROWS]
    keep_from = stamp_ns - int(s[S_HISTORY_S] * 1e9)
    # the oldest rows go: those the row after which is still older than the horizon, and
    # the first when the history is full
    cut = 0
    while cut + 1 < n and stamps[cut + 1] <= keep_from:
        cut += 1
    if n - cut >= HISTORY:
        cut = n - HISTORY + 1
    if cut > 0:
        rows[0:n - cut] = rows[cut:n].copy()
        stamps[0:n - cut] = stamps[cut:n].copy()
        n -= cut
    rows[n] = x
    stamps[n] = stamp_ns
    k[K_ROWS] = n + 1


@jitable
def fusion_output(m, s, stamp_ns):
    """The newest row as the state: (state, swing status, slack cable).

    The swing is measured when the newest frame fused saw the payload, predicted while its
    standard deviation stays under ``swing_trust_std_rad``, lost beyond.
    """
    rows, stamps, k = m
    x = rows[k[K_ROWS] - 1]
    p = (x[X_P], x[X_P + 1], x[X_P + 2])
    v = (x[X_V], x[X_V + 1], x[X_V + 2])
    r = (x[X_R], x[X_R + 1], x[X_R + 2], x[X_R + 3], x[X_R + 4], x[X_R + 5], x[X_R + 6],
         x[X_R + 7], x[X_R + 8])
    w = (x[X_W], x[X_W + 1], x[X_W + 2])
    status = SWING_LOST
    if k[K_HAS_SWING] == 1:
        std = math.sqrt(max(x[X_SP], x[X_SP + 3], 0.0))
        if k[K_FRAME_PAYLOAD] == 1 and k[K_SLACK] == 0:
            status = SWING_MEASURED
        elif std <= s[S_TRUST] or k[K_SLACK] == 1:
            status = SWING_PREDICTED if k[K_SLACK] == 0 else SWING_MEASURED
    swing, rate = (0.0, 0.0), (0.0, 0.0)
    if status != SWING_LOST:
        swing, rate = (x[X_TH], x[X_TH + 1]), (x[X_THD], x[X_THD + 1])
    return StateFloats(p, v, swing, rate, r, w), status, k[K_SLACK] == 1 and status != SWING_LOST


@jitable
def fusion_imu_step(m, s, stamp_ns, w, f, has_f):
    """An IMU report at ``stamp_ns``: the state propagated to it.

    ``w`` the body rate [rad/s], ``f`` the specific force [m/s^2] (body FLU; ``has_f`` False:
    the report has none). Returns OUTPUT (:func:`fusion_output` gives the state at the newest
    row's stamp: the report's, or a frame's fused after it), NO_OUTPUT (not started, coasting
    too long) or a rejection.
    """
    rows, stamps, k = m
    for i in range(3):
        if not (math.isfinite(w[i]) and math.isfinite(f[i])):
            k[K_NON_FINITE] += 1
            return REJECTED_NON_FINITE
    if k[K_HAS_IMU] == 1 and stamp_ns <= k[K_LAST_IMU]:
        k[K_NOT_INCREASING] += 1
        return REJECTED_NOT_INCREASING
    k[K_LAST_IMU], k[K_HAS_IMU] = stamp_ns, 1
    if k[K_INIT] == 0:
        return NO_OUTPUT
    n = k[K_ROWS]
    if stamp_ns <= stamps[n - 1]:
        # a report of the newest fix's instant, or of just before it (the frame came first,
        # the report behind it over its own link): it holds from that row on, and the state
        # is that row's, at the row's stamp
        _set_input(rows[n - 1], w, f, has_f)
        if (stamps[n - 1] - k[K_LAST_FRAME]) * 1e-9 > s[S_COAST]:
            return NO_OUTPUT
        return OUTPUT
    x = rows[n - 1].copy()
    _propagate(x, (stamp_ns - stamps[n - 1]) * 1e-9, s)
    _set_input(x, w, f, has_f)
    _append(m, stamp_ns, x, s)
    if (stamp_ns - k[K_LAST_FRAME]) * 1e-9 > s[S_COAST]:
        return NO_OUTPUT
    return OUTPUT


@jitable
def fusion_frame_step(m, s, stamp_ns, p, q, payload, has_payload):
    """One mocap frame captured at ``stamp_ns``, fused at that time.

    The vehicle's position ``p`` [m] and orientation ``q`` (w, x, y, z; body -> world), the
    payload marker ``payload`` [m] when ``has_payload``. Returns INITIALISED (the first
    frame, or the first after ``coast_timeout_s``), FUSED, OUTPUT (fused, and without an
    IMU stream the state at the frame is the output), DROPPED_TOO_OLD or a rejection; the
    counters count each.
    """
    rows, stamps, k = m
    for i in range(3):
        if not (math.isfinite(p[i]) and (not has_payload or math.isfinite(payload[i]))):
            k[K_NON_FINITE] += 1
            return REJECTED_NON_FINITE
    for i in range(4):
        if not math.isfinite(q[i]):
            k[K_NON_FINITE] += 1
            return REJECTED_NON_FINITE
    qn = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if abs(qn - 1.0) > s[S_QUAT_TOL]:
        k[K_NON_UNIT] += 1
        return REJECTED_NON_UNIT
    if k[K_INIT] == 1 and stamp_ns <= k[K_LAST_FRAME]:
        k[K_NOT_INCREASING] += 1
        return REJECTED_NOT_INCREASING
    rot = vec3.quat_to_rot(q)
    theta = (0.0, 0.0)
    length = 0.0
    if has_payload:
        d = vec3.sub(payload, p)
        length = vec3.norm(d)
        if length >= 1e-9:
            theta = swing_angles(d, length)
    seen = has_payload and length >= 1e-9
    imu_live = k[K_HAS_IMU] == 1 and (stamp_ns - k[K_LAST_IMU]) * 1e-9 <= s[S_IMU_TIMEOUT]
    if k[K_INIT] == 0 or (stamp_ns - k[K_LAST_FRAME]) * 1e-9 > s[S_COAST]:
        # start (again): everything from this frame
        if k[K_INIT] == 1:
            k[K_RESTARTS] += 1
        x = rows[k[K_ROWS] - 1].copy() if k[K_ROWS] > 0 else np.zeros(X_N)
        if k[K_ROWS] == 0:
            _set_input(x, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), False)
        _start_position(x, p, s)
        _set_rotation(x, rot)
        k[K_HAS_SWING] = 0
        x[X_CABLE] = length if seen else s[S_CABLE]
        if seen:
            _start_swing(x, theta, s)
            k[K_HAS_SWING] = 1
            k[K_LAST_SWING] = stamp_ns
        k[K_SLACK] = 1 if seen and length < s[S_SLACK] else 0
        if not imu_live:
            _set_input(x, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), False)
        k[K_ROWS] = 0
        _append(m, stamp_ns, x, s)
        k[K_INIT], k[K_LAST_FRAME], k[K_FRAME_PAYLOAD] = 1, stamp_ns, 1 if seen else 0
        k[K_RUN_POS], k[K_RUN_SWING], k[K_RUN_ROT] = 0, 0, 0
        k[K_FUSED] += 1
        return INITIALISED
    n = k[K_ROWS]
    if stamp_ns < stamps[0]:
        k[K_TOO_OLD] += 1
        return DROPPED_TOO_OLD
    # the row at or before the capture
    j = n - 1
    while stamps[j] > stamp_ns:
        j -= 1
    x = rows[j].copy()
    if not imu_live:
        _set_input(x, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), False)
    _propagate(x, (stamp_ns - stamps[j]) * 1e-9, s)
    # the orientation
    rp = (x[X_R], x[X_R + 1], x[X_R + 2], x[X_R + 3], x[X_R + 4], x[X_R + 5], x[X_R + 6],
          x[X_R + 7], x[X_R + 8])
    if vec3.norm(vec3.log_so3(vec3.matmul_t(rp, rot))) <= s[S_ROT_GATE]:
        _set_rotation(x, rot)
        k[K_RUN_ROT] = 0
    else:
        k[K_GATED_ROT] += 1
        k[K_RUN_ROT] += 1
        if k[K_RUN_ROT] >= s[S_RESET_AFTER]:
            _set_rotation(x, rot)
            k[K_RUN_ROT] = 0
            k[K_RESETS] += 1
    # the position
    if _fuse_position(x, p, s):
        k[K_RUN_POS] = 0
    else:
        k[K_GATED_POS] += 1
        k[K_RUN_POS] += 1
        if k[K_RUN_POS] >= s[S_RESET_AFTER]:
            _start_position(x, p, s)
            k[K_RUN_POS] = 0
            k[K_RESETS] += 1
    # the swing
    k[K_FRAME_PAYLOAD] = 0
    if seen:
        x[X_CABLE] = length
        slack = length < s[S_SLACK]
        if slack or k[K_HAS_SWING] == 0:
            # a slack cable's direction is no pendulum's: taken as measured, rate zero
            _start_swing(x, theta, s)
            ok = True
        else:
            ok = _fuse_swing(x, theta, s)
        if ok:
            k[K_RUN_SWING] = 0
            k[K_HAS_SWING], k[K_LAST_SWING], k[K_FRAME_PAYLOAD] = 1, stamp_ns, 1
        else:
            k[K_GATED_SWING] += 1
            k[K_RUN_SWING] += 1
            if k[K_RUN_SWING] >= s[S_RESET_AFTER]:
                _start_swing(x, theta, s)
                k[K_RUN_SWING] = 0
                k[K_RESETS] += 1
                k[K_HAS_SWING], k[K_LAST_SWING], k[K_FRAME_PAYLOAD] = 1, stamp_ns, 1
        k[K_SLACK] = 1 if slack else 0
    k[K_LAST_FRAME] = stamp_ns
    k[K_FUSED] += 1
    # the rows after the capture, propagated again from the fused state with their inputs
    if stamps[j] == stamp_ns:
        rows[j] = x
        start = j + 1
    else:
        # a row at the capture goes in after row j
        if j == n - 1:
            _append(m, stamp_ns, x, s)
            return OUTPUT if not imu_live else FUSED
        if n >= HISTORY:  # full: the oldest row goes
            rows[0:n - 1] = rows[1:n].copy()
            stamps[0:n - 1] = stamps[1:n].copy()
            n -= 1
            j -= 1
        rows[j + 2:n + 1] = rows[j + 1:n].copy()
        stamps[j + 2:n + 1] = stamps[j + 1:n].copy()
        rows[j + 1] = x
        stamps[j + 1] = stamp_ns
        n += 1
        k[K_ROWS] = n
        start = j + 2
    for i in range(start, n):
        y = rows[i - 1].copy()
        _propagate(y, (stamps[i] - stamps[i - 1]) * 1e-9, s)
        for c in range(X_W, X_CABLE):  # each row keeps its own input
            y[c] = rows[i][c]
        rows[i] = y
    return OUTPUT if not imu_live else FUSED


class FusingEstimator:
    """The fusing estimator for the estimator node: the step functions above on one memory.

    :meth:`add_imu` for each IMU report returns the state at the report's stamp
    (:class:`~fts_aerial.core.estimator.EstimatorOutput`) once a frame started the filter;
    :meth:`add_frame` fuses one mocap frame (both markers of one stamp) and returns a state
    only while no IMU reports (a constant-velocity model at each frame then). ``counters``
    holds what was fused, dropped, gated and rejected.
    """

    def __init__(self, params: 'EstimatorParams') -> None:
        from fts_aerial.core.estimator import fusion_settings
        self.params = params
        self.settings = fusion_settings(params)
        self.memory = fusion_memory()
        self._payload_m: vec3.Vec3 | None = None  # the last payload position seen [m]

    @property
    def counters(self) -> dict[str, int]:
        """Frames fused, dropped, gated; restarts; rejections (:data:`COUNTERS`)."""
        return {name: int(self.memory.k[slot]) for name, slot in COUNTERS.items()}

    def _output(self, stamp_ns: int) -> 'EstimatorOutput':
        from fts_aerial.core.estimator import EstimatorOutput, SwingStatus
        floats, status, slack = fusion_output(self.memory, self.settings, stamp_ns)
        swing = (SwingStatus.MEASURED, SwingStatus.PREDICTED, SwingStatus.LOST)[status]
        row = self.memory.rows[self.memory.k[K_ROWS] - 1]
        return EstimatorOutput(stamp_ns=int(stamp_ns), floats=floats, swing_status=swing,
                               slack_cable=bool(slack),
                               cable_length_measured_m=float(row[X_CABLE]),
                               payload_position_m=None if swing is SwingStatus.LOST
                               else self._payload_m)

    def add_imu(self, stamp_ns: int, angular_velocity: Sequence[float],
                specific_force: Sequence[float] | None) -> 'EstimatorOutput | None':
        """An IMU report (body FLU: rate [rad/s], specific force [m/s^2] or None).

        The state returned is at :attr:`newest_stamp_ns`: the report's stamp, or that of a
        frame fused after the report's instant.
        """
        f = (0.0, 0.0, 0.0) if specific_force is None else vec3.vec(specific_force)
        code = fusion_imu_step(self.memory, self.settings, int(stamp_ns),
                               vec3.vec(angular_velocity), f, specific_force is not None)
        return self._output(self.newest_stamp_ns) if code == OUTPUT else None

    @property
    def newest_stamp_ns(self) -> int:
        """The stamp of the newest state (the last report's, or a later frame's) [ns]."""
        k = self.memory.k
        return int(self.memory.stamps_ns[k[K_ROWS] - 1]) if k[K_ROWS] else 0

    def add_frame(self, stamp_ns: int, position: Sequence[float],
                  quaternion_wxyz: Sequence[float], payload: Sequence[float] | None
                  ) -> 'EstimatorOutput | None':
        """One mocap frame: the vehicle's pose and the payload marker of the same stamp.

        Position world ENU [m], orientation body -> world (w, x, y, z); payload None: not seen.
        """
        q = tuple(float(c) for c in quaternion_wxyz)
        if len(q) != 4:
            raise ValueError(f'a quaternion has 4 components, not {len(q)}')
        pp = (0.0, 0.0, 0.0) if payload is None else vec3.vec(payload)
        code = fusion_frame_step(self.memory, self.settings, int(stamp_ns), vec3.vec(position),
                                 q, pp, payload is not None)
        if payload is not None and code in (FUSED, OUTPUT, INITIALISED):
            self._payload_m = pp
        return self._output(stamp_ns) if code == OUTPUT else None

    def is_stale(self, now_ns: int) -> bool:
        """Whether no frame was fused for the coast timeout (no state is published then)."""
        k = self.memory.k
        return k[K_INIT] == 0 or (now_ns - k[K_LAST_FRAME]) * 1e-9 > \
            self.params.fusion.coast_timeout_s

    def covariances(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The newest state's covariances as Odometry carries them (row-major 6x6 each).

        Pose: the position's (world) in its 3x3 block; the orientation's is the mocap's,
        not estimated here, and left zero. Twist: the velocity's rotated into the body,
        R^T P_v R; the body rate's (the gyro's) left zero.
        """
        k = self.memory.k
        pose, twist = [0.0] * 36, [0.0] * 36
        if k[K_ROWS] == 0:
            return tuple(pose), tuple(twist)
        x = self.memory.rows[k[K_ROWS] - 1]
        r = np.array(x[X_R:X_R + 9]).reshape(3, 3)
        pv = np.diag([x[X_PP + 6 * i + 3] for i in range(3)])
        pv_body = r.T @ pv @ r
        for i in range(3):
            pose[7 * i] = float(x[X_PP + 6 * i])
            for j in range(3):
                twist[6 * i + j] = float(pv_body[i, j])
        return tuple(pose), tuple(twist)

    def swing_std_rad(self) -> float:
        """The larger of the two swing angles' standard deviations [rad]."""
        k = self.memory.k
        if k[K_ROWS] == 0:
            return math.inf
        x = self.memory.rows[k[K_ROWS] - 1]
        return math.sqrt(max(x[X_SP], x[X_SP + 3], 0.0))
