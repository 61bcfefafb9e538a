"""The offline closed loop, written once: fts-sim runs it interpreted, the campaign compiled.

:func:`fly_closed_loop` is the event loop of one simulated flight on one int-nanosecond grid
(:func:`~fts_aerial.core.loop.next_event_ns`): the damage events, the IMU's report and the
mocap frame on the frame grid (noise, dropouts, occlusions, frame loss), their delivery after
the latency, the estimator, the supervisor on each delivered state (take-over, decimation,
resync; the controller with its FTDO (9)-(16) and the control (24)-(37)), the watchdog's
failsafe on its half-period grid, the link's command latency and float32 fields, the
autopilot's attitude and rate loops at their own period, the zero-order hold of the rotor
speeds and the world (:func:`~fts_aerial.core.effects.world_advance`: the plant (1)-(8) in the
world's effects). Every state is plain data advanced by the core's step functions, the same
ones the classes of the nodes wrap.

The loop is :func:`~fts_aerial.core.jit.jitable`: the campaign's kernel
(:mod:`fts_aerial.campaign.kernel`) compiles it with ``hooks=None`` (numba prunes every
``hooks`` branch) and records :data:`ROW_FIELDS` into ``out``; ``fts-sim``'s runner
(:mod:`fts_aerial.sim.runner`) calls it interpreted with a hooks object that keeps the full
log, writes the supervisor's log lines and flies a sortie's flight phases, which are Python
objects (:class:`~fts_aerial.core.flight.FlightPhases`). Both take their arguments from
:func:`pack`, so a scenario file means the same flight in both, by construction.

The hooks object (see :class:`~fts_aerial.sim.runner.LogHooks`) has ``damage(t_ns, k)``,
``imu(t_ns, k, omega, specific_force)``, ``frame(stamp_ns, p, q, payload, has_payload)``,
``before_state(t_ns, stamp_ns, sm, cable_m, est, swing_status, goal, has_goal, cut, flying,
actual)``, ``cut_command(est)``,
``state_event(t_ns, code, was_mode, resuming)``, ``tick_event(t_ns, code, was_mode,
stale_for_s)``, ``record(t_ns, y, w, cmd)`` (the fields of a log row that ``out`` does not
hold), ``world_events(t_ns, events)`` and ``progress(t_ns)``.
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from fts_aerial.core import (autopilot, controllers, damage, effects, estimator, fusion, loop,
                             plant, supervisor, vec3, world)
from fts_aerial.core.jit import jitable
from fts_aerial.core.timing import NS

__all__ = ['fly_closed_loop', 'pack', 'ROW_FIELDS', 'STATUS_OK', 'STATUS_LEFT_BOX',
           'STATUS_NON_FINITE', 'STATUS_CRASHED', 'record_row', 'OUT', 'ARG_C', 'ARG_DURATION',
           'ARG_GOAL_SET', 'ARG_IMU_ROWS']

#: the columns of the recorded rows (one per command sent)
ROW_FIELDS = ('t_ns', 'x', 'y', 'z', 'goal_x', 'goal_y', 'goal_z', 'theta_x', 'theta_y',
              'w1', 'w2', 'w3', 'w4', 'fhat_x', 'fhat_y', 'fhat_z', 'ftrue_x', 'ftrue_y',
              'ftrue_z', 'that_x', 'that_y', 'that_z', 'ttrue_x', 'ttrue_y', 'ttrue_z',
              'failsafe')

#: indices of :func:`pack`'s arguments: the constants, the run's duration [ns], whether the
#: goal is set, the IMU's draws, ``out`` (the last)
ARG_C, ARG_DURATION, ARG_GOAL_SET, ARG_IMU_ROWS, OUT = 0, 10, 15, 27, 32

#: how a flight ended
STATUS_OK, STATUS_LEFT_BOX, STATUS_NON_FINITE, STATUS_CRASHED = 0, 1, 2, 3

_RING = 64  # captured frames not yet delivered, and commands not yet at the rotors, at most


@jitable
def fly_closed_loop(c, gc, ec, air, noise, imb, batt, y0, w0, e0, duration_ns, stop_box_m, cs,
                    ss, goal0, goal_set, est_f, damage_ns, damage_rows, frame_ns, latency_ns,
                    mocap_f, normals, uniforms, dropouts_ns, occlusions_ns, imu_f, imu_rows,
                    imu_ap_rows, ap_f, ap_v, link_f, out, hooks):
    """Fly one run; returns (rows recorded into ``out``, status, frames lost).

    Arguments (all SI, frames as in the module docstring; :func:`pack` builds them):
    ``c`` :func:`~fts_aerial.core.plant.plant_constants`, ``gc`` its
    :func:`~fts_aerial.core.plant.ground_constants`, ``ec``, ``air``, ``noise``, ``imb``,
    ``batt`` the world's effects (:func:`~fts_aerial.core.effects.effects_pack`; the air's and
    the motors' noise samples cover the run), ``y0``, ``w0`` and ``e0`` the initial hybrid
    state and effects' state; ``cs`` the controller's
    :class:`~fts_aerial.core.controllers.GeometricSettings`, ``ss`` the supervision's
    :class:`~fts_aerial.core.supervisor.SupervisorSettings`, the goal gamma_d [m] and whether
    it is set; ``est_f`` the estimator's settings
    (:func:`~fts_aerial.core.estimator.estimator_settings`) and then the cable length l; the
    damage instants [ns] and the actual mixer rows after each; the mocap grid and latency
    [ns], ``mocap_f`` (dropout probability, orientation and position noise std), the frames'
    draws, the dropout and occlusion windows [ns]; ``imu_f`` (gyro noise on, its white and
    walk std per report, the turn-on bias (3), the autopilot's read's std, the reports' period
    [ns], the accelerometer's white std per report) and its rows of draws, the reports' and
    the autopilot's (:class:`~fts_aerial.core.world.ImuSimulator`);
    ``ap_f`` (attitude loop on, its period [ns], tilt clamp [rad], thrust model kind, hover
    throttle, f_max [N], rate clamp, integral clamp) and ``ap_v`` (K_att, K_p, K_i, K_d) of the
    attitude loop; ``link_f`` (command latency [ns], float32 setpoint on); ``out`` (rows, 26)
    receives :data:`ROW_FIELDS`; ``hooks`` None, or the interpreted caller's hooks.
    """
    # -- settings
    j = cs.inertia
    inv, nominal, sq_min, sq_max = cs.mixer_inv, cs.mixer_rows, cs.sq_min, cs.sq_max
    period_ns, stale_s = ss.period_ns, ss.stale_timeout_s
    est_s = (est_f[0], est_f[1], est_f[2], est_f[3], est_f[4], est_f[5], est_f[6], est_f[7],
             est_f[8], est_f[9], est_f[10])
    fusing = est_f[12] > 0.5
    fs = np.zeros(fusion.SETTINGS_N)
    for i in range(fusion.SETTINGS_N):
        fs[i] = est_f[13 + i]
    actual = nominal
    dropout_p, s_rot, s_pos = mocap_f[0], mocap_f[1], mocap_f[2]
    zero3 = (0.0, 0.0, 0.0)
    loop_on, ap_period_ns, tilt_max = ap_f[0] > 0.5, int(ap_f[1]), ap_f[2]
    thrust_kind, hover_throttle, max_thrust = int(ap_f[3]), ap_f[4], ap_f[5]
    ap_rate_max, ap_i_max = ap_f[6], ap_f[7]
    k_att = (ap_v[0][0], ap_v[0][1], ap_v[0][2])
    ap_kp = (ap_v[1][0], ap_v[1][1], ap_v[1][2])
    ap_ki = (ap_v[2][0], ap_v[2][1], ap_v[2][2])
    ap_kd = (ap_v[3][0], ap_v[3][1], ap_v[3][2])
    start = (y0[0], y0[1], y0[2])
    imu_on, gyro_bias = imu_f[0] > 0.5, (imu_f[3], imu_f[4], imu_f[5])
    imu_ns, accel_std = int(imu_f[7]), imu_f[8]
    ap_k = 0  # the autopilot's reads of the gyro so far
    cmd_lat_ns, f32 = int(link_f[0]), link_f[1] > 0.5
    goal, has_goal = goal0, goal_set
    # commands sent, not yet at the rotors: due [ns], f, tau, R_d
    q_due = np.zeros(_RING, np.int64)
    q_cmd = np.zeros((_RING, 13))
    qh, qt = 0, 0

    # -- plant and world
    y, w, e = y0, w0, e0
    u = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # the last input
    t_ns = 0
    applied_w = (0.0, 0.0, 0.0, 0.0)  # the rotor speeds the zero-order hold holds [rad/s]
    next_damage = 0
    n_damage = len(damage_ns)
    next_frame = 0
    frame_k = 0
    frames_lost = 0
    ring_stamp = np.zeros(_RING, np.int64)
    ring_quad = np.zeros((_RING, 3))
    ring_quat = np.zeros((_RING, 4))
    ring_payload = np.zeros((_RING, 3))
    ring_has_payload = np.zeros(_RING, np.bool_)
    head, tail = 0, 0

    # -- estimator (core.estimator.Estimator's memory, or core.fusion's)
    em = estimator.estimator_memory(est_f[11])
    fm = fusion.fusion_memory()
    has_est = False
    next_imu = 0
    imu_k = 0
    imu_prev_v, imu_prev_ns = (0.0, 0.0, 0.0), 0  # the vehicle's velocity at the last report
    imu_state = False  # the fusing estimator has a state for the IMU report of this instant

    # -- supervisor (core.supervisor.Supervisor) and the controller's memory
    sm = supervisor.supervisor_memory()
    cm = controllers.controller_memory()
    cut = False  # a sortie's phase cuts the thrust (on the floor): no control, no failsafe
    flying = True  # False once a sortie is over

    # -- the attitude loop: setpoint, autopilot memory, what its last period made the rotors do
    sp_r, sp_f, has_sp = vec3.IDENTITY, 0.0, False
    ap_int, ap_e_prev, ap_has_prev = zero3, zero3, False
    next_ap = 0
    last_mix = _mix(0.0, zero3, inv, nominal, actual, sq_min, sq_max)
    has_mix = False

    # -- the watchdog
    last_state_ns, has_last_state = 0, False
    next_tick = 0
    half_period_ns = period_ns // 2
    stale_ns_int = int(stale_s * NS)
    rows = 0
    status = STATUS_OK

    while t_ns <= duration_ns:
        while next_damage < n_damage and damage_ns[next_damage] <= t_ns:
            r = damage_rows[next_damage]
            actual = (r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8], r[9], r[10], r[11],
                      r[12], r[13], r[14], r[15])
            if hooks is not None:
                hooks.damage(t_ns, next_damage)
            next_damage += 1
        imu_state = False
        if t_ns >= next_imu:
            q_true = (y[10], y[11], y[12], y[13])
            omega_report = (y[14], y[15], y[16])
            if imu_on:  # ImuSimulator.measure: the flight controller's gyro
                omega_report, gyro_bias = world.imu_gyro(
                    omega_report, gyro_bias, imu_rows[imu_k], imu_f[1], imu_f[2])
            # the accelerometer: the mean specific force since the last report
            v_now = (y[3], y[4], y[5])
            if imu_k > 0 and t_ns > imu_prev_ns:
                acc = world.imu_specific_force(imu_prev_v, v_now, (t_ns - imu_prev_ns) * 1e-9,
                                               vec3.quat_to_rot(q_true), c[3])
            else:
                acc = effects.specific_force(c, y, w, u)
            if imu_on:
                r_ = imu_rows[imu_k]
                acc = (acc[0] + accel_std * r_[6], acc[1] + accel_std * r_[7],
                       acc[2] + accel_std * r_[8])
            imu_prev_v, imu_prev_ns = v_now, t_ns
            if hooks is not None:
                hooks.imu(t_ns, imu_k, omega_report, acc)
            # Supervisor.on_imu, Estimator.add_gyro (or the fusing estimator's report)
            sm = supervisor.supervisor_imu_step(sm, t_ns * 1e-9, omega_report,
                                                vec3.rot_to_quat(vec3.quat_to_rot(q_true)),
                                                True)
            if fusing:
                imu_state = fusion.fusion_imu_step(fm, fs, t_ns, omega_report, acc,
                                                   True) == fusion.OUTPUT
            else:
                em, _ = estimator.estimator_gyro_step(em, t_ns, omega_report)
            imu_k += 1
            next_imu += imu_ns
        if t_ns >= next_frame:
            rot_true = vec3.quat_to_rot((y[10], y[11], y[12], y[13]))
            # MocapSimulator.capture
            if world.frame_lost(t_ns, dropouts_ns, uniforms[frame_k], dropout_p):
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
        # the frames delivered now, then (fusing) the state of this instant's IMU report
        while True:
            if head < tail and ring_stamp[head % _RING] + latency_ns <= t_ns:
                slot = head % _RING
                head += 1
                stamp = int(ring_stamp[slot])
                p = (float(ring_quad[slot, 0]), float(ring_quad[slot, 1]),
                     float(ring_quad[slot, 2]))
                q = (float(ring_quat[slot, 0]), float(ring_quat[slot, 1]),
                     float(ring_quat[slot, 2]), float(ring_quat[slot, 3]))
                pp = (float(ring_payload[slot, 0]), float(ring_payload[slot, 1]),
                      float(ring_payload[slot, 2]))
                if hooks is not None:
                    hooks.frame(stamp, p, q, pp, ring_has_payload[slot])
                if fusing:  # fused at its capture; a state here only without an IMU stream
                    if fusion.fusion_frame_step(fm, fs, stamp, p, q, pp, ring_has_payload[slot]
                                                ) != fusion.OUTPUT:
                        continue
                    est, swing_status, _ = fusion.fusion_output(fm, fs, stamp)
                    cable_m = fm.rows[fm.k[fusion.K_ROWS] - 1][fusion.X_CABLE]
                else:
                    # Estimator.add_payload, Estimator.add_quad_pose
                    if ring_has_payload[slot]:
                        em, _ = estimator.estimator_payload_step(em, stamp, pp)
                    em, done, est, swing_status, _ = estimator.estimator_pose_step(
                        em, est_s, stamp, p, q)
                    if done != estimator.ACCEPTED:
                        continue
                    cable_m = em.cable_m
            elif imu_state:
                imu_state = False
                stamp = int(fm.stamps_ns[fm.k[fusion.K_ROWS] - 1])  # the report's instant
                est, swing_status, _ = fusion.fusion_output(fm, fs, stamp)
                cable_m = fm.rows[fm.k[fusion.K_ROWS] - 1][fusion.X_CABLE]
            else:
                break
            has_est = True
            swing_taken = False
            if hooks is not None:  # a sortie's flight phases in front of the supervisor
                sm, goal, has_goal, cut, flying, actual, swing_taken = hooks.before_state(
                    t_ns, stamp, sm, cable_m, est, swing_status, goal, has_goal, cut, flying,
                    actual)
            if not swing_taken and swing_status != estimator.SWING_LOST:
                sm = supervisor.supervisor_swing_step(sm, stamp, est.swing, est.swing_rate)
            was, resuming = sm.mode, sm.has_last_stamp
            sm, cm, done, cmd = supervisor.supervisor_state_step(
                sm, ss, cm, cs, t_ns * 1e-9, stamp, est, goal, has_goal, True, not cut)
            if hooks is not None:
                hooks.state_event(t_ns, done, was, resuming)
            if done != supervisor.STATE_SENT:
                continue
            if hooks is not None:
                if cut:
                    cmd = hooks.cut_command(est)
            last_state_ns, has_last_state = t_ns, True
            # the send: the rotors (or the autopilot's setpoint), and the record
            if cmd_lat_ns > 0:
                qt = _enqueue(q_due, q_cmd, qt, t_ns + cmd_lat_ns, cmd)
                mix = _sent_mix(cmd, loop_on, has_mix, last_mix, cs, actual)
            else:
                applied_w, sp_r, sp_f, has_sp, mix = _send(
                    cmd.thrust_n, cmd.torque_nm, cmd.rotation_desired, loop_on, applied_w, sp_r,
                    sp_f, has_sp, has_mix, last_mix, cs, actual, tilt_max, thrust_kind,
                    hover_throttle, max_thrust, f32)
            rows = record_row(out, rows, t_ns, y, goal if has_goal else sm.hold_m,
                              cmd.force_disturbance_hat_n, cmd.torque_disturbance_hat_nm, mix,
                              False)
            if hooks is not None:
                hooks.record(t_ns, y, w, cmd)
        if has_last_state and t_ns >= next_tick:
            if t_ns - last_state_ns > stale_s * NS and not cut:  # no failsafe thrust on cut
                was = sm.mode
                stale_for_s = t_ns * 1e-9 - sm.last_state_t_s
                sm, ticked, cmd = supervisor.supervisor_tick_step(sm, ss, cs, t_ns * 1e-9)
                if hooks is not None:
                    hooks.tick_event(t_ns, ticked, was, stale_for_s)
                if ticked == supervisor.TICK_FAILSAFE:
                    if cmd_lat_ns > 0:
                        qt = _enqueue(q_due, q_cmd, qt, t_ns + cmd_lat_ns, cmd)
                        mix = _sent_mix(cmd, loop_on, has_mix, last_mix, cs, actual)
                    else:
                        applied_w, sp_r, sp_f, has_sp, mix = _send(
                            cmd.thrust_n, cmd.torque_nm, cmd.rotation_desired, loop_on,
                            applied_w, sp_r, sp_f, has_sp, has_mix, last_mix, cs, actual,
                            tilt_max, thrust_kind, hover_throttle, max_thrust, f32)
                    if has_est:
                        rows = record_row(out, rows, t_ns, y,
                                          goal if has_goal else sm.hold_m,
                                          cmd.force_disturbance_hat_n,
                                          cmd.torque_disturbance_hat_nm, mix, True)
                        if hooks is not None:
                            hooks.record(t_ns, y, w, cmd)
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
        if t_ns >= duration_ns or not flying:
            break
        t_next = loop.next_event_ns(
            t_ns, duration_ns, min(next_frame, next_imu),
            damage_ns[next_damage] if next_damage < n_damage else loop.NONE,
            ring_stamp[head % _RING] + latency_ns if head < tail else loop.NONE,
            q_due[qh % _RING] if qh < qt else loop.NONE, next_ap if loop_on else loop.NONE,
            next_tick, last_state_ns + stale_ns_int + 1 if has_last_state else loop.NONE)
        t_next = int(t_next)
        y, w, e, events, u = effects.world_advance(c, gc, ec, air, noise, imb, batt, y, w, e,
                                                   applied_w, actual, t_ns * 1e-9,
                                                   (t_next - t_ns) * 1e-9)
        if not (_finite(y, 17) and _finite(w, 8)):
            status = STATUS_NON_FINITE
            break
        t_ns = t_next
        if hooks is not None:
            if events != 0:
                hooks.world_events(t_ns, events)
            hooks.progress(t_ns)
        if w[7] == plant.VEHICLE_CRASHED:
            status = STATUS_CRASHED
            break
        if abs(y[0] - start[0]) > stop_box_m or abs(y[1] - start[1]) > stop_box_m or \
                abs(y[2] - start[2]) > stop_box_m:
            status = STATUS_LEFT_BOX
            break
    return rows, status, frames_lost


@jitable
def _finite(a, n):
    """Whether the first ``n`` entries of ``a`` are finite."""
    for i in range(n):
        if not math.isfinite(a[i]):
            return False
    return True


@jitable
def _mix(thrust, torque, inv, nominal, actual, sq_min, sq_max):
    """Mixer.apply: (w1..w4 [rad/s], nominal f, tau (3), actual f, tau (3))."""
    w1, w2, w3, w4, _ = damage.mixer_speeds(inv, sq_min, sq_max, thrust, torque[0], torque[1],
                                            torque[2])
    s1, s2, s3, s4 = w1 * w1, w2 * w2, w3 * w3, w4 * w4
    f_nom, n1, n2, n3 = damage.mixer_wrench(nominal, s1, s2, s3, s4)
    f_act, a1, a2, a3 = damage.mixer_wrench(actual, s1, s2, s3, s4)
    return (w1, w2, w3, w4, f_nom, n1, n2, n3, f_act, a1, a2, a3)


@jitable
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


@jitable
def _sent_mix(cmd, loop_on, has_mix, last_mix, cs, actual):
    """What is recorded for a queued command: its mix, or the autopilot's last."""
    if loop_on and has_mix:
        return last_mix
    return _mix(cmd.thrust_n, cmd.torque_nm, cs.mixer_inv, cs.mixer_rows, actual, cs.sq_min,
                cs.sq_max)


@jitable
def _send(thrust, torque, r_d, loop_on, applied_w, sp_r, sp_f, has_sp, has_mix, last_mix, cs,
          actual, tilt_max, thrust_kind, hover_throttle, max_thrust, f32):
    """A command reaches the vehicle: (applied rotor speeds [rad/s], setpoint R, f, set, mix).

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


@jitable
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


@jitable
def record_row(out, rows, t_ns, y, goal, fhat, that, mix, failsafe):
    """The record of a command sent at ``t_ns`` into row ``rows`` of ``out``; rows recorded.

    The true disturbance is the actual minus the nominal rotor wrench of the mix (force in
    world, torque in body), as :func:`~fts_aerial.core.world.true_disturbance` gives it.
    """
    if rows >= out.shape[0]:
        return rows
    rot = vec3.quat_to_rot((y[10], y[11], y[12], y[13]))
    df = mix[8] - mix[4]
    r = out[rows]
    r[0] = t_ns
    r[1], r[2], r[3] = y[0], y[1], y[2]
    r[4], r[5], r[6] = goal[0], goal[1], goal[2]
    r[7], r[8] = y[6], y[7]
    r[9], r[10], r[11], r[12] = mix[0], mix[1], mix[2], mix[3]
    r[13], r[14], r[15] = fhat[0], fhat[1], fhat[2]
    r[16], r[17], r[18] = df * rot[2], df * rot[5], df * rot[8]
    r[19], r[20], r[21] = that[0], that[1], that[2]
    r[22], r[23], r[24] = mix[9] - mix[5], mix[10] - mix[6], mix[11] - mix[7]
    r[25] = 1.0 if failsafe else 0.0
    return rows + 1


def pack(scenario: Any, controller: str | Any, *, rows: int | None = None,
         air_filter: Callable[..., None] | None = None,
         noise_filter: Callable[..., None] | None = None, interpreted: bool = False) -> tuple:
    """The arguments of :func:`fly_closed_loop` (without ``hooks``) for ``scenario``.

    ``controller`` a name (``proposed``, ``pd_ftdo``, ``ec``) or a controller object;
    ``rows`` the capacity of ``out`` (None: two per control period of the run);
    ``air_filter`` the Dryden filter run (:func:`~fts_aerial.core.effects.dryden_run`, or the
    kernel's compiled one), ``noise_filter`` the motors' noise run
    (:func:`~fts_aerial.core.effects.gauss_markov_run`, or compiled); ``interpreted``: the
    random rows and settings as Python lists, so that the interpreted loop computes in Python
    floats, not numpy scalars.
    """
    from fts_aerial.core.autopilot import AutopilotGains
    from fts_aerial.core.controllers import GeometricController, make_controller
    from fts_aerial.core.damage import blade_damage_coefficients, mixer_matrix
    from fts_aerial.core.estimator import estimator_settings, fusion_settings
    from fts_aerial.core.plant import ground_constants, plant_constants
    from fts_aerial.core.supervisor import supervisor_settings
    from fts_aerial.core.world import ImuSimulator, MocapSimulator

    veh, gains = scenario.vehicle, scenario.gains
    ctrl = controller if isinstance(controller, GeometricController) else \
        make_controller(controller, veh, gains)
    sup, est, mc = scenario.supervisor, scenario.estimator, scenario.mocap
    if sup is None:
        raise ValueError(f'scenario {scenario.name!r} has no supervision settings (load_scenario '
                         'reads them from its controller file)')
    rate_ns = int(round(NS / gains.rate_hz))
    truth = scenario.plant_vehicle
    dyn = scenario.world.dynamics(veh)
    y0, w0 = dyn.plant.hybrid_state
    fx = dyn.pack
    est_f = np.array([*estimator_settings(est), est.cable_length_m,
                      1.0 if est.kind == 'fusing' else 0.0,
                      *fusion_settings(est)])
    # the actual mixer rows after each damage event, as Mixer.set_damage builds them; first,
    # at t = 0, the rotors as they are (a vehicle spread's)
    events = sorted(scenario.damage, key=lambda ev: ev.time_s)
    zeta_f, zeta_tau = np.ones(4), np.ones(4)
    damage_ns = np.array([0] + [ev.time_ns for ev in events], dtype=np.int64)
    damage_rows = np.zeros((len(events) + 1, 16))
    damage_rows[0] = np.array(scenario.world.mixer(veh).actual_rows)
    for i, ev in enumerate(events):
        zeta_f[ev.rotor - 1], zeta_tau[ev.rotor - 1] = blade_damage_coefficients(ev.fraction)
        damage_rows[i + 1] = mixer_matrix(truth, zeta_f, zeta_tau, scenario.com_offset_m).ravel()
    duration_ns = int(round(scenario.duration_s * NS))
    frames = duration_ns // mc.period_ns + 2
    sim = MocapSimulator(mc)
    normals, uniforms = sim.frame_draws(frames)
    mocap_f = np.array([mc.dropout_probability, mc.orientation_noise_std_rad,
                        mc.position_noise_std_m])
    imu_hz = scenario.imu_rate_hz or mc.rate_hz
    imu_ns = int(round(NS / imu_hz))
    imu = ImuSimulator(scenario.imu, mc.seed, imu_hz)
    ap_loop = scenario.attitude_loop
    ap_std = 0.0 if scenario.imu is None or ap_loop is None else \
        scenario.imu.gyro_noise_density / math.sqrt(ap_loop.period_ns * 1e-9)
    imu_f = np.array([0.0 if scenario.imu is None else 1.0, imu.white_std, imu.walk_std,
                      *imu.bias, ap_std, imu_ns, imu.accel_std])
    imu_rows = imu.draws(duration_ns // imu_ns + 2) if scenario.imu is not None \
        else np.zeros((1, 9))
    imu_ap_rows = imu.autopilot_draws(duration_ns // ap_loop.period_ns + 2) \
        if scenario.imu is not None and ap_loop is not None else np.zeros((1, 3))
    ap = AutopilotGains()
    ap_f = np.zeros(8) if ap_loop is None else np.array([
        1.0, ap_loop.period_ns, ap_loop.tilt_max_rad, ap_loop.thrust_model,
        ap_loop.hover_throttle, veh.max_thrust_n, ap.rate_max_rad_s, ap.integral_max])
    ap_v = np.array([ap.k_att, ap.k_rate_p, ap.k_rate_i, ap.k_rate_d], dtype=float)
    out = np.zeros((2 * duration_ns // rate_ns + 16 if rows is None else rows,
                    len(ROW_FIELDS)))
    box = float('inf') if scenario.stop_box_m is None else float(scenario.stop_box_m)
    air = fx.air.cover(duration_ns / NS + 1.0, air_filter or effects.dryden_run) \
        if fx.air.wind is not None else np.zeros((2, 3))
    noise = fx.noise.cover(duration_ns / NS + 1.0, noise_filter or effects.gauss_markov_run) \
        if fx.noise.motors is not None else np.zeros((2, 4))
    link_f = np.array([scenario.link.command_latency_ns, 1.0 if scenario.link.float32 else 0.0])
    goal = vec3.vec(scenario.goal_m)
    goal_set = _goal_inside(goal, sup)
    draws = [est_f, damage_ns, damage_rows, mocap_f, normals, uniforms, sim.dropouts_ns,
             sim.occlusions_ns, imu_f, imu_rows, imu_ap_rows, ap_f, ap_v, link_f]
    if interpreted:
        draws = [a.tolist() for a in draws]
    (est_f, damage_ns, damage_rows, mocap_f, normals, uniforms, dropouts, occlusions, imu_f,
     imu_rows, imu_ap_rows, ap_f, ap_v, link_f) = draws
    return (plant_constants(truth), ground_constants(scenario.ground), fx.ec, air, noise,
            fx.imbalance, fx.battery, y0, w0, dyn.e, duration_ns, box, ctrl.settings,
            supervisor_settings(sup, rate_ns), goal, goal_set, est_f, damage_ns, damage_rows,
            mc.period_ns, mc.latency_ns, mocap_f, normals, uniforms, dropouts, occlusions,
            imu_f, imu_rows, imu_ap_rows, ap_f, ap_v, link_f, out)


def _goal_inside(goal: vec3.Vec3, params: Any) -> bool:
    """Whether the supervisor takes ``goal`` (finite, inside the geofence)."""
    return all(math.isfinite(v) and lo <= v <= hi
               for v, lo, hi in zip(goal, params.fence_min_m, params.fence_max_m))
