"""The compiled flight: one campaign run of the offline closed loop, compiled by numba.

:func:`fly_compiled` is :func:`fts_aerial.sim.runner.run_closed_loop` without the log objects:
the same event loop on the same int-nanosecond grid (damage events, mocap frames on their grid,
delivery after the latency, the estimator, the supervisor on each delivered state, the
watchdog's failsafe on its half-period grid, the zero-order hold, RK4 plant steps), recording
only what the campaign's metrics read. Every equation it evaluates is a core function marked
``@jitable`` (:mod:`fts_aerial.core.jit`), compiled here rather than copied:

- plant (1)-(8), its slack cable and floor, in the world's effects (motors, drag, wind, ground
  effect, imbalance, battery): :func:`~fts_aerial.core.effects.world_advance`;
- mocap: :func:`~fts_aerial.core.world.mocap_pose` on the rows of
  :meth:`~fts_aerial.core.world.MocapSimulator.frame_draws`;
- the estimator, the supervisor with its failsafe, the controller with its FTDO, their memory
  and bookkeeping included, through the step functions the classes of the nodes and of
  fts-sim call: :func:`~fts_aerial.core.estimator.estimator_pose_step` (and the payload and
  gyro steps beside it), :func:`~fts_aerial.core.supervisor.supervisor_state_step` (which
  runs :func:`~fts_aerial.core.controllers.controller_step`: the FTDO (9)-(16) and the
  control (24)-(37)), :func:`~fts_aerial.core.supervisor.supervisor_tick_step` and the swing
  and IMU steps; their memories are the core's plain-data ``*Memory`` tuples;
- rotors (Remark 2): :func:`~fts_aerial.core.damage.mixer_speeds`,
  :func:`~fts_aerial.core.damage.mixer_wrench`;
- the attitude loop (``scenario.attitude_loop``): :func:`~fts_aerial.core.autopilot.limit_tilt`,
  :func:`~fts_aerial.core.autopilot.thrust_normalise`,
  :func:`~fts_aerial.core.autopilot.thrust_newtons`,
  :func:`~fts_aerial.core.autopilot.rate_loop_torque`.

What is written here is the runner's event loop around them (:mod:`fts_aerial.sim.runner`:
capture, delivery after the latency, the watchdog's grid, the send, the queue of the link's
command latency, the zero-order hold) with the campaign's settings: the goal is known from
t = 0, something applies the commands. ``test/test_campaign_kernel.py`` holds the two
together: the rows of both paths agree to 1e-6 m over runs with every controller, damage on one
to three rotors, noise, dropouts, occlusions and frame loss, and sample by sample in a world
with every effect.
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

from fts_aerial.core import (autopilot, controllers, damage, effects, estimator, ftdo, jit,
                             loop, plant, supervisor, vec3, world)
from fts_aerial.core.jit import JITABLE

__all__ = ['fly_compiled', 'air_filter', 'ROW_FIELDS', 'STATUS_OK', 'STATUS_LEFT_BOX',
           'STATUS_NON_FINITE', 'STATUS_CRASHED', 'cache_dir', 'kernel_sources',
           'compile_lock_path']

for _fn, _inline in JITABLE:
    register_jitable(inline='always' if _inline else 'never')(_fn)
del _fn, _inline

# the modules whose functions the kernel calls (imported for their @jitable marks)
_MODULES = (autopilot, controllers, damage, effects, estimator, ftdo, jit, loop, plant,
            supervisor, vec3, world)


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


@_njit
def air_filter(coef, x, normals, out):
    """:func:`~fts_aerial.core.effects.dryden_run` compiled (the batch's air samples)."""
    effects.dryden_run(coef, x, normals, out)


@_njit
def _finite(a, n):
    """Whether the first ``n`` entries of ``a`` are finite."""
    for i in range(n):
        if not math.isfinite(a[i]):
            return False
    return True


@_njit
def fly_compiled(c, gc, ec, air, imb, batt, y0, w0, e0, duration_ns, stop_box_m, cs, ss, goal,
                 est_f,
                 damage_ns, damage_rows, frame_ns, latency_ns, mocap_f, normals, uniforms,
                 dropouts_ns, occlusions_ns, imu_f, imu_rows, imu_ap_rows, ap_f, ap_v, link_f,
                 out):
    """Fly one run; returns (rows recorded into ``out``, status, frames lost).

    Arguments (all SI, frames as in the runner; packed by :mod:`fts_aerial.campaign.batch`):
    ``c`` :func:`~fts_aerial.core.plant.plant_constants`, ``gc`` its
    :func:`~fts_aerial.core.plant.ground_constants`, ``ec``, ``air``, ``imb``, ``batt`` the
    world's effects (:func:`~fts_aerial.core.effects.effects_pack`; the air's samples cover
    the run), ``y0``, ``w0`` and ``e0`` the initial hybrid state and effects' state
    (:func:`~fts_aerial.core.effects.world_advance`);
    ``cs`` the controller's :class:`~fts_aerial.core.controllers.GeometricSettings` (its
    ``settings``), the supervision's
    :class:`~fts_aerial.core.supervisor.SupervisorSettings` and the goal gamma_d [m] (a
    tuple); ``est_f`` the estimator's settings
    (:func:`~fts_aerial.core.estimator.estimator_settings`) and then the cable length l; the
    damage instants [ns] and the actual mixer rows after each; the mocap grid and latency
    [ns], ``mocap_f`` (dropout probability, orientation and position noise std), the frames'
    draws, the dropout and occlusion windows [ns]; ``imu_f`` (gyro noise on, its white and
    walk std per report, the turn-on bias (3), the autopilot's read's std) and its rows of
    draws, the reports' and the autopilot's (:class:`~fts_aerial.core.world.ImuSimulator`);
    ``ap_f`` (attitude loop on, its period
    [ns], tilt clamp [rad], thrust model kind, hover throttle, f_max [N], rate clamp,
    integral clamp) and ``ap_v`` (K_att, K_p, K_i, K_d) of the attitude loop; ``link_f``
    (command latency [ns], float32 setpoint on) of the scenario's ``link``; ``out``
    (rows, 26) receives :data:`ROW_FIELDS`.
    """
    # -- settings
    j = cs.inertia
    inv, nominal, sq_min, sq_max = cs.mixer_inv, cs.mixer_rows, cs.sq_min, cs.sq_max
    period_ns, stale_s = ss.period_ns, ss.stale_timeout_s
    est_s = (est_f[0], est_f[1], est_f[2], est_f[3], est_f[4], est_f[5], est_f[6], est_f[7],
             est_f[8], est_f[9], est_f[10])
    actual = nominal
    dropout_p, s_rot, s_pos = mocap_f[0], mocap_f[1], mocap_f[2]
    zero3 = (0.0, 0.0, 0.0)
    loop_on, ap_period_ns, tilt_max = ap_f[0] > 0.5, int(ap_f[1]), ap_f[2]
    thrust_kind, hover_throttle, max_thrust = int(ap_f[3]), ap_f[4], ap_f[5]
    ap_rate_max, ap_i_max = ap_f[6], ap_f[7]
    k_att = (ap_v[0, 0], ap_v[0, 1], ap_v[0, 2])
    ap_kp = (ap_v[1, 0], ap_v[1, 1], ap_v[1, 2])
    ap_ki = (ap_v[2, 0], ap_v[2, 1], ap_v[2, 2])
    ap_kd = (ap_v[3, 0], ap_v[3, 1], ap_v[3, 2])
    start = (y0[0], y0[1], y0[2])
    imu_on, gyro_bias = imu_f[0] > 0.5, (imu_f[3], imu_f[4], imu_f[5])
    ap_k = 0  # the autopilot's reads of the gyro so far
    cmd_lat_ns, f32 = int(link_f[0]), link_f[1] > 0.5
    # commands sent, not yet at the rotors (the runner's queue): due [ns], f, tau, R_d
    q_due = np.zeros(_RING, np.int64)
    q_cmd = np.zeros((_RING, 13))
    qh, qt = 0, 0

    # -- plant and world
    y, w, e = y0, w0, e0
    t_ns = 0
    applied_w = (0.0, 0.0, 0.0, 0.0)  # the rotor speeds the zero-order hold holds [rad/s]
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

    # -- estimator (core.estimator.Estimator's memory)
    em = estimator.estimator_memory(est_f[11])
    has_est = False

    # -- supervisor (core.supervisor.Supervisor) and the controller's memory
    sm = supervisor.supervisor_memory()
    cm = controllers.controller_memory()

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
            omega_report = (y[14], y[15], y[16])
            if imu_on:  # ImuSimulator.measure: the flight controller's gyro
                omega_report, gyro_bias = world.imu_gyro(
                    omega_report, gyro_bias, imu_rows[frame_k], imu_f[1], imu_f[2])
            # Supervisor.on_imu, Estimator.add_gyro
            sm = supervisor.supervisor_imu_step(sm, t_ns * 1e-9, omega_report,
                                                vec3.rot_to_quat(rot_true), True)
            em, _ = estimator.estimator_gyro_step(em, t_ns, omega_report)
            # MocapSimulator.capture
            lost = world.frame_lost(t_ns, dropouts_ns, uniforms[frame_k], dropout_p)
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
                ring_has_payload[slot] = not world.in_windows(t_ns, occlusions_ns)
                tail += 1
            frame_k += 1
            next_frame += frame_ns
        while head < tail and ring_stamp[head % _RING] + latency_ns <= t_ns:
            slot = head % _RING
            head += 1
            stamp = ring_stamp[slot]
            p = (ring_quad[slot, 0], ring_quad[slot, 1], ring_quad[slot, 2])
            q = (ring_quat[slot, 0], ring_quat[slot, 1], ring_quat[slot, 2], ring_quat[slot, 3])
            # Estimator.add_payload, Estimator.add_quad_pose
            if ring_has_payload[slot]:
                pp = (ring_payload[slot, 0], ring_payload[slot, 1], ring_payload[slot, 2])
                em, _ = estimator.estimator_payload_step(em, stamp, pp)
            em, done, est, swing_status, _ = estimator.estimator_pose_step(em, est_s, stamp, p, q)
            if done != estimator.ACCEPTED:
                continue
            has_est = True
            # the runner: Supervisor.on_swing, then Supervisor.on_state
            if swing_status != estimator.SWING_LOST:
                sm = supervisor.supervisor_swing_step(sm, stamp, est.swing, est.swing_rate)
            sm, cm, done, cmd = supervisor.supervisor_state_step(sm, ss, cm, cs, t_ns * 1e-9,
                                                                 stamp, est, goal, True, True,
                                                                 True)
            if done != supervisor.STATE_SENT:
                continue
            last_state_ns, has_last_state = t_ns, True
            # the runner's send: the rotors (or the autopilot's setpoint), and the record
            if cmd_lat_ns > 0:
                qt = _enqueue(q_due, q_cmd, qt, t_ns + cmd_lat_ns, cmd)
                mix = _sent_mix(cmd, loop_on, has_mix, last_mix, cs, actual)
            else:
                applied_w, sp_r, sp_f, has_sp, mix = _send(
                    cmd.thrust_n, cmd.torque_nm, cmd.rotation_desired, loop_on, applied_w, sp_r,
                    sp_f, has_sp, has_mix, last_mix, cs, actual, tilt_max, thrust_kind,
                    hover_throttle, max_thrust, f32)
            rows = _record(out, rows, has_est, t_ns, y, goal, cmd.force_disturbance_hat_n,
                           cmd.torque_disturbance_hat_nm, mix, False)
        if has_last_state and t_ns >= next_tick:
            if t_ns - last_state_ns > stale_s * _NS:
                sm, ticked, cmd = supervisor.supervisor_tick_step(sm, ss, cs, t_ns * 1e-9)
                if ticked == supervisor.TICK_FAILSAFE:
                    if cmd_lat_ns > 0:
                        qt = _enqueue(q_due, q_cmd, qt, t_ns + cmd_lat_ns, cmd)
                        mix = _sent_mix(cmd, loop_on, has_mix, last_mix, cs, actual)
                    else:
                        applied_w, sp_r, sp_f, has_sp, mix = _send(
                            cmd.thrust_n, cmd.torque_nm, cmd.rotation_desired, loop_on,
                            applied_w, sp_r, sp_f, has_sp, has_mix, last_mix, cs, actual,
                            tilt_max, thrust_kind, hover_throttle, max_thrust, f32)
                    rows = _record(out, rows, has_est, t_ns, y, goal,
                                   cmd.force_disturbance_hat_n, cmd.torque_disturbance_hat_nm,
                                   mix, True)
            next_tick = t_ns + half_period_ns
        while qh < qt and q_due[qh % _RING] <= t_ns:  # the queued commands reach the vehicle
            c_ = q_cmd[qh % _RING]
            qh += 1
            r_d = (c_[4], c_[5], c_[6], c_[7], c_[8], c_[9], c_[10], c_[11], c_[12])
            applied_w, sp_r, sp_f, has_sp, _ = _send(
                c_[0], (c_[1], c_[2], c_[3]), r_d, loop_on, applied_w, sp_r, sp_f, has_sp,
                has_mix, last_mix, cs, actual, tilt_max, thrust_kind, hover_throttle,
                max_thrust, f32)
        if loop_on and t_ns >= next_ap:  # one period of the autopilot, on the true attitude
            if has_sp:
                omega_ap = (y[14], y[15], y[16])
                if imu_on:  # ImuSimulator.autopilot_rate: its own read of the gyro
                    omega_ap = world.autopilot_gyro(omega_ap, gyro_bias, imu_ap_rows[ap_k],
                                                    imu_f[6])
                    ap_k += 1
                tau_ap, ap_int, ap_e_prev = autopilot.rate_loop_torque(
                    j, k_att, ap_kp, ap_ki, ap_kd, ap_rate_max, ap_i_max,
                    vec3.quat_to_rot((y[10], y[11], y[12], y[13])), omega_ap, sp_r,
                    zero3, ap_int, ap_e_prev, ap_has_prev, ap_period_ns * 1e-9)
                ap_has_prev = True
                last_mix, has_mix = _mix(sp_f, tau_ap, inv, nominal, actual, sq_min,
                                         sq_max), True
                applied_w = (last_mix[0], last_mix[1], last_mix[2], last_mix[3])
            next_ap += ap_period_ns
        if t_ns >= duration_ns:
            break
        t_next = loop.next_event_ns(
            t_ns, duration_ns, next_frame,
            damage_ns[next_damage] if next_damage < damage_ns.shape[0] else loop.NONE,
            ring_stamp[head % _RING] + latency_ns if head < tail else loop.NONE,
            q_due[qh % _RING] if qh < qt else loop.NONE, next_ap if loop_on else loop.NONE,
            next_tick, last_state_ns + stale_ns_int + 1 if has_last_state else loop.NONE)
        y, w, e, _, _ = effects.world_advance(c, gc, ec, air, imb, batt, y, w, e, applied_w,
                                              actual, t_ns * 1e-9, (t_next - t_ns) * 1e-9)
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
def _enqueue(q_due, q_cmd, qt, due_ns, cmd):
    """Queue ``cmd`` to reach the vehicle at ``due_ns``; the queue's new tail."""
    slot = qt % _RING
    q_due[slot] = due_ns
    q_cmd[slot, 0] = cmd.thrust_n
    for i in range(3):
        q_cmd[slot, 1 + i] = cmd.torque_nm[i]
    for i in range(9):
        q_cmd[slot, 4 + i] = cmd.rotation_desired[i]
    return qt + 1


@_njit
def _sent_mix(cmd, loop_on, has_mix, last_mix, cs, actual):
    """What the runner records for a queued command: its mix, or the autopilot's last."""
    if loop_on and has_mix:
        return last_mix
    return _mix(cmd.thrust_n, cmd.torque_nm, cs.mixer_inv, cs.mixer_rows, actual, cs.sq_min,
                cs.sq_max)


@_njit
def _send(thrust, torque, r_d, loop_on, applied_w, sp_r, sp_f, has_sp, has_mix, last_mix, cs,
          actual, tilt_max, thrust_kind, hover_throttle, max_thrust, f32):
    """The runner's apply of a command: (applied rotor speeds [rad/s], setpoint R, f, set, mix).

    Without the attitude loop the command's wrench goes to the rotors through the mixer;
    with it, the command becomes the autopilot's setpoint and the rotors keep what its last
    period made them do.
    """
    mix = _mix(thrust, torque, cs.mixer_inv, cs.mixer_rows, actual, cs.sq_min, cs.sq_max)
    if not loop_on:
        return (mix[0], mix[1], mix[2], mix[3]), sp_r, sp_f, has_sp, mix
    sp_r, sp_f, has_sp = _setpoint(r_d, thrust, tilt_max, thrust_kind, cs.hover_n,
                                   hover_throttle, max_thrust, f32)
    return applied_w, sp_r, sp_f, has_sp, last_mix if has_mix else mix


@_njit
def _setpoint(r_d, thrust, tilt_max, kind, hover_n, hover_throttle, max_thrust, f32):
    """The attitude target a command becomes: (R_sp, thrust [N], True).

    R_sp is R_d tilt-clamped, the thrust clamped to [0, f_max] and sent through the thrust
    model both ways (through MAVLink's float32 fields with ``f32``).
    """
    f = min(max(thrust, 0.0), max_thrust)
    u = autopilot.thrust_normalise(kind, hover_n, hover_throttle, max_thrust, f)
    r_sp = autopilot.limit_tilt(r_d, tilt_max)
    if f32:
        r_sp, u = autopilot.float32_setpoint(r_sp, u)
    return r_sp, autopilot.thrust_newtons(kind, hover_n, hover_throttle, max_thrust, u), True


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
