"""The offline closed loop, written once: fts-sim runs it interpreted, the campaign compiled.

:func:`fly_closed_loop` is the event loop of one simulated flight on one int-nanosecond grid
(:func:`~fts_aerial.core.loop.next_event_ns`). The world's side of each instant is the steps of
:mod:`fts_aerial.core.world_loop` (the damage events, the IMU's report, the mocap frame with
its noise, dropouts, occlusions and frame loss, its delivery after the latency, the link's
command latency and float32 fields, the autopilot's attitude and rate loops at their own
period, the zero-order hold of the rotor speeds and the world's advance: the plant (1)-(8) in
the world's effects), the same steps the live plant node flies. The controller's side runs
here between the world's two halves of an instant: the estimator, the supervisor on each
delivered state (take-over, decimation, resync; the controller with its FTDO (9)-(16) and the
control (24)-(37)), a sortie's flight phases and plan in front of it
(:mod:`fts_aerial.core.flight`: its setpoints through the one fence check, its thrust cut, its
blade damage as the world's rotors from then on; :class:`SortieLoop`), the watchdog's
failsafe on its half-period grid. Every state is plain data
advanced by the core's step functions, the same ones the classes of the nodes wrap; the
settings are named (:class:`~fts_aerial.core.world_loop.WorldSettings`,
:class:`ControlSettings`).

The loop is :func:`~fts_aerial.core.jit.jitable`: the campaign's kernel
(:mod:`fts_aerial.campaign.kernel`) compiles it with ``hooks=None`` (numba prunes every
``hooks`` branch) and records :data:`ROW_FIELDS` into ``out``; ``fts-sim``'s runner
(:mod:`fts_aerial.sim.runner`) calls it interpreted with a hooks object that keeps the full
log and writes the supervisor's, the plant's and a sortie's log lines; the hooks only log,
so both fly the same flight, a sortie's too. Both take their arguments from :func:`pack` (a
:class:`LoopArgs`), so a scenario file means the same flight in both, by construction.

The hooks object (see :class:`~fts_aerial.sim.runner.LogHooks`) has ``damage(t_ns, k)``,
``imu(t_ns, k, omega, specific_force)``, ``frame(stamp_ns, p, q, payload, has_payload)``,
``before_state(t_ns, stamp_ns, est)``, a sortie's ``flight_update(t_ns, code, was, now)``,
``sortie_action(t_ns, action, inside, code, was, now)`` and ``sortie_state(t_ns, now,
plan)``, ``state_event(t_ns, code, was_mode, resuming)``, ``tick_event(t_ns, code, was_mode,
stale_for_s)``, ``record(t_ns, y, w, cmd)`` (the fields of a log row that ``out`` does not
hold), ``world_events(t_ns, events)`` and ``progress(t_ns)``.
"""

from __future__ import annotations

import math
from typing import Any, Callable, NamedTuple

import numpy as np

from fts_aerial.core import (controllers, estimator, fence, flight, fusion, loop, plant,
                             supervisor, vec3, world_loop)
from fts_aerial.core.jit import jitable
from fts_aerial.core.timing import NS

__all__ = ['fly_closed_loop', 'pack', 'ROW_FIELDS', 'STATUS_OK', 'STATUS_LEFT_BOX',
           'STATUS_NON_FINITE', 'STATUS_CRASHED', 'record_row', 'EstimatorConfig',
           'ControlSettings', 'SortieLoop', 'LoopArgs']

#: the columns of the recorded rows (one per command sent)
ROW_FIELDS = ('t_ns', 'x', 'y', 'z', 'goal_x', 'goal_y', 'goal_z', 'theta_x', 'theta_y',
              'w1', 'w2', 'w3', 'w4', 'fhat_x', 'fhat_y', 'fhat_z', 'ftrue_x', 'ftrue_y',
              'ftrue_z', 'that_x', 'that_y', 'that_z', 'ttrue_x', 'ttrue_y', 'ttrue_z',
              'failsafe')

#: how a flight ended (the world's :attr:`~fts_aerial.core.world_loop.WorldMemory.status`)
STATUS_OK, STATUS_LEFT_BOX, STATUS_NON_FINITE, STATUS_CRASHED = (
    world_loop.STATUS_OK, world_loop.STATUS_LEFT_BOX, world_loop.STATUS_NON_FINITE,
    world_loop.STATUS_CRASHED)


class EstimatorConfig(NamedTuple):
    """Which estimator the loop flies and its settings.

    ``alpha_beta``: :func:`~fts_aerial.core.estimator.estimator_settings`; the cable length l
    [m]; ``fusing``: the fusing estimator (:mod:`fts_aerial.core.fusion`) instead, with the
    settings ``fusion`` (:func:`~fts_aerial.core.estimator.fusion_settings`, an array).
    """

    alpha_beta: Any
    cable_length_m: float
    fusing: bool
    fusion: Any


class SortieLoop(NamedTuple):
    """A sortie from the floor in the loop (a scenario's ``sortie``; docs/flight.md).

    ``on``: the scenario flies one (else the rest is unused). The phases'
    :class:`~fts_aerial.core.flight.FlightSettings` and the plan's
    :class:`~fts_aerial.core.flight.SortieSettings` (fts-sim's: damage, no disarm); the
    supervisor's geofence [m], which every setpoint meets; and the actual mixer rows of the
    plan's blade damage (``damage_rows``, ``count`` x ``count`` rows of 16, ``count`` the
    world's damage rows): row j * count + k is the rotors after the world's damage rows 0..j,
    the plan's damage, then rows j + 1..k (:func:`_sortie_damage_rows`), so that a damage
    event of the world after the plan's keeps it.
    """

    on: bool
    flight: Any
    plan: Any
    fence_min_m: Any
    fence_max_m: Any
    damage_rows: Any
    count: int


class ControlSettings(NamedTuple):
    """The controller's side of the loop.

    The control law's :class:`~fts_aerial.core.controllers.GeometricSettings`, the
    supervision's :class:`~fts_aerial.core.supervisor.SupervisorSettings`, the estimator, and
    the goal gamma_d [m] with whether the supervisor took it (``goal_set``; a sortie's goal is
    taken in its mission), and the :class:`SortieLoop`.
    """

    controller: Any
    supervisor: Any
    estimator: EstimatorConfig
    goal_m: Any
    goal_set: bool
    sortie: SortieLoop


class LoopArgs(NamedTuple):
    """What :func:`fly_closed_loop` takes (:func:`pack` builds it).

    The world, the control, the run's length [ns] and the rows' buffer ``out`` (rows,
    len(ROW_FIELDS)).
    """

    world: Any
    control: ControlSettings
    duration_ns: int
    out: Any


#: the longest the vehicle waits at rest for the controller's first command past the goal
#: wait [ns]: past it the flight starts without one
WAIT_LIMIT_NS = 10 * NS


@jitable
def _no_command() -> Any:
    z = (0.0, 0.0, 0.0)
    return controllers.ControlStep(0.0, z, vec3.IDENTITY, z, z, z, z, z)


@jitable
def _no_state() -> Any:
    z = (0.0, 0.0, 0.0)
    return plant.StateFloats(z, z, (0.0, 0.0), (0.0, 0.0), vec3.IDENTITY, z)


@jitable
def _imu_report(es, em, fm, sm, t_ns, omega, quat, acc):
    """The flight controller's report at ``t_ns`` to the supervisor and the estimator.

    Supervisor.on_imu and Estimator.add_gyro, or the fusing estimator's report: (estimator
    memory, supervisor memory, whether the fusing estimator has a state at it).
    """
    sm = supervisor.supervisor_imu_step(sm, t_ns * 1e-9, omega, quat, True)
    if es.fusing:
        return em, sm, fusion.fusion_imu_step(fm, es.fusion, t_ns, omega, acc,
                                              True) == fusion.OUTPUT
    em, _ = estimator.estimator_gyro_step(em, t_ns, omega)
    return em, sm, False


@jitable
def _frame_estimate(es, em, fm, stamp, p, q, pp, has_payload):
    """A delivered frame through the estimator: (memory, a state?, state, swing status, cable).

    Estimator.add_payload and Estimator.add_quad_pose, or the fusing estimator's frame (fused
    at its capture; a state here only without an IMU stream).
    """
    if es.fusing:
        if fusion.fusion_frame_step(fm, es.fusion, stamp, p, q, pp, has_payload) != \
                fusion.OUTPUT:
            return em, False, _no_state(), estimator.SWING_LOST, 0.0
        est, swing_status, _ = fusion.fusion_output(fm, es.fusion, stamp)
        return em, True, est, swing_status, fm.rows[fm.k[fusion.K_ROWS] - 1][fusion.X_CABLE]
    if has_payload:
        em, _ = estimator.estimator_payload_step(em, stamp, pp)
    em, done, est, swing_status, _ = estimator.estimator_pose_step(em, es.alpha_beta, stamp, p, q)
    return em, done == estimator.ACCEPTED, est, swing_status, em.cable_m


@jitable
def _imu_estimate(es, fm):
    """The fusing estimator's state at its newest report: (state, swing status, cable, stamp)."""
    stamp = int(fm.stamps_ns[fm.k[fusion.K_ROWS] - 1])
    est, swing_status, _ = fusion.fusion_output(fm, es.fusion, stamp)
    return est, swing_status, fm.rows[fm.k[fusion.K_ROWS] - 1][fusion.X_CABLE], stamp


@jitable
def _rows16(d: Any) -> Any:
    """16 mixer entries as a tuple."""
    return (d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7], d[8], d[9], d[10], d[11], d[12],
            d[13], d[14], d[15])


@jitable
def _sortie_state(ctl, fm, qm, sm, t_ns, stamp, est, swing_status, cable_m, goal, has_goal,
                  actual, applied, hooks):
    """A sortie's phases and plan in front of the supervisor, on a state at ``t_ns``.

    The phases' control period (:func:`~fts_aerial.core.flight.flight_supervise_step`: the
    swing to the supervisor, the setpoint inside the geofence as its goal), then the plan's
    action due (:func:`~fts_aerial.core.flight.sortie_next_step`), done as fts-bringup does
    it: the take-off, the goal (through the fence's check, as the supervisor's ``set_goal``),
    the blade damage (the actual mixer rows after the world's ``applied`` damage rows), the
    landing. Returns (flight memory, sortie memory, sm, goal, has goal, cut, actual rows).
    """
    so = ctl.sortie
    t_s = t_ns * 1e-9
    has_swing = swing_status != estimator.SWING_LOST
    was = fm
    fm, code, sm = flight.flight_supervise_step(
        fm, so.flight, sm, t_s, est.position, est.velocity, has_swing, stamp, est.swing,
        est.swing_rate, True, cable_m, True, so.fence_min_m, so.fence_max_m)
    if hooks is not None:
        hooks.flight_update(t_ns, code, was, fm)
    cut = flight.flight_cuts_thrust(fm)  # this period's, before the plan's command
    goal, has_goal = fm.command_m, True
    qm, action = flight.sortie_next_step(qm, so.plan, t_s, fm.phase)
    if action != flight.ACTION_NONE:
        was = fm
        ok, inside, code = True, fence.FENCE_INSIDE, flight.ACCEPTED
        if action == flight.ACTION_TAKEOFF:
            fm, code = flight.flight_takeoff_step(fm, so.flight, t_s, so.flight.takeoff_height_m)
            ok = code == flight.ACCEPTED
        elif action == flight.ACTION_GOAL:
            inside = fence.fence_check(ctl.goal_m, so.fence_min_m, so.fence_max_m)
            ok = inside == fence.FENCE_INSIDE
            if ok:
                goal = ctl.goal_m
                fm, code = flight.flight_goal_step(fm, goal)
                ok = code == flight.ACCEPTED
        elif action == flight.ACTION_DAMAGE:
            k = applied - 1
            actual = _rows16(so.damage_rows[k * so.count + k])
        elif action == flight.ACTION_LAND:
            fm, code = flight.flight_land_step(fm, so.flight, t_s)
            ok = code == flight.ACCEPTED
        qm = flight.sortie_result_step(qm, so.plan, t_s, action, ok)
        if hooks is not None:
            hooks.sortie_action(t_ns, action, inside, code, was, fm)
    if hooks is not None:
        hooks.sortie_state(t_ns, fm, qm)
    return fm, qm, sm, goal, has_goal, cut, actual


@jitable
def _state(ctl, sm, cm, fm, qm, t_ns, stamp, est, swing_status, cable_m, goal, has_goal, cut,
           actual, applied, hooks):
    """A state to the supervisor (a sortie's phases and plan in front of it).

    ``fm``, ``qm``: the sortie's flight and plan memories (:func:`_sortie_state`; unused
    without one); ``actual``: the rotors' actual mixer rows, after the world's ``applied``
    damage rows. Returns (sm, cm, fm, qm, what the supervisor did, command, goal, has goal,
    cut, actual mixer rows); the command, the flight phases' own when they cut the thrust
    (:func:`~fts_aerial.core.flight.flight_cut_command`), is meaningful for STATE_SENT only.
    """
    if hooks is not None:
        hooks.before_state(t_ns, stamp, est)
    if ctl.sortie.on:
        fm, qm, sm, goal, has_goal, cut, actual = _sortie_state(
            ctl, fm, qm, sm, t_ns, stamp, est, swing_status, cable_m, goal, has_goal, actual,
            applied, hooks)
    elif swing_status != estimator.SWING_LOST:
        sm = supervisor.supervisor_swing_step(sm, stamp, est.swing, est.swing_rate)
    was, resuming = sm.mode, sm.has_last_stamp
    sm, cm, done, cmd = supervisor.supervisor_state_step(
        sm, ctl.supervisor, cm, ctl.controller, t_ns * 1e-9, stamp, est, goal, has_goal, True,
        not cut)
    if done == supervisor.STATE_SENT and cut:
        cmd = flight.flight_cut_command(est.rotation, fm.command_m)
    if hooks is not None:
        hooks.state_event(t_ns, done, was, resuming)
    return sm, cm, fm, qm, done, cmd, goal, has_goal, cut, actual


@jitable
def _flying(ctl, qm) -> bool:
    """Whether the flight goes on: a sortie's ends once its plan is finished."""
    return not (ctl.sortie.on and qm.finished)


@jitable
def _wait_at_rest(ws, ctl, offset_ns, hooks):
    """Before its flight the vehicle rests where it starts, until the controller's first command.

    The mocap and the IMU report it as the world's instant 0 gives them (their first noise
    rows; the frame never lost), each on its grid, delivered after the mocap's latency; the
    estimator and the supervisor take them as in flight. Instants count from the first report
    and carry ``offset_ns`` in their stamps and times; a sortie's phases and plan start here
    (on the ground, idle). Returns (whether a command came, its instant [ns, without the
    offset], the estimator's, fusing estimator's, supervisor's and controller's memories, the
    sortie's flight and plan memories, the command, goal, has goal, cut, flying, actual mixer
    rows).
    """
    es = ctl.estimator
    em = estimator.estimator_memory(es.cable_length_m)
    fm = fusion.fusion_memory()
    sm = supervisor.supervisor_memory()
    cm = controllers.controller_memory()
    lm = flight.flight_memory(ctl.sortie.flight)
    qm = flight.sortie_memory(ctl.sortie.plan)
    goal, has_goal, cut, flying = ctl.goal_m, ctl.goal_set, False, True
    rest = world_loop.world_at_rest(ws)
    actual = rest.actual
    applied = 0  # the world's damage rows applied at rest: those of instant 0
    for t in ws.rotors.damage_ns:
        if t <= 0:
            applied += 1
    omega, quat, acc, p, q, pp, has_payload = rest.omega_rad_s, rest.imu_quat_wxyz, \
        rest.specific_force_m_s2, rest.quad_position_m, rest.quad_quat_wxyz, \
        rest.payload_position_m, rest.has_payload
    imu_ns, frame_ns, latency_ns = ws.imu.period_ns, ws.mocap.period_ns, ws.mocap.latency_ns
    limit_ns = int(ctl.supervisor.goal_wait_s * NS) + WAIT_LIMIT_NS
    next_imu, next_frame = 0, 0  # the next report, and the next frame to deliver, captured
    w = 0
    cmd = _no_command()
    while w <= limit_ns:
        imu_state = False
        if w >= next_imu:
            em, sm, imu_state = _imu_report(es, em, fm, sm, w + offset_ns, omega, quat, acc)
            next_imu += imu_ns
        while True:
            if next_frame + latency_ns <= w:
                stamp = next_frame + offset_ns
                next_frame += frame_ns
                em, has, est, swing_status, cable_m = _frame_estimate(es, em, fm, stamp, p, q,
                                                                      pp, has_payload)
                if not has:
                    continue
            elif imu_state:
                imu_state = False
                est, swing_status, cable_m, stamp = _imu_estimate(es, fm)
            else:
                break
            sm, cm, lm, qm, done, cmd, goal, has_goal, cut, actual = _state(
                ctl, sm, cm, lm, qm, w + offset_ns, stamp, est, swing_status, cable_m, goal,
                has_goal, cut, actual, applied, hooks)
            flying = _flying(ctl, qm)
            if done == supervisor.STATE_SENT:
                return True, w, em, fm, sm, cm, lm, qm, cmd, goal, has_goal, cut, flying, actual
        w = min(next_imu, next_frame + latency_ns)
    return False, limit_ns, em, fm, sm, cm, lm, qm, cmd, goal, has_goal, cut, flying, actual


@jitable
def fly_closed_loop(ws, ctl, duration_ns, out, hooks):
    """Fly one run; returns (rows recorded into ``out``, status, frames lost, touchdown).

    ``touchdown``: :func:`~fts_aerial.core.world_loop.world_touchdown` as the run ended (a
    crash's instant [ns] and the vehicle's velocity [m/s] as it met the floor; the instant
    ``NONE`` if it ended in the air). A crash (``STATUS_CRASHED``) ends the run at the instant
    the world finds it, at most one event after the touchdown.

    ``ws`` the world's :class:`~fts_aerial.core.world_loop.WorldSettings`, ``ctl`` the
    :class:`ControlSettings`, ``duration_ns`` the run's length; ``out`` (rows, 26) receives
    :data:`ROW_FIELDS`; ``hooks`` None, or the interpreted caller's hooks. :func:`pack` builds
    the arguments.

    First the vehicle waits at rest for the controller's first command, as the live plant
    does (:func:`_wait_at_rest`; its instants are placed before 0, so that the first command
    is sent at t = 0, where the world starts: its instant 0's report and frame are the ones
    seen at rest). Then the world's events come from the steps of
    :mod:`fts_aerial.core.world_loop` in their order; between its first half of an instant
    (damage, IMU, capture, deliveries) and its second (the queue, the autopilot) the
    controller's side runs here: the estimator on each IMU report and delivered frame, the
    supervisor with the control law on each state, the watchdog's failsafe on its half-period
    grid.
    """
    # -- the vehicle waits at rest: first where the first command comes, then for real with
    #    that instant at 0 (the estimator and supervisor see only time differences)
    (sent0, t_first, _, _, _, _, _, _, _, _, _, _, _, _) = _wait_at_rest(ws, ctl, 0, None)
    (sent0, _, em, fm, sm, cm, lm, qm, cmd0, goal, has_goal, cut, flying,
     actual0) = _wait_at_rest(ws, ctl, -t_first, hooks)
    cs, ss, es = ctl.controller, ctl.supervisor, ctl.estimator
    so = ctl.sortie
    sortie_k = -1  # the world's damage rows applied when the sortie's damage came (-1: not yet)
    period_ns, stale_s = ss.period_ns, ss.stale_timeout_s
    has_est = sent0

    # -- the world, from take-off
    buf = world_loop.world_buffers()
    wm = world_loop.world_memory(ws)

    # -- the watchdog
    last_state_ns, has_last_state = 0, False
    next_tick = 0
    half_period_ns = period_ns // 2
    stale_ns_int = int(stale_s * NS)
    rows = 0
    status = STATUS_OK

    while wm.t_ns <= duration_ns:
        t_ns = wm.t_ns
        seen = t_ns == 0  # instant 0's report and frame were seen at rest
        while True:
            wm, k = world_loop.world_damage_due(ws, wm)
            if k < 0:
                break
            if sortie_k >= 0:  # the world's damage after the sortie's keeps the sortie's
                row = so.damage_rows[sortie_k * so.count + k]
                wm = world_loop.world_set_rotors(wm, _rows16(row))
            if hooks is not None:
                hooks.damage(t_ns, k)
        if seen:
            wm = world_loop.world_set_rotors(wm, actual0)  # as a sortie's phases left them
        imu_state = False
        wm, imu_due, omega_report, acc = world_loop.world_imu_due(ws, wm)
        if imu_due and hooks is not None:
            hooks.imu(t_ns, wm.imu.k - 1, omega_report, acc)
        if imu_due and not seen:
            y = wm.y
            em, sm, imu_state = _imu_report(
                es, em, fm, sm, t_ns, omega_report,
                vec3.rot_to_quat(vec3.quat_to_rot((y[10], y[11], y[12], y[13]))), acc)
        wm = world_loop.world_capture_due(ws, wm, buf)
        # the frames delivered now, then (fusing) the state of this instant's IMU report
        while True:
            wm, delivered, stamp, p, q, pp, has_payload = world_loop.world_delivery(ws, wm, buf)
            if delivered:
                if hooks is not None:
                    hooks.frame(stamp, p, q, pp, has_payload)
                if seen:
                    continue  # frame 0, seen at rest
                em, has, est, swing_status, cable_m = _frame_estimate(es, em, fm, stamp, p, q,
                                                                      pp, has_payload)
                if not has:
                    continue
            elif imu_state:
                imu_state = False
                est, swing_status, cable_m, stamp = _imu_estimate(es, fm)
            else:
                break
            has_est = True
            damaged = qm.damaged
            sm, cm, lm, qm, done, cmd, goal, has_goal, cut, actual = _state(
                ctl, sm, cm, lm, qm, t_ns, stamp, est, swing_status, cable_m, goal, has_goal,
                cut, wm.rotors.actual, wm.rotors.next_damage, hooks)
            flying = _flying(ctl, qm)
            if qm.damaged and not damaged:  # the sortie's blade damage, from now on
                sortie_k = wm.rotors.next_damage - 1
            wm = world_loop.world_set_rotors(wm, actual)
            if done != supervisor.STATE_SENT:
                continue
            last_state_ns, has_last_state = t_ns, True
            # the send: the rotors (or the autopilot's setpoint), and the record
            wm, mix = world_loop.world_send(ws, wm, buf, cmd.thrust_n, cmd.torque_nm,
                                            cmd.rotation_desired)
            rows = record_row(out, rows, t_ns, wm.y, goal if has_goal else sm.hold_m,
                              cmd.force_disturbance_hat_n, cmd.torque_disturbance_hat_nm, mix,
                              False)
            if hooks is not None:
                hooks.record(t_ns, wm.y, wm.w, cmd)
        if seen and sent0:  # the first command, at take-off
            last_state_ns, has_last_state = 0, True
            wm, mix = world_loop.world_send(ws, wm, buf, cmd0.thrust_n, cmd0.torque_nm,
                                            cmd0.rotation_desired)
            rows = record_row(out, rows, 0, wm.y, goal if has_goal else sm.hold_m,
                              cmd0.force_disturbance_hat_n, cmd0.torque_disturbance_hat_nm, mix,
                              False)
            if hooks is not None:
                hooks.record(0, wm.y, wm.w, cmd0)
        # the stale-state watchdog (the controller node's Deadline): once the last state is
        # older than the timeout, then every half period until the next state
        if has_last_state and t_ns >= next_tick and t_ns - last_state_ns > stale_s * NS:
            if not cut:  # no failsafe thrust on cut
                was = sm.mode
                stale_for_s = t_ns * 1e-9 - sm.last_state_t_s
                sm, ticked, cmd = supervisor.supervisor_tick_step(sm, ss, cs, t_ns * 1e-9)
                if hooks is not None:
                    hooks.tick_event(t_ns, ticked, was, stale_for_s)
                if ticked == supervisor.TICK_FAILSAFE:
                    wm, mix = world_loop.world_send(ws, wm, buf, cmd.thrust_n, cmd.torque_nm,
                                                    cmd.rotation_desired)
                    if has_est:
                        rows = record_row(out, rows, t_ns, wm.y,
                                          goal if has_goal else sm.hold_m,
                                          cmd.force_disturbance_hat_n,
                                          cmd.torque_disturbance_hat_nm, mix, True)
                        if hooks is not None:
                            hooks.record(t_ns, wm.y, wm.w, cmd)
            next_tick = t_ns + half_period_ns
        wm = world_loop.world_queue_due(ws, wm, buf)  # the queued commands reach the vehicle
        a = wm.autopilot  # one period of the autopilot, on the true attitude
        wm = world_loop.world_autopilot_due(ws, wm, a.sp_rotation, a.sp_rates, a.sp_thrust_n,
                                            a.has_sp)
        if t_ns >= duration_ns or not flying:
            break
        t_next = loop.next_event_ns(
            t_ns, duration_ns, world_loop.world_next_ns(ws, wm, buf), next_tick,
            last_state_ns + stale_ns_int + 1 if has_last_state else loop.NONE)
        wm, events = world_loop.world_advance(ws, wm, t_next)
        if wm.status == STATUS_NON_FINITE:
            status = STATUS_NON_FINITE
            break
        if hooks is not None:
            if events != 0:
                hooks.world_events(wm.t_ns, events)
            hooks.progress(wm.t_ns)
        if wm.status != STATUS_OK:
            status = wm.status
            break
    return rows, status, wm.mocap.lost, world_loop.world_touchdown(wm)


@jitable
def record_row(out, rows, t_ns, y, goal, fhat, that, mix, failsafe):
    """The record of a command sent at ``t_ns`` into row ``rows`` of ``out``; rows recorded.

    The true disturbance is the actual minus the nominal rotor wrench of the mix (force in
    world, torque in body), :func:`~fts_aerial.core.world_loop.mix_disturbance`.
    """
    if rows >= out.shape[0]:
        return rows
    rot = vec3.quat_to_rot((y[10], y[11], y[12], y[13]))
    ftrue, ttrue = world_loop.mix_disturbance(mix, rot)
    r = out[rows]
    r[0] = t_ns
    r[1], r[2], r[3] = y[0], y[1], y[2]
    r[4], r[5], r[6] = goal[0], goal[1], goal[2]
    r[7], r[8] = y[6], y[7]
    r[9], r[10], r[11], r[12] = mix[0], mix[1], mix[2], mix[3]
    r[13], r[14], r[15] = fhat[0], fhat[1], fhat[2]
    r[16], r[17], r[18] = ftrue[0], ftrue[1], ftrue[2]
    r[19], r[20], r[21] = that[0], that[1], that[2]
    r[22], r[23], r[24] = ttrue[0], ttrue[1], ttrue[2]
    r[25] = 1.0 if failsafe else 0.0
    return rows + 1


def pack(scenario: Any, controller: str | Any, *, rows: int | None = None,
         air_filter: Callable[..., None] | None = None,
         noise_filter: Callable[..., None] | None = None, interpreted: bool = False
         ) -> LoopArgs:
    """The arguments of :func:`fly_closed_loop` (without ``hooks``) for ``scenario``.

    ``controller`` a name (``proposed``, ``pd_ftdo``, ``ec``) or a controller object;
    ``rows`` the capacity of ``out`` (None: two per control period of the run);
    ``air_filter`` the Dryden filter run (:func:`~fts_aerial.core.effects.dryden_run`, or the
    kernel's compiled one), ``noise_filter`` the motors' noise run
    (:func:`~fts_aerial.core.effects.gauss_markov_run`, or compiled); ``interpreted``: the
    random rows and settings as Python lists, so that the interpreted loop computes in Python
    floats, not numpy scalars.
    """
    from fts_aerial.core.controllers import GeometricController, make_controller
    from fts_aerial.core.estimator import estimator_settings, fusion_settings
    from fts_aerial.core.supervisor import supervisor_settings

    veh, gains = scenario.vehicle, scenario.gains
    ctrl = controller if isinstance(controller, GeometricController) else \
        make_controller(controller, veh, gains)
    sup, est = scenario.supervisor, scenario.estimator
    if sup is None:
        raise ValueError(f'scenario {scenario.name!r} has no supervision settings (load_scenario '
                         'reads them from its controller file)')
    rate_ns = int(round(NS / gains.rate_hz))
    ws, _ = world_loop.world_settings(veh, scenario.world, duration_s=scenario.duration_s,
                                      attitude_loop=scenario.attitude_loop, link=scenario.link,
                                      air_filter=air_filter, noise_filter=noise_filter,
                                      interpreted=interpreted)
    duration_ns = int(round(scenario.duration_s * NS))
    out = np.zeros((2 * duration_ns // rate_ns + 16 if rows is None else rows,
                    len(ROW_FIELDS)))
    goal = vec3.vec(scenario.goal_m)
    es = EstimatorConfig(tuple(float(v) for v in estimator_settings(est)),
                         float(est.cable_length_m), est.kind == 'fusing',
                         np.array(fusion_settings(est), dtype=float))
    control = ControlSettings(ctrl.settings, supervisor_settings(sup, rate_ns), es, goal,
                              scenario.sortie is None and _goal_inside(goal, sup),
                              _sortie_loop(scenario, interpreted))
    return LoopArgs(ws, control, duration_ns, out)


def _sortie_loop(scenario: Any, interpreted: bool) -> SortieLoop:
    """The :class:`SortieLoop` of ``scenario`` (unused settings without a sortie).

    The plan as fts-sim flies it (:class:`~fts_aerial.core.flight.SortieSequencer`'s
    defaults: the damage cut in flight, no disarm), the phases with l and the fence's top.
    """
    from fts_aerial.core.flight import (FlightParams, SortiePlan, flight_settings,
                                        sortie_settings)
    veh, sup = scenario.vehicle, scenario.supervisor
    on = scenario.sortie is not None and scenario.flight is not None
    plan = scenario.sortie if on else SortiePlan(mission_s=1.0)
    lo, hi = vec3.vec(sup.fence_min_m), vec3.vec(sup.fence_max_m)
    fs = flight_settings(scenario.flight if on else FlightParams(), veh.cable_length_m, hi[2])
    ss = sortie_settings(plan, True, False, 30.0, 90.0, 0.5, 1.0)
    rows = _sortie_damage_rows(scenario, plan) if on else np.zeros((1, 16))
    count = math.isqrt(rows.shape[0])
    return SortieLoop(on, fs, ss, lo, hi, rows.tolist() if interpreted else rows, count)


def _sortie_damage_rows(scenario: Any, plan: Any) -> np.ndarray:
    """The actual mixer rows of a sortie's blade damage among the world's damage rows.

    Row j * n + k (n the world's rows: the rotors at take-off, then one per damage event in
    time order): the rotors after the world's rows 0..j, the plan's ``rotor_damage``, then
    the world's rows j + 1..k; each rotor's cut the last one set, as the mixer takes it
    (:meth:`~fts_aerial.core.damage.Mixer.set_damage`).
    """
    events = sorted(scenario.damage, key=lambda ev: ev.time_s)
    n = len(events) + 1
    rows = np.zeros((n * n, 16))
    for j in range(n):
        mixer = scenario.world.mixer(scenario.vehicle)
        for ev in events[:j]:
            mixer.set_damage(ev.rotor, ev.fraction)
        for rotor, fraction in enumerate(plan.rotor_damage, start=1):
            if fraction > 0.0:
                mixer.set_damage(rotor, fraction)
        for k in range(j, n):
            if k > j:
                mixer.set_damage(events[k - 1].rotor, events[k - 1].fraction)
            rows[j * n + k] = mixer.actual_rows
    return rows


def _goal_inside(goal: vec3.Vec3, params: Any) -> bool:
    """Whether the supervisor takes ``goal`` (finite, inside the geofence)."""
    return all(math.isfinite(v) and lo <= v <= hi
               for v, lo, hi in zip(goal, params.fence_min_m, params.fence_max_m))
