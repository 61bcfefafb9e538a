"""The compiled flight: one campaign run of the offline closed loop, compiled by numba.

:func:`fly_compiled` is :func:`fts_aerial.sim.runner.run_closed_loop` without the log objects:
the same event loop on the same int-nanosecond grid (damage events, mocap frames on their grid,
delivery after the latency, the estimator, the supervisor on each delivered state, the
watchdog's failsafe on its half-period grid, the zero-order hold, RK4 plant steps), recording
only what the campaign's metrics read. Every equation it evaluates is a core function marked
``@jitable`` (:mod:`fts_aerial.core.jit`), compiled here rather than copied:

- plant (1)-(8), its slack cable and floor: :func:`~fts_aerial.core.plant.hybrid_advance`;
- mocap: :func:`~fts_aerial.core.world.mocap_pose` on the rows of
  :meth:`~fts_aerial.core.world.MocapSimulator.frame_draws`;
- estimator: :func:`~fts_aerial.core.estimator.alpha_beta_step`,
  :func:`~fts_aerial.core.plant.swing_angles`, :func:`~fts_aerial.core.vec3.rotation_rate`;
- FTDO (9)-(16): :func:`~fts_aerial.core.ftdo.observer_channel_step`,
  :func:`~fts_aerial.core.ftdo.nominal_accelerations`;
- control (24)-(37): :func:`~fts_aerial.core.controllers.geometric_step`, the failsafe's
  :func:`~fts_aerial.core.controllers.level_hold_step`;
- rotors (Remark 2): :func:`~fts_aerial.core.damage.mixer_speeds`,
  :func:`~fts_aerial.core.damage.mixer_wrench`;
- the attitude loop (``scenario.attitude_loop``): :func:`~fts_aerial.core.autopilot.limit_tilt`,
  :func:`~fts_aerial.core.autopilot.thrust_normalise`,
  :func:`~fts_aerial.core.autopilot.thrust_newtons`,
  :func:`~fts_aerial.core.autopilot.rate_loop_torque`.

What is written here is the bookkeeping around them, mirroring the scalar classes it stands for
(:class:`~fts_aerial.core.estimator.Estimator`, :class:`~fts_aerial.core.ftdo.Ftdo`,
:class:`~fts_aerial.core.controllers.GeometricController`,
:class:`~fts_aerial.core.supervisor.Supervisor`, the runner's loop) with the campaign's
settings: the goal is known from t = 0, something applies the commands, no command latency.
``test/test_campaign_kernel.py`` holds the two together: the rows of both paths agree to 1e-6 m
over runs with every controller, damage on one to three rotors, noise, dropouts, occlusions
and frame loss.
"""

from __future__ import annotations

import hashlib
import math
import os
import sys
from pathlib import Path

import numba
import numpy as np
from numba.core import config as numba_config
from numba.extending import register_jitable

from fts_aerial.core import (autopilot, controllers, damage, estimator, ftdo, jit, plant, vec3,
                             world)
from fts_aerial.core.jit import JITABLE

__all__ = ['fly_compiled', 'ROW_FIELDS', 'STATUS_OK', 'STATUS_LEFT_BOX', 'STATUS_NON_FINITE',
           'STATUS_CRASHED', 'cache_dir', 'kernel_sources', 'compile_lock_path']

for _fn, _inline in JITABLE:
    register_jitable(inline='always' if _inline else 'never')(_fn)
del _fn, _inline

# the modules whose functions the kernel calls (imported for their @jitable marks)
_MODULES = (autopilot, controllers, damage, estimator, ftdo, jit, plant, vec3, world)


def kernel_sources() -> list[Path]:
    """The source files whose code the kernel compiles (its own and the core's)."""
    return [Path(m.__file__) for m in (*_MODULES, sys.modules[__name__])]


def cache_dir(sources: list[Path], parent: str | None = None) -> str | None:
    """Where numba keeps this kernel's machine code: a directory per version of ``sources``.

    numba's own cache checks only the decorated function's file, not the core functions it
    compiles in, so a cache beside this module could serve code of an older core. The
    directory name is a hash of every source involved (and numba's version) instead, under
    ``parent`` (default ``$FTS_NUMBA_CACHE``, else ``~/.cache/fts_aerial/numba``). None (no
    caching, a compile per process) when it cannot be created.
    """
    digest = hashlib.sha256(numba.__version__.encode())
    for source in sources:
        digest.update(source.read_bytes())
    parent = parent or os.environ.get('FTS_NUMBA_CACHE') or os.path.join(
        os.path.expanduser('~'), '.cache', 'fts_aerial', 'numba')
    path = os.path.join(parent, digest.hexdigest()[:16])
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return None
    return path if os.access(path, os.W_OK) else None


_CACHE_DIR = cache_dir(kernel_sources())


def compile_lock_path() -> str | None:
    """The file whose lock the processes of this machine take to compile the kernel once."""
    return None if _CACHE_DIR is None else os.path.join(_CACHE_DIR, '.compile.lock')


_USER_CACHE_DIR = numba_config.CACHE_DIR
numba_config.CACHE_DIR = _CACHE_DIR or ''  # read as each function below is decorated
_njit = numba.njit(cache=_CACHE_DIR is not None)

#: the columns of the recorded rows (one per command sent, as the runner's log records them)
ROW_FIELDS = ('t_ns', 'x', 'y', 'z', 'goal_x', 'goal_y', 'goal_z', 'theta_x', 'theta_y',
              'w1', 'w2', 'w3', 'w4', 'fhat_x', 'fhat_y', 'fhat_z', 'ftrue_x', 'ftrue_y',
              'ftrue_z', 'that_x', 'that_y', 'that_z', 'ttrue_x', 'ttrue_y', 'ttrue_z',
              'failsafe')

#: how a flight ended
STATUS_OK, STATUS_LEFT_BOX, STATUS_NON_FINITE, STATUS_CRASHED = 0, 1, 2, 3

_NS = 1_000_000_000
_RING = 64  # captured frames not yet delivered, at most (latency / frame period + 1)

# supervisor modes (core.supervisor.Mode)
_GOAL, _FAILSAFE, _SILENT = 2, 3, 4


@_njit
def _in_windows(t_ns, windows):
    for i in range(windows.shape[0]):
        if windows[i, 0] <= t_ns < windows[i, 1]:
            return True
    return False


@_njit
def _finite3(a):
    return math.isfinite(a[0]) and math.isfinite(a[1]) and math.isfinite(a[2])


@_njit
def _finite(a, n):
    """Whether the first ``n`` entries of ``a`` are finite."""
    for i in range(n):
        if not math.isfinite(a[i]):
            return False
    return True


@_njit
def fly_compiled(c, gc, y0, w0, duration_ns, stop_box_m, ctrl_f, ctrl_v, ctrl_m, law,
                 uses_observer, obs_f, obs_v, sgn, sup_f, est_f, mix_inv, mix_rows, mix_sq,
                 damage_ns, damage_rows, frame_ns, latency_ns, mocap_f, normals, uniforms,
                 dropouts_ns, occlusions_ns, ap_f, ap_v, out):
    """Fly one run; returns (rows recorded into ``out``, status, frames lost).

    Arguments (all SI, frames as in the runner; packed by :mod:`fts_aerial.campaign.batch`):
    ``c`` :func:`~fts_aerial.core.plant.plant_constants`, ``gc`` its
    :func:`~fts_aerial.core.plant.ground_constants`, ``y0`` and ``w0`` the initial hybrid
    state (:func:`~fts_aerial.core.plant.hybrid_advance`);
    ``ctrl_f`` (mass, hover thrust, vartheta, yaw_d, k_R, k_Omega, filter_s, period_ns,
    chi gain, g), ``ctrl_v`` (K_p, K_d), ``ctrl_m`` (J, J^-1); ``obs_f`` (alpha_chi, beta_chi,
    alpha_omega, beta_omega, switching gain), ``obs_v`` (c_alpha, c_beta, eta+kappa of the chi
    channel, then of the omega channel); ``sup_f`` (stale timeout, swing timeout, descent
    fraction, IMU timeout); ``est_f`` (position alpha, beta, swing alpha, beta, occlusion
    timeout, stale timeout, quaternion tolerance, gyro timeout, rate filter, pairing
    tolerance, slack length = slack ratio x l); the mixer's nominal inverse and rows,
    (sq_min, sq_max); damage instants [ns] and the actual mixer rows after each; the mocap
    grid and latency [ns], ``mocap_f`` (dropout probability, orientation and position noise
    std), the frames' draws, the dropout and occlusion windows [ns]; ``ap_f`` (attitude loop
    on, its period [ns], tilt clamp [rad], thrust model kind, hover throttle, f_max [N], rate
    clamp, integral clamp) and ``ap_v`` (K_att, K_p, K_i, K_d) of the attitude loop; ``out``
    (rows, 26) receives :data:`ROW_FIELDS`.
    """
    # -- settings
    mass, hover_n, vartheta, yaw_d = ctrl_f[0], ctrl_f[1], ctrl_f[2], ctrl_f[3]
    k_r, k_w, filter_s = ctrl_f[4], ctrl_f[5], ctrl_f[6]
    period_ns = int(ctrl_f[7])
    chi_gain, g = ctrl_f[8], ctrl_f[9]
    kp = (ctrl_v[0, 0], ctrl_v[0, 1], ctrl_v[0, 2])
    kd = (ctrl_v[1, 0], ctrl_v[1, 1], ctrl_v[1, 2])
    j = (ctrl_m[0, 0], ctrl_m[0, 1], ctrl_m[0, 2], ctrl_m[0, 3], ctrl_m[0, 4], ctrl_m[0, 5],
         ctrl_m[0, 6], ctrl_m[0, 7], ctrl_m[0, 8])
    jinv = (ctrl_m[1, 0], ctrl_m[1, 1], ctrl_m[1, 2], ctrl_m[1, 3], ctrl_m[1, 4], ctrl_m[1, 5],
            ctrl_m[1, 6], ctrl_m[1, 7], ctrl_m[1, 8])
    a_chi_p, b_chi_p, a_om_p, b_om_p, k_sw = obs_f[0], obs_f[1], obs_f[2], obs_f[3], obs_f[4]
    ca_chi = (obs_v[0, 0], obs_v[0, 1], obs_v[0, 2])
    cb_chi = (obs_v[1, 0], obs_v[1, 1], obs_v[1, 2])
    ek_chi = (obs_v[2, 0], obs_v[2, 1], obs_v[2, 2])
    ca_om = (obs_v[3, 0], obs_v[3, 1], obs_v[3, 2])
    cb_om = (obs_v[4, 0], obs_v[4, 1], obs_v[4, 2])
    ek_om = (obs_v[5, 0], obs_v[5, 1], obs_v[5, 2])
    stale_s, swing_timeout_s, descent, imu_timeout_s = sup_f[0], sup_f[1], sup_f[2], sup_f[3]
    pos_a, pos_b, sw_a, sw_b = est_f[0], est_f[1], est_f[2], est_f[3]
    occl_s, est_stale_s, quat_tol, gyro_timeout_s = est_f[4], est_f[5], est_f[6], est_f[7]
    rate_filter_s, pairing_s, slack_length = est_f[8], est_f[9], est_f[10]
    inv = (mix_inv[0], mix_inv[1], mix_inv[2], mix_inv[3], mix_inv[4], mix_inv[5], mix_inv[6],
           mix_inv[7], mix_inv[8], mix_inv[9], mix_inv[10], mix_inv[11], mix_inv[12],
           mix_inv[13], mix_inv[14], mix_inv[15])
    nominal = (mix_rows[0], mix_rows[1], mix_rows[2], mix_rows[3], mix_rows[4], mix_rows[5],
               mix_rows[6], mix_rows[7], mix_rows[8], mix_rows[9], mix_rows[10], mix_rows[11],
               mix_rows[12], mix_rows[13], mix_rows[14], mix_rows[15])
    actual = nominal
    sq_min, sq_max = mix_sq[0], mix_sq[1]
    dropout_p, s_rot, s_pos = mocap_f[0], mocap_f[1], mocap_f[2]
    zero3 = (0.0, 0.0, 0.0)
    loop_on, ap_period_ns, tilt_max = ap_f[0] > 0.5, int(ap_f[1]), ap_f[2]
    thrust_kind, hover_throttle, max_thrust = int(ap_f[3]), ap_f[4], ap_f[5]
    ap_rate_max, ap_i_max = ap_f[6], ap_f[7]
    k_att = (ap_v[0, 0], ap_v[0, 1], ap_v[0, 2])
    ap_kp = (ap_v[1, 0], ap_v[1, 1], ap_v[1, 2])
    ap_ki = (ap_v[2, 0], ap_v[2, 1], ap_v[2, 2])
    ap_kd = (ap_v[3, 0], ap_v[3, 1], ap_v[3, 2])
    goal = (ctrl_v[2, 0], ctrl_v[2, 1], ctrl_v[2, 2])
    start = (y0[0], y0[1], y0[2])

    # -- plant and world
    y, w = y0, w0
    t_ns = 0
    applied_f, applied_tau = 0.0, zero3
    next_damage = 0
    next_frame = 0
    frame_k = 0
    frames_lost = 0
    ring_stamp = np.zeros(_RING, np.int64)
    ring_quad = np.zeros((_RING, 3))
    ring_quat = np.zeros((_RING, 4))
    ring_payload = np.zeros((_RING, 3))
    ring_has_payload = np.zeros(_RING, np.bool_)
    head, tail = 0, 0

    # -- estimator (core.estimator.Estimator)
    quad_stamp, has_quad_stamp = 0, False
    payload_stamp, has_payload_stamp = 0, False
    payload_pos = zero3
    payload_used, has_payload_used = 0, False
    rot_prev, has_rot_prev = vec3.IDENTITY, False
    rate_pose = zero3
    gyro, gyro_stamp, has_gyro = zero3, 0, False
    swing_stamp, has_swing_stamp = 0, False
    px, pv, p_init = zero3, zero3, False
    sx, sv, s_init = (0.0, 0.0), (0.0, 0.0), False
    has_est = False

    # -- supervisor (core.supervisor.Supervisor) and the controller's memory
    sup_swing_stamp, sup_swing, sup_swing_rate, has_sup_swing = 0, (0.0, 0.0), (0.0, 0.0), False
    imu_t, imu_omega, imu_quat, has_imu = 0.0, zero3, (1.0, 0.0, 0.0, 0.0), False
    last_stamp, has_last_stamp = 0, False
    last_state_t = 0.0
    last_failsafe_t = -math.inf
    mode = 0
    hold, has_hold = zero3, False
    has_last_out = False
    last_fhat, last_that, last_vgoal = zero3, zero3, zero3
    has_rd_prev, rd_prev, omega_d, omega_d_dot = False, vec3.IDENTITY, zero3, zero3
    must_reset = False  # a non-finite command restarts the controller's memory
    # FTDO (core.ftdo.Ftdo): chi channel then omega channel
    has_a_chi_prev, a_chi_prev = False, zero3
    c_xi, c_delta, c_e, c_in, c_step, c_init = zero3, zero3, zero3, zero3, zero3, False
    o_xi, o_delta, o_e, o_in, o_step, o_init = zero3, zero3, zero3, zero3, zero3, False

    # -- the attitude loop: setpoint, autopilot memory, what its last period made the rotors do
    sp_r, sp_f, has_sp = vec3.IDENTITY, 0.0, False
    ap_int, ap_e_prev, ap_has_prev = zero3, zero3, False
    next_ap = 0
    last_mix = _mix(0.0, zero3, inv, nominal, actual, sq_min, sq_max)
    has_mix = False

    # -- runner
    last_state_ns, has_last_state = 0, False
    next_tick = 0
    half_period_ns = period_ns // 2
    stale_ns_int = int(stale_s * _NS)
    rows = 0
    status = STATUS_OK

    while t_ns <= duration_ns:
        while next_damage < damage_ns.shape[0] and damage_ns[next_damage] <= t_ns:
            r = damage_rows[next_damage]
            actual = (r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8], r[9], r[10], r[11],
                      r[12], r[13], r[14], r[15])
            next_damage += 1
        if t_ns >= next_frame:
            q_true = (y[10], y[11], y[12], y[13])
            rot_true = vec3.quat_to_rot(q_true)
            omega_true = (y[14], y[15], y[16])
            # Supervisor.on_imu, Estimator.add_gyro
            imu_q = vec3.rot_to_quat(rot_true)
            if _finite3(omega_true) and math.isfinite(imu_q[0]) and math.isfinite(imu_q[1]) \
                    and math.isfinite(imu_q[2]) and math.isfinite(imu_q[3]):
                imu_t, imu_omega, imu_quat, has_imu = t_ns * 1e-9, omega_true, imu_q, True
            if _finite3(omega_true) and (not has_gyro or t_ns > gyro_stamp):
                gyro, gyro_stamp, has_gyro = omega_true, t_ns, True
            # MocapSimulator.capture
            lost = _in_windows(t_ns, dropouts_ns) or uniforms[frame_k] < dropout_p
            if lost:
                frames_lost += 1
            else:
                payload_true = plant.payload_state(c, y, w)[0]
                quad, quat, payload = world.mocap_pose((y[0], y[1], y[2]), rot_true,
                                                       payload_true, normals[frame_k], s_rot,
                                                       s_pos)
                slot = tail % _RING
                ring_stamp[slot] = t_ns
                for i in range(3):
                    ring_quad[slot, i] = quad[i]
                    ring_payload[slot, i] = payload[i]
                for i in range(4):
                    ring_quat[slot, i] = quat[i]
                ring_has_payload[slot] = not _in_windows(t_ns, occlusions_ns)
                tail += 1
            frame_k += 1
            next_frame += frame_ns
        while head < tail and ring_stamp[head % _RING] + latency_ns <= t_ns:
            slot = head % _RING
            head += 1
            stamp = ring_stamp[slot]
            p = (ring_quad[slot, 0], ring_quad[slot, 1], ring_quad[slot, 2])
            q = (ring_quat[slot, 0], ring_quat[slot, 1], ring_quat[slot, 2], ring_quat[slot, 3])
            # Estimator.add_payload
            if ring_has_payload[slot]:
                pp = (ring_payload[slot, 0], ring_payload[slot, 1], ring_payload[slot, 2])
                if _finite3(pp) and (not has_payload_stamp or stamp > payload_stamp):
                    payload_stamp, has_payload_stamp, payload_pos = stamp, True, pp
            # Estimator.add_quad_pose
            if not (_finite3(p) and math.isfinite(q[0]) and math.isfinite(q[1])
                    and math.isfinite(q[2]) and math.isfinite(q[3])):
                continue
            if abs(math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) - 1.0) \
                    > quat_tol:
                continue
            if has_quad_stamp and stamp <= quad_stamp:
                continue
            rotation = vec3.quat_to_rot(q)
            dt_est = 0.0 if not has_quad_stamp else (stamp - quad_stamp) * 1e-9
            quad_stamp, has_quad_stamp = stamp, True
            if dt_est > est_stale_s:
                p_init = False
                has_rot_prev = False
                rate_pose = zero3
            fresh_start = not p_init
            if not p_init:
                px, pv, p_init = p, zero3, True
            else:
                h_est = dt_est if dt_est > 0 else 1.0
                x0, v0 = estimator.alpha_beta_step(px[0], pv[0], p[0], h_est, pos_a, pos_b)
                x1, v1 = estimator.alpha_beta_step(px[1], pv[1], p[1], h_est, pos_a, pos_b)
                x2, v2 = estimator.alpha_beta_step(px[2], pv[2], p[2], h_est, pos_a, pos_b)
                px, pv = (x0, x1, x2), (v0, v1, v2)
            if has_rot_prev and dt_est > 0.0:
                k_lp = dt_est / (rate_filter_s + dt_est)
                rate_pose = vec3.low_pass(rate_pose, vec3.rotation_rate(rot_prev, rotation,
                                                                        dt_est), k_lp)
            rot_prev, has_rot_prev = rotation, True
            # Estimator._update_swing
            swing_status = 2  # 0 measured, 1 predicted, 2 lost
            fresh = has_payload_stamp and (not has_payload_used or payload_stamp != payload_used) \
                and abs(stamp - payload_stamp) <= pairing_s * _NS
            measured = False
            if fresh:
                d = vec3.sub(payload_pos, p)
                length = vec3.norm(d)
                if length >= 1e-9:
                    theta = estimator.swing_angles(d, length)
                    dt_sw = 0.0 if not has_swing_stamp else (stamp - swing_stamp) * 1e-9
                    if dt_sw > occl_s or length < slack_length:
                        s_init = False  # a slack cable's direction is no pendulum's
                    if not s_init:
                        sx, sv, s_init = theta, (0.0, 0.0), True
                    else:
                        h_sw = dt_sw if dt_sw > 0 else 1.0
                        x0, v0 = estimator.alpha_beta_step(sx[0], sv[0], theta[0], h_sw, sw_a,
                                                           sw_b)
                        x1, v1 = estimator.alpha_beta_step(sx[1], sv[1], theta[1], h_sw, sw_a,
                                                           sw_b)
                        sx, sv = (x0, x1), (v0, v1)
                    swing_stamp, has_swing_stamp = stamp, True
                    payload_used, has_payload_used = payload_stamp, True
                    measured = True
                    swing_status = 0
            if not measured and has_swing_stamp:
                if (stamp - swing_stamp) * 1e-9 <= occl_s:
                    swing_status = 1
            if fresh_start:
                continue
            est_swing, est_swing_rate = (0.0, 0.0), (0.0, 0.0)
            if swing_status != 2:
                age = (stamp - swing_stamp) * 1e-9
                est_swing = (sx[0] + sv[0] * age, sx[1] + sv[1] * age)
                est_swing_rate = sv
            est_omega = rate_pose
            if has_gyro and abs(stamp - gyro_stamp) * 1e-9 <= gyro_timeout_s:
                est_omega = gyro
            has_est = True
            # the runner: Supervisor.on_swing, then Supervisor.on_state
            if swing_status != 2:
                sup_swing_stamp, sup_swing, sup_swing_rate = stamp, est_swing, est_swing_rate
                has_sup_swing = True
            t_s = t_ns * 1e-9
            if has_last_stamp and stamp - last_stamp < period_ns // 2:
                continue  # decimated
            swing_u, swing_rate_u = (0.0, 0.0), (0.0, 0.0)
            if has_sup_swing and abs(stamp - sup_swing_stamp) <= swing_timeout_s * _NS:
                swing_u, swing_rate_u = sup_swing, sup_swing_rate
            stale = mode == _FAILSAFE or mode == _SILENT
            reset = False
            resync = False
            if not has_last_stamp:
                reset = True
                dt = period_ns * 1e-9
            elif stamp - last_stamp > stale_s * _NS or stale:
                resync = True
                dt = period_ns * 1e-9
            else:
                dt = (stamp - last_stamp) * 1e-9
            last_stamp, has_last_stamp = stamp, True
            last_state_t = t_s
            if not has_hold:
                hold, has_hold = px, True
            mode = _GOAL
            if reset or must_reset:  # GeometricController.reset
                must_reset = False
                has_a_chi_prev = False
                c_xi, c_delta, c_e, c_in, c_step, c_init = zero3, zero3, zero3, zero3, zero3, \
                    False
                o_xi, o_delta, o_e, o_in, o_step, o_init = zero3, zero3, zero3, zero3, zero3, \
                    False
                has_rd_prev, omega_d, omega_d_dot = False, zero3, zero3
            if resync:  # GeometricController.resync
                has_a_chi_prev = False
                c_init, c_in = False, zero3
                o_init, o_in = False, zero3
                has_rd_prev, omega_d, omega_d_dot = False, zero3, zero3
            # GeometricController.step
            a_dis, tau_dis = zero3, zero3
            if uses_observer:
                chi_rate = vec3.axpy(chi_gain, plant.payload_offset_rate(swing_u, swing_rate_u),
                                     pv)
                if not c_init:
                    c_delta, c_e, c_init = chi_rate, zero3, True
                else:
                    c_xi, c_delta, c_e, step = ftdo.observer_channel_step(
                        chi_rate, c_delta, c_e, c_in, c_xi, c_step, dt, ca_chi, cb_chi,
                        a_chi_p, b_chi_p, ek_chi, k_sw, sgn)
                    if not sgn:
                        c_step = step
                if not o_init:
                    o_delta, o_e, o_init = est_omega, zero3, True
                else:
                    o_xi, o_delta, o_e, step = ftdo.observer_channel_step(
                        est_omega, o_delta, o_e, o_in, o_xi, o_step, dt, ca_om, cb_om, a_om_p,
                        b_om_p, ek_om, k_sw, sgn)
                    if not sgn:
                        o_step = step
                a_dis, tau_dis = c_xi, vec3.mul(j, o_xi)
            thrust, torque, r_d, omega_d_n, omega_d_dot_n, gamma_d, f_gamma = \
                controllers.geometric_step(
                    law, kp, kd, mass, hover_n, vartheta, yaw_d, k_r, k_w, filter_s, j, inv,
                    nominal, sq_min, sq_max, px, pv, rotation, est_omega, swing_u, swing_rate_u,
                    goal, a_dis, tau_dis, dt, has_rd_prev, rd_prev, omega_d, omega_d_dot)
            rd_prev, has_rd_prev, omega_d, omega_d_dot = r_d, True, omega_d_n, omega_d_dot_n
            if uses_observer:  # Ftdo.set_input
                a_chi, a_om = ftdo.nominal_accelerations(thrust, torque, rotation, est_omega,
                                                         mass, g, j, jinv)
                held = a_chi
                if has_a_chi_prev:
                    held = (0.5 * (a_chi[0] + a_chi_prev[0]), 0.5 * (a_chi[1] + a_chi_prev[1]),
                            0.5 * (a_chi[2] + a_chi_prev[2]))
                a_chi_prev, has_a_chi_prev = a_chi, True
                c_in, o_in = held, a_om
            fhat = vec3.scale(mass, a_dis)
            if not (math.isfinite(thrust) and _finite3(torque) and _finite(r_d, 9)
                    and _finite3(omega_d) and _finite3(gamma_d) and _finite3(fhat)
                    and _finite3(tau_dis)):
                # Supervisor: not sent, observer restarted (GeometricController.reset); done
                # before the next step, as nothing reads the controller's memory till then
                must_reset = True
                continue
            has_last_out, last_fhat, last_that, last_vgoal = True, fhat, tau_dis, gamma_d
            last_state_ns, has_last_state = t_ns, True
            # the runner's send: the rotors (or the autopilot's setpoint), and the record
            mix = _mix(thrust, torque, inv, nominal, actual, sq_min, sq_max)
            if not loop_on:
                applied_f, applied_tau = mix[8], (mix[9], mix[10], mix[11])
            else:
                sp_r, sp_f, has_sp = _setpoint(r_d, thrust, tilt_max, thrust_kind, hover_n,
                                               hover_throttle, max_thrust)
                if has_mix:
                    mix = last_mix
            rows = _record(out, rows, has_est, t_ns, y, goal, fhat, tau_dis, mix, False)
        if has_last_state and t_ns >= next_tick:
            if t_ns - last_state_ns > stale_s * _NS:
                # Supervisor.on_tick
                t_s = t_ns * 1e-9
                if has_last_stamp and t_s - last_state_t > stale_s and \
                        not t_s - last_failsafe_t < period_ns * 1e-9 * 0.95:
                    last_failsafe_t = t_s
                    if not has_imu or t_s - imu_t > imu_timeout_s:
                        mode = _SILENT
                    else:
                        mode = _FAILSAFE
                        fhat_fs, that_fs = zero3, zero3
                        if has_last_out:
                            fhat_fs, that_fs = last_fhat, last_that
                        hover = hover_n - fhat_fs[2]
                        thrust, torque, r_d = controllers.level_hold_step(
                            j, k_r, k_w, vec3.quat_to_rot(imu_quat), imu_omega,
                            hover * (1.0 - descent), that_fs, inv, nominal, sq_min, sq_max)
                        vgoal = last_vgoal if has_last_out else hold
                        if math.isfinite(thrust) and _finite3(torque) and _finite(r_d, 9) \
                                and _finite3(vgoal) and _finite3(fhat_fs) and \
                                _finite3(that_fs):
                            mix = _mix(thrust, torque, inv, nominal, actual, sq_min, sq_max)
                            if not loop_on:
                                applied_f, applied_tau = mix[8], (mix[9], mix[10], mix[11])
                            else:
                                sp_r, sp_f, has_sp = _setpoint(r_d, thrust, tilt_max,
                                                               thrust_kind, hover_n,
                                                               hover_throttle, max_thrust)
                                if has_mix:
                                    mix = last_mix
                            rows = _record(out, rows, has_est, t_ns, y, goal, fhat_fs, that_fs,
                                           mix, True)
            next_tick = t_ns + half_period_ns
        if loop_on and t_ns >= next_ap:  # one period of the autopilot, on the true state
            if has_sp:
                tau_ap, ap_int, ap_e_prev = autopilot.rate_loop_torque(
                    j, k_att, ap_kp, ap_ki, ap_kd, ap_rate_max, ap_i_max,
                    vec3.quat_to_rot((y[10], y[11], y[12], y[13])), (y[14], y[15], y[16]), sp_r,
                    zero3, ap_int, ap_e_prev, ap_has_prev, ap_period_ns * 1e-9)
                ap_has_prev = True
                last_mix, has_mix = _mix(sp_f, tau_ap, inv, nominal, actual, sq_min,
                                         sq_max), True
                applied_f = last_mix[8]
                applied_tau = (last_mix[9], last_mix[10], last_mix[11])
            next_ap += ap_period_ns
        if t_ns >= duration_ns:
            break
        t_next = min(next_frame, duration_ns)
        if next_damage < damage_ns.shape[0]:
            t_next = min(t_next, damage_ns[next_damage])
        if head < tail:
            t_next = min(t_next, ring_stamp[head % _RING] + latency_ns)
        if has_last_state:
            t_next = min(t_next, max(next_tick, last_state_ns + stale_ns_int + 1))
        if loop_on:
            t_next = min(t_next, next_ap)
        t_next = max(t_next, t_ns + 1)
        u = (applied_f, applied_tau[0], applied_tau[1], applied_tau[2], 0.0, 0.0, 0.0, 0.0,
             0.0, 0.0)
        y, w, _ = plant.hybrid_advance(c, gc, y, w, u, (t_next - t_ns) * 1e-9)
        if not (_finite(y, 17) and _finite(w, 8)):
            status = STATUS_NON_FINITE
            break
        t_ns = t_next
        if w[7] == plant.VEHICLE_CRASHED:
            status = STATUS_CRASHED
            break
        if abs(y[0] - start[0]) > stop_box_m or abs(y[1] - start[1]) > stop_box_m or \
                abs(y[2] - start[2]) > stop_box_m:
            status = STATUS_LEFT_BOX
            break
    return rows, status, frames_lost


@_njit
def _mix(thrust, torque, inv, nominal, actual, sq_min, sq_max):
    """Mixer.apply: (w1..w4 [rad/s], nominal f, tau (3), actual f, tau (3))."""
    w1, w2, w3, w4, _ = damage.mixer_speeds(inv, sq_min, sq_max, thrust, torque[0], torque[1],
                                            torque[2])
    s1, s2, s3, s4 = w1 * w1, w2 * w2, w3 * w3, w4 * w4
    f_nom, n1, n2, n3 = damage.mixer_wrench(nominal, s1, s2, s3, s4)
    f_act, a1, a2, a3 = damage.mixer_wrench(actual, s1, s2, s3, s4)
    return (w1, w2, w3, w4, f_nom, n1, n2, n3, f_act, a1, a2, a3)


@_njit
def _setpoint(r_d, thrust, tilt_max, kind, hover_n, hover_throttle, max_thrust):
    """The attitude target a command becomes: (R_sp, thrust [N], True).

    R_sp is R_d tilt-clamped, the thrust clamped to [0, f_max] and sent through the thrust
    model both ways.
    """
    f = min(max(thrust, 0.0), max_thrust)
    f = autopilot.thrust_newtons(kind, hover_n, hover_throttle, max_thrust,
                                 autopilot.thrust_normalise(kind, hover_n, hover_throttle,
                                                            max_thrust, f))
    return autopilot.limit_tilt(r_d, tilt_max), f, True


@_njit
def _record(out, rows, has_est, t_ns, y, goal, fhat, that, mix, failsafe):
    """The runner's record of a command sent at ``t_ns``; the rows recorded so far."""
    if not has_est or rows >= out.shape[0]:
        return rows
    rot = vec3.quat_to_rot((y[10], y[11], y[12], y[13]))
    df = mix[8] - mix[4]
    r = out[rows]
    r[0] = t_ns
    r[1], r[2], r[3] = y[0], y[1], y[2]
    r[4], r[5], r[6] = goal
    r[7], r[8] = y[6], y[7]
    r[9], r[10], r[11], r[12] = mix[0], mix[1], mix[2], mix[3]
    r[13], r[14], r[15] = fhat
    r[16], r[17], r[18] = df * rot[2], df * rot[5], df * rot[8]
    r[19], r[20], r[21] = that
    r[22], r[23], r[24] = mix[9] - mix[5], mix[10] - mix[6], mix[11] - mix[7]
    r[25] = 1.0 if failsafe else 0.0
    return rows + 1


numba_config.CACHE_DIR = _USER_CACHE_DIR
