"""The simulated vehicle's side of the closed loop: plain data, and one step per event.

What the world does at an instant, and between two instants, written once for every engine
that flies a simulated vehicle: the offline closed loop (:func:`~fts_aerial.core.closed_loop.
fly_closed_loop`, interpreted by ``fts-sim``, compiled by the campaign kernel) and the live
plant node (through :class:`WorldRun`), in wall-clock time or in lockstep with the graph.
The controller's side (estimator, supervisor, the control law) stays with its caller: the loop
computes it in the same process, the live graph in its own nodes.

At an instant ``t`` (int ns from take-off), in this order, each step a ``@jitable`` function of
the :class:`WorldSettings` (constants of the run) and the :class:`WorldMemory` (plain data,
returned anew) and, for the frames captured but not delivered and the commands not yet at the
rotors, the arrays of :class:`WorldBuffers` (changed in place):

1. :func:`world_damage_due`: the damage events due (the actual mixer rows of Remark 2);
2. :func:`world_imu_due`: the flight controller's report, on its own grid: the gyro with its
   noise and bias walk, the accelerometer's mean specific force over the report's period;
3. :func:`world_capture_due`: the mocap frame on its grid (noise, dropouts, frame loss, the
   payload's occlusions), into the ring;
4. :func:`world_delivery`: each frame whose latency has passed, one at a time;
5. the caller's commands at ``t``: :func:`world_send` (the link's latency queues them; without
   the attitude loop the wrench goes through the nominal mixer to the rotors, with it the
   command becomes the autopilot's setpoint, tilt-clamped and through the thrust model);
6. :func:`world_queue_due`: the queued commands that reach the vehicle now;
7. :func:`world_autopilot_due`: one period of the autopilot's attitude and rate loops, from its
   own read of the gyro, to the rotors;

then :func:`world_next_ns` says when the world's next event is, and :func:`world_advance`
flies the plant (1)-(8) in the world's effects (:func:`~fts_aerial.core.effects.world_advance`)
to the caller's next instant with the rotor speeds held, and says how the flight stands: on,
non-finite, out of the stop box, or crashed on the floor. :func:`world_touchdown` says when and
how fast the vehicle met the floor (a crash's impact).

Units: SI; positions world ENU [m]; quaternions (w, x, y, z) body FLU -> world; rotation
matrices as 9-tuples row by row; times int ns from take-off.
"""

from __future__ import annotations

import math
from typing import Any, Callable, NamedTuple

import numpy as np

from fts_aerial.core import autopilot, damage, effects, plant, vec3, world
from fts_aerial.core.jit import jitable
from fts_aerial.core.timing import NS
from fts_aerial.core.vec3 import Mat3, Vec3

__all__ = ['RotorSettings', 'MocapSettings', 'ImuSettings', 'AutopilotSettings', 'LinkSettings',
           'WorldSettings', 'RotorMemory', 'MocapMemory', 'ImuMemory', 'AutopilotMemory',
           'WorldMemory', 'WorldBuffers', 'world_buffers', 'world_memory', 'world_damage_due',
           'world_set_rotors', 'world_imu_due', 'world_capture_due', 'world_delivery',
           'world_send', 'world_queue_due', 'world_autopilot_due', 'world_next_ns',
           'world_advance', 'mix_disturbance', 'world_settings', 'WorldRun', 'ImuReport',
           'RestOutputs', 'world_at_rest', 'world_touchdown',
           'FrameOut', 'STATUS_OK', 'STATUS_LEFT_BOX', 'STATUS_NON_FINITE', 'STATUS_CRASHED',
           'RING', 'NONE']

#: how a flight stands (:attr:`WorldMemory.status`)
STATUS_OK, STATUS_LEFT_BOX, STATUS_NON_FINITE, STATUS_CRASHED = 0, 1, 2, 3

#: captured frames not yet delivered, and commands not yet at the rotors, at most
RING = 64
#: an instant that is not pending
NONE = -1


class RotorSettings(NamedTuple):
    """How the vehicle makes rotor speeds of a wrench, and the damage the run brings.

    ``inv`` and ``rows``: the nominal mixer of Remark 2 (its inverse and its matrix, 16 entries
    row by row; the flight controller mixes nominally); ``sq_min``, ``sq_max`` the bounds of the
    squared speeds [(rad/s)^2]; ``damage_ns`` the instants [ns from take-off] from which the
    rows of ``damage_rows`` (k, 16) are the rotors' actual mixer (row 0, at 0: the rotors as
    they are at take-off).
    """

    inv: Any
    rows: Any
    sq_min: float
    sq_max: float
    damage_ns: Any
    damage_rows: Any


class MocapSettings(NamedTuple):
    """The motion capture (:class:`~fts_aerial.core.world.MocapModel`) as the steps read it.

    Frame period and latency [ns]; the chance of losing a frame; the orientation noise
    (rotation vector std, rad) and position noise std [m]; each frame's nine normals and one
    uniform (``normals`` (k, 9), ``uniforms`` (k,)); the loss and the payload's occlusion
    windows (k, 2) [ns from take-off].
    """

    period_ns: int
    latency_ns: int
    dropout_probability: float
    orientation_std_rad: float
    position_std_m: float
    normals: Any
    uniforms: Any
    dropouts_ns: Any
    occlusions_ns: Any


class ImuSettings(NamedTuple):
    """The flight controller's IMU (:class:`~fts_aerial.core.world.ImuSimulator`).

    ``on``: a noise model (else exact reports); the reports' period [ns]; the gyro's white
    noise and bias-walk std per report [rad/s], the accelerometer's white std per report
    [m/s^2], the autopilot's own read's std per period [rad/s]; the turn-on bias [rad/s]; the
    reports' draws (k, 9) and the autopilot's (k, 3).
    """

    on: bool
    period_ns: int
    gyro_white_std: float
    gyro_walk_std: float
    accel_std: float
    autopilot_gyro_std: float
    bias: Vec3
    rows: Any
    autopilot_rows: Any


class AutopilotSettings(NamedTuple):
    """The flight controller's attitude and rate loops (:mod:`fts_aerial.core.autopilot`).

    ``on``: the commands go through them (PX4 in the chain); their period [ns]; the setpoint's
    tilt clamp [rad], the thrust model (``autopilot.THRUST_*``) with its hover throttle, the
    vehicle's hover and full thrust [N]; J [kg m^2] (9-tuple); the gains per body axis
    (attitude P [1/s], rate P [1/s], I [1/s^2], D [-]), the rate clamp [rad/s] and the
    integral's clamp.
    """

    on: bool
    period_ns: int
    tilt_max_rad: float
    thrust_model: int
    hover_throttle: float
    hover_thrust_n: float
    max_thrust_n: float
    inertia: Mat3
    k_att: Vec3
    k_rate_p: Vec3
    k_rate_i: Vec3
    k_rate_d: Vec3
    rate_max_rad_s: float
    integral_max: float


class LinkSettings(NamedTuple):
    """The command link: latency to the vehicle [ns]; MAVLink's float32 setpoint fields."""

    command_latency_ns: int
    float32: bool


class WorldSettings(NamedTuple):
    """Everything constant in one simulated vehicle's run.

    ``plant`` and ``ground``: :func:`~fts_aerial.core.plant.plant_constants` and
    :func:`~fts_aerial.core.plant.ground_constants`; ``effects``, ``air``, ``motor_noise``,
    ``imbalance``, ``battery``: the world's effects (:func:`~fts_aerial.core.effects.
    effects_pack`; the air's and the motors' samples cover the run); ``y0``, ``w0``, ``e0``
    the hybrid state and the effects' state at take-off; the rotors, mocap, IMU, autopilot and
    link; the start [m] and the stop box's half width [m] (inf: none).
    """

    plant: Any
    ground: Any
    effects: Any
    air: Any
    motor_noise: Any
    imbalance: Any
    battery: Any
    y0: Any
    w0: Any
    e0: Any
    rotors: RotorSettings
    mocap: MocapSettings
    imu: ImuSettings
    autopilot: AutopilotSettings
    link: LinkSettings
    start_m: Vec3
    stop_box_m: float


class RotorMemory(NamedTuple):
    """The rotors: the actual mixer rows (16), the next damage event, the speeds held.

    ``speeds`` [rad/s] are what the zero-order hold holds until the next command or autopilot
    period; ``mix`` the mix that set them (:func:`_mix`: speeds, nominal and actual wrench).
    """

    actual: Any
    next_damage: int
    speeds: tuple[float, float, float, float]
    mix: Any


class MocapMemory(NamedTuple):
    """The mocap: next frame [ns], frames captured so far, lost so far, the ring's head, tail."""

    next_ns: int
    k: int
    lost: int
    head: int
    tail: int


class ImuMemory(NamedTuple):
    """The IMU: its next report, the reports so far, the last report, the gyro's bias.

    Next report [ns], reports so far, the velocity [m/s] and instant [ns] of the last report
    (the accelerometer's mean), the gyro's bias now [rad/s].
    """

    next_ns: int
    k: int
    prev_velocity: Vec3
    prev_ns: int
    bias: Vec3


class AutopilotMemory(NamedTuple):
    """The autopilot: its next period, its setpoint, its loops' memory, its last mix.

    Its next period [ns], its gyro reads so far, the setpoint (R_sp, its feed-forward rates
    [rad/s], thrust [N], whether one came), the rate loop's integral and last error, and the
    mix its last period made (``has_mix``).
    """

    next_ns: int
    k: int
    sp_rotation: Mat3
    sp_rates: Vec3
    sp_thrust_n: float
    has_sp: bool
    integral: Vec3
    e_prev: Vec3
    has_prev: bool
    last_mix: Any
    has_mix: bool


class WorldMemory(NamedTuple):
    """The simulated world at ``t_ns`` [ns from take-off].

    ``y``, ``w`` the hybrid plant's state (:func:`~fts_aerial.core.plant.hybrid_advance`),
    ``e`` the effects' state, ``u`` the plant's input of the last substep (for the
    accelerometer); the rotors, mocap, IMU and autopilot; the command queue's head and tail;
    how the flight stands (``STATUS_*``).
    """

    t_ns: int
    y: Any
    w: Any
    e: Any
    u: Any
    rotors: RotorMemory
    mocap: MocapMemory
    imu: ImuMemory
    autopilot: AutopilotMemory
    queue_head: int
    queue_tail: int
    status: int


class WorldBuffers(NamedTuple):
    """The world's arrays, changed in place: frames not yet delivered, commands not yet sent.

    The frames captured and not yet delivered (stamp [ns], quad position [m], quaternion,
    payload position [m], whether the payload is in the frame) and the commands not yet at the
    rotors (due [ns]; f, tau (3), R_d (9)).
    """

    ring_stamp: Any
    ring_quad: Any
    ring_quat: Any
    ring_payload: Any
    ring_has_payload: Any
    queue_due: Any
    queue_cmd: Any


@jitable
def world_buffers() -> WorldBuffers:
    """Empty buffers."""
    return WorldBuffers(np.zeros(RING, np.int64), np.zeros((RING, 3)), np.zeros((RING, 4)),
                        np.zeros((RING, 3)), np.zeros(RING, np.bool_), np.zeros(RING, np.int64),
                        np.zeros((RING, 13)))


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
def world_memory(ws: WorldSettings) -> WorldMemory:
    """The world at take-off: the initial state, nothing sent, every stream at its start."""
    zero3 = (0.0, 0.0, 0.0)
    r = ws.rotors
    nominal = (r.rows[0], r.rows[1], r.rows[2], r.rows[3], r.rows[4], r.rows[5], r.rows[6],
               r.rows[7], r.rows[8], r.rows[9], r.rows[10], r.rows[11], r.rows[12], r.rows[13],
               r.rows[14], r.rows[15])
    mix0 = _mix(0.0, zero3, r.inv, nominal, nominal, r.sq_min, r.sq_max)
    u0 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    return WorldMemory(
        0, ws.y0, ws.w0, ws.e0, u0,
        RotorMemory(nominal, 0, (0.0, 0.0, 0.0, 0.0), mix0),
        MocapMemory(0, 0, 0, 0, 0),
        ImuMemory(0, 0, zero3, 0, ws.imu.bias),
        AutopilotMemory(0, 0, vec3.IDENTITY, zero3, 0.0, False, zero3, zero3, False, mix0,
                        False),
        0, 0, STATUS_OK)


@jitable
def _with_rotors(wm: WorldMemory, rotors: RotorMemory) -> WorldMemory:
    return WorldMemory(wm.t_ns, wm.y, wm.w, wm.e, wm.u, rotors, wm.mocap, wm.imu, wm.autopilot,
                       wm.queue_head, wm.queue_tail, wm.status)


@jitable
def world_damage_due(ws: WorldSettings, wm: WorldMemory) -> tuple[WorldMemory, int]:
    """The next damage event due at ``wm.t_ns``: (memory, its index), or (memory, -1).

    Call it until it gives -1; index 0 is the rotors as they are at take-off.
    """
    r = wm.rotors
    k = r.next_damage
    if k >= len(ws.rotors.damage_ns) or ws.rotors.damage_ns[k] > wm.t_ns:
        return wm, -1
    d = ws.rotors.damage_rows[k]
    actual = (d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7], d[8], d[9], d[10], d[11], d[12],
              d[13], d[14], d[15])
    return _with_rotors(wm, RotorMemory(actual, k + 1, r.speeds, r.mix)), k


@jitable
def world_set_rotors(wm: WorldMemory, actual: Any) -> WorldMemory:
    """The rotors' actual mixer rows (16) from now on: a damage set in flight."""
    r = wm.rotors
    rows = (actual[0], actual[1], actual[2], actual[3], actual[4], actual[5], actual[6],
            actual[7], actual[8], actual[9], actual[10], actual[11], actual[12], actual[13],
            actual[14], actual[15])
    return _with_rotors(wm, RotorMemory(rows, r.next_damage, r.speeds, r.mix))


@jitable
def world_imu_due(ws: WorldSettings, wm: WorldMemory
                  ) -> tuple[WorldMemory, bool, Vec3, Vec3]:
    """The flight controller's report due at ``wm.t_ns``: (memory, due, body rate, force).

    The gyro (:func:`~fts_aerial.core.world.imu_gyro`: the true body rate, the bias, white
    noise; the bias walks) and the accelerometer's specific force [m/s^2] body FLU: its mean
    over the period since the last report (:func:`~fts_aerial.core.world.imu_specific_force`),
    at the first report the vehicle's at rest, R^T g e3 (a flight starts at rest), with white
    noise. Not affected by mocap losses.
    """
    m, s = wm.imu, ws.imu
    if wm.t_ns < m.next_ns:
        return wm, False, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    y = wm.y
    omega = (y[14], y[15], y[16])
    bias = m.bias
    if s.on:  # ImuSimulator.measure: the flight controller's gyro
        omega, bias = world.imu_gyro(omega, bias, s.rows[m.k], s.gyro_white_std,
                                     s.gyro_walk_std)
    v_now = (y[3], y[4], y[5])
    rot = vec3.quat_to_rot((y[10], y[11], y[12], y[13]))
    if m.k > 0 and wm.t_ns > m.prev_ns:
        acc = world.imu_specific_force(m.prev_velocity, v_now, (wm.t_ns - m.prev_ns) * 1e-9,
                                       rot, ws.plant[3])
    elif m.k == 0:  # the first: the vehicle as it starts, at rest (hovering, or on the floor)
        acc = world.imu_specific_force(v_now, v_now, 1.0, rot, ws.plant[3])
    else:
        acc = effects.specific_force(ws.plant, y, wm.w, wm.u)
    if s.on:
        r_ = s.rows[m.k]
        acc = (acc[0] + s.accel_std * r_[6], acc[1] + s.accel_std * r_[7],
               acc[2] + s.accel_std * r_[8])
    imu = ImuMemory(m.next_ns + s.period_ns, m.k + 1, v_now, wm.t_ns, bias)
    return WorldMemory(wm.t_ns, y, wm.w, wm.e, wm.u, wm.rotors, wm.mocap, imu, wm.autopilot,
                       wm.queue_head, wm.queue_tail, wm.status), True, omega, acc


@jitable
def world_capture_due(ws: WorldSettings, wm: WorldMemory, buf: WorldBuffers) -> WorldMemory:
    """The mocap frame due at ``wm.t_ns``, captured into the ring (or lost).

    :func:`~fts_aerial.core.world.frame_lost` (a dropout window, or its uniform draw), else
    :func:`~fts_aerial.core.world.mocap_pose` of the true poses with its nine normals; the
    payload marker missing inside an occlusion window.
    """
    m, s = wm.mocap, ws.mocap
    if wm.t_ns < m.next_ns:
        return wm
    y = wm.y
    lost, tail = m.lost, m.tail
    if world.frame_lost(wm.t_ns, s.dropouts_ns, s.uniforms[m.k], s.dropout_probability):
        lost += 1
    else:
        rot_true = vec3.quat_to_rot((y[10], y[11], y[12], y[13]))
        payload_true = plant.payload_state(ws.plant, y, wm.w)[0]
        quad, quat, payload = world.mocap_pose((y[0], y[1], y[2]), rot_true, payload_true,
                                               s.normals[m.k], s.orientation_std_rad,
                                               s.position_std_m)
        slot = tail % RING
        buf.ring_stamp[slot] = wm.t_ns
        for i in range(3):
            buf.ring_quad[slot, i] = quad[i]
            buf.ring_payload[slot, i] = payload[i]
        for i in range(4):
            buf.ring_quat[slot, i] = quat[i]
        buf.ring_has_payload[slot] = not world.in_windows(wm.t_ns, s.occlusions_ns)
        tail += 1
    mocap = MocapMemory(m.next_ns + s.period_ns, m.k + 1, lost, m.head, tail)
    return WorldMemory(wm.t_ns, y, wm.w, wm.e, wm.u, wm.rotors, mocap, wm.imu, wm.autopilot,
                       wm.queue_head, wm.queue_tail, wm.status)


@jitable
def world_delivery(ws: WorldSettings, wm: WorldMemory, buf: WorldBuffers
                   ) -> tuple[WorldMemory, bool, int, Vec3, tuple[float, float, float, float],
                              Vec3, bool]:
    """The oldest frame whose latency has passed at ``wm.t_ns``, taken from the ring.

    (memory, whether one was due, its capture stamp [ns from take-off], quad position [m],
    quaternion (w, x, y, z), payload position [m], whether the payload is in it).
    """
    m = wm.mocap
    if not (m.head < m.tail and buf.ring_stamp[m.head % RING] + ws.mocap.latency_ns
            <= wm.t_ns):
        z = (0.0, 0.0, 0.0)
        return wm, False, 0, z, (1.0, 0.0, 0.0, 0.0), z, False
    slot = m.head % RING
    stamp = int(buf.ring_stamp[slot])
    p = (float(buf.ring_quad[slot, 0]), float(buf.ring_quad[slot, 1]),
         float(buf.ring_quad[slot, 2]))
    q = (float(buf.ring_quat[slot, 0]), float(buf.ring_quat[slot, 1]),
         float(buf.ring_quat[slot, 2]), float(buf.ring_quat[slot, 3]))
    pp = (float(buf.ring_payload[slot, 0]), float(buf.ring_payload[slot, 1]),
          float(buf.ring_payload[slot, 2]))
    mocap = MocapMemory(m.next_ns, m.k, m.lost, m.head + 1, m.tail)
    return WorldMemory(wm.t_ns, wm.y, wm.w, wm.e, wm.u, wm.rotors, mocap, wm.imu,
                       wm.autopilot, wm.queue_head, wm.queue_tail, wm.status), True, stamp, \
        p, q, pp, bool(buf.ring_has_payload[slot])


@jitable
def _setpoint(a: AutopilotSettings, r_d: Mat3, thrust: float, f32: bool
              ) -> tuple[Mat3, float]:
    """The attitude target a command becomes: (R_sp, thrust [N]).

    R_sp is R_d tilt-clamped, the thrust clamped to [0, f_max] and sent through the thrust
    model both ways (through MAVLink's float32 fields with ``f32``).
    """
    f = min(max(thrust, 0.0), a.max_thrust_n)
    u = autopilot.thrust_normalise(a.thrust_model, a.hover_thrust_n, a.hover_throttle,
                                   a.max_thrust_n, f)
    r_sp = autopilot.limit_tilt(r_d, a.tilt_max_rad)
    if f32:
        r_sp, u = autopilot.float32_setpoint(r_sp, u)
    return r_sp, autopilot.thrust_newtons(a.thrust_model, a.hover_thrust_n, a.hover_throttle,
                                          a.max_thrust_n, u)


@jitable
def _apply(ws: WorldSettings, wm: WorldMemory, thrust: float, torque: Vec3, r_d: Mat3
           ) -> tuple[WorldMemory, Any]:
    """A command reaches the vehicle now: (memory, the mix recorded for it).

    Without the attitude loop the wrench goes through the nominal mixer to the rotors (their
    speeds held from now); with it the command becomes the autopilot's setpoint and the rotors
    keep what its last period made them do (the mix recorded: that period's, or the command's
    own before the first).
    """
    r, a = wm.rotors, wm.autopilot
    rs = ws.rotors
    mix = _mix(thrust, torque, rs.inv, rs.rows, r.actual, rs.sq_min, rs.sq_max)
    if not ws.autopilot.on:
        rotors = RotorMemory(r.actual, r.next_damage, (mix[0], mix[1], mix[2], mix[3]), mix)
        return _with_rotors(wm, rotors), mix
    r_sp, f_sp = _setpoint(ws.autopilot, r_d, thrust, ws.link.float32)
    ap = AutopilotMemory(a.next_ns, a.k, r_sp, (0.0, 0.0, 0.0), f_sp, True, a.integral,
                         a.e_prev, a.has_prev, a.last_mix, a.has_mix)
    return WorldMemory(wm.t_ns, wm.y, wm.w, wm.e, wm.u, r, wm.mocap, wm.imu, ap, wm.queue_head,
                       wm.queue_tail, wm.status), a.last_mix if a.has_mix else mix


@jitable
def world_send(ws: WorldSettings, wm: WorldMemory, buf: WorldBuffers, thrust: float,
               torque: Vec3, r_d: Mat3) -> tuple[WorldMemory, Any]:
    """The controller sends (f [N], tau [N m] body, R_d) at ``wm.t_ns``: (memory, its mix).

    With the link's latency it reaches the vehicle that much later (:func:`world_queue_due`),
    and the mix recorded for it is the autopilot's last, or its own; else now (:func:`_apply`).
    """
    if ws.link.command_latency_ns > 0:
        slot = wm.queue_tail % RING
        buf.queue_due[slot] = wm.t_ns + ws.link.command_latency_ns
        buf.queue_cmd[slot, 0] = thrust
        for i in range(3):
            buf.queue_cmd[slot, 1 + i] = torque[i]
        for i in range(9):
            buf.queue_cmd[slot, 4 + i] = r_d[i]
        a, r, rs = wm.autopilot, wm.rotors, ws.rotors
        if ws.autopilot.on and a.has_mix:
            mix = a.last_mix
        else:
            mix = _mix(thrust, torque, rs.inv, rs.rows, r.actual, rs.sq_min, rs.sq_max)
        return WorldMemory(wm.t_ns, wm.y, wm.w, wm.e, wm.u, r, wm.mocap, wm.imu, a,
                           wm.queue_head, wm.queue_tail + 1, wm.status), mix
    return _apply(ws, wm, thrust, torque, r_d)


@jitable
def world_queue_due(ws: WorldSettings, wm: WorldMemory, buf: WorldBuffers) -> WorldMemory:
    """The queued commands that reach the vehicle at ``wm.t_ns``, in the order sent."""
    while wm.queue_head < wm.queue_tail and buf.queue_due[wm.queue_head % RING] <= wm.t_ns:
        c_ = buf.queue_cmd[wm.queue_head % RING]
        wm = WorldMemory(wm.t_ns, wm.y, wm.w, wm.e, wm.u, wm.rotors, wm.mocap, wm.imu,
                         wm.autopilot, wm.queue_head + 1, wm.queue_tail, wm.status)
        r_d = (c_[4], c_[5], c_[6], c_[7], c_[8], c_[9], c_[10], c_[11], c_[12])
        wm, _ = _apply(ws, wm, c_[0], (c_[1], c_[2], c_[3]), r_d)
    return wm


@jitable
def world_autopilot_due(ws: WorldSettings, wm: WorldMemory, sp_rotation: Mat3,
                        sp_rates: Vec3, sp_thrust_n: float, has_sp: bool) -> WorldMemory:
    """One period of the autopilot due at ``wm.t_ns``, on the setpoint given.

    The setpoint is the memory's (:func:`world_send`) offline, an emulated PX4's (what its
    link decoded, its failsafe's) live. R_sp body FLU -> world, feed-forward rates [rad/s]
    body, thrust [N]. From its own read of the gyro
    (:func:`~fts_aerial.core.world.autopilot_gyro`: the report's bias, its white noise) and
    the true attitude, :func:`~fts_aerial.core.autopilot.rate_loop_torque`, then the nominal
    mixer to the rotors. Nothing without the loop, or before the first setpoint.
    """
    a, s = wm.autopilot, ws.autopilot
    if not s.on or wm.t_ns < a.next_ns:
        return wm
    nxt = a.next_ns + s.period_ns
    if not has_sp:
        return WorldMemory(wm.t_ns, wm.y, wm.w, wm.e, wm.u, wm.rotors, wm.mocap, wm.imu,
                           AutopilotMemory(nxt, a.k, a.sp_rotation, a.sp_rates, a.sp_thrust_n,
                                           a.has_sp, a.integral, a.e_prev, a.has_prev,
                                           a.last_mix, a.has_mix),
                           wm.queue_head, wm.queue_tail, wm.status)
    y = wm.y
    omega = (y[14], y[15], y[16])
    k = a.k
    if ws.imu.on:  # ImuSimulator.autopilot_rate: its own read of the gyro
        omega = world.autopilot_gyro(omega, wm.imu.bias, ws.imu.autopilot_rows[k],
                                     ws.imu.autopilot_gyro_std)
        k += 1
    tau, integral, e_prev = autopilot.rate_loop_torque(
        s.inertia, s.k_att, s.k_rate_p, s.k_rate_i, s.k_rate_d, s.rate_max_rad_s,
        s.integral_max, vec3.quat_to_rot((y[10], y[11], y[12], y[13])), omega, sp_rotation,
        sp_rates, a.integral, a.e_prev, a.has_prev, s.period_ns * 1e-9)
    r, rs = wm.rotors, ws.rotors
    mix = _mix(sp_thrust_n, tau, rs.inv, rs.rows, r.actual, rs.sq_min, rs.sq_max)
    rotors = RotorMemory(r.actual, r.next_damage, (mix[0], mix[1], mix[2], mix[3]), mix)
    ap = AutopilotMemory(nxt, k, a.sp_rotation, a.sp_rates, a.sp_thrust_n, a.has_sp, integral,
                         e_prev, True, mix, True)
    return WorldMemory(wm.t_ns, y, wm.w, wm.e, wm.u, rotors, wm.mocap, wm.imu, ap,
                       wm.queue_head, wm.queue_tail, wm.status)


@jitable
def world_next_ns(ws: WorldSettings, wm: WorldMemory, buf: WorldBuffers) -> int:
    """The world's next event [ns] (at least ``wm.t_ns + 1``).

    The next mocap frame or IMU report, damage event, frame delivery, queued command and
    autopilot period.
    """
    t = min(wm.mocap.next_ns, wm.imu.next_ns)
    r = wm.rotors
    if r.next_damage < len(ws.rotors.damage_ns):
        t = min(t, ws.rotors.damage_ns[r.next_damage])
    m = wm.mocap
    if m.head < m.tail:
        t = min(t, buf.ring_stamp[m.head % RING] + ws.mocap.latency_ns)
    if wm.queue_head < wm.queue_tail:
        t = min(t, buf.queue_due[wm.queue_head % RING])
    if ws.autopilot.on:
        t = min(t, wm.autopilot.next_ns)
    return int(max(t, wm.t_ns + 1))


@jitable
def _finite(a, n):
    """Whether the first ``n`` entries of ``a`` are finite."""
    for i in range(n):
        if not math.isfinite(a[i]):
            return False
    return True


@jitable
def world_advance(ws: WorldSettings, wm: WorldMemory, t_next_ns: int
                  ) -> tuple[WorldMemory, int]:
    """The world at ``t_next_ns``, the rotors held: (memory, the plant's switches, EVENTS bits).

    :func:`~fts_aerial.core.effects.world_advance` (the plant (1)-(8), the hybrid modes of
    docs/cable.md, the effects); then the flight's status: ``STATUS_NON_FINITE`` (the state is
    not finite: the memory keeps the last finite state and its instant), ``STATUS_CRASHED``
    (the vehicle crashed on the floor), ``STATUS_LEFT_BOX`` (farther than the stop box from the
    start along an axis). A flight whose status is not ``STATUS_OK`` has ended.
    """
    y, w, e, events, u = effects.world_advance(
        ws.plant, ws.ground, ws.effects, ws.air, ws.motor_noise, ws.imbalance, ws.battery, wm.y,
        wm.w, wm.e, wm.rotors.speeds, wm.rotors.actual, wm.t_ns * 1e-9,
        (t_next_ns - wm.t_ns) * 1e-9)
    if not (_finite(y, 17) and _finite(w, plant.W_LENGTH)):
        return WorldMemory(wm.t_ns, wm.y, wm.w, wm.e, wm.u, wm.rotors, wm.mocap, wm.imu,
                           wm.autopilot, wm.queue_head, wm.queue_tail,
                           STATUS_NON_FINITE), events
    status = STATUS_OK
    start, box = ws.start_m, ws.stop_box_m
    if w[7] == plant.VEHICLE_CRASHED:
        status = STATUS_CRASHED
    elif abs(y[0] - start[0]) > box or abs(y[1] - start[1]) > box or \
            abs(y[2] - start[2]) > box:
        status = STATUS_LEFT_BOX
    return WorldMemory(t_next_ns, y, w, e, u, wm.rotors, wm.mocap, wm.imu, wm.autopilot,
                       wm.queue_head, wm.queue_tail, status), events


@jitable
def world_touchdown(wm: WorldMemory) -> tuple[int, float, float, float]:
    """When and how the vehicle last met the floor, while it is on it: (instant, velocity).

    The instant [ns from take-off] is the end of the plant's substep in which it came below its
    contact height (a 1 ms resolution; its time on the floor since is in w), the velocity
    gamma' [m/s] world ENU its velocity then, before the touchdown stopped it; a vehicle that
    started on the floor met it at 0, at rest. (``NONE``, 0, 0, 0) while it flies.
    """
    w = wm.w
    if w[7] == plant.VEHICLE_AIRBORNE:
        return NONE, 0.0, 0.0, 0.0
    i = plant.W_TOUCHDOWN
    return wm.t_ns - int(round(w[plant.W_ON_FLOOR_S] * NS)), w[i], w[i + 1], w[i + 2]


class RestOutputs(NamedTuple):
    """What the vehicle gives while it waits at rest for its flight (:func:`world_at_rest`).

    The rotors' actual mixer rows at take-off; the IMU's first report (body rate [rad/s],
    attitude (w, x, y, z), specific force [m/s^2] body FLU) and the first frame (quad
    position [m], quaternion, payload position [m], whether the payload is in it).
    """

    actual: Any
    omega_rad_s: Vec3
    imu_quat_wxyz: tuple[float, float, float, float]
    specific_force_m_s2: Vec3
    quad_position_m: Vec3
    quad_quat_wxyz: tuple[float, float, float, float]
    payload_position_m: Vec3
    has_payload: bool


@jitable
def world_at_rest(ws: WorldSettings) -> RestOutputs:
    """What the world gives at take-off, not moved on: the vehicle waiting for its flight.

    Instant 0's damage, the IMU's first report and the first frame with their noise rows (the
    frame never lost, its payload missing inside an occlusion window at 0): before its flight
    the vehicle rests where it starts and is seen as its flight's first instant sees it.
    """
    wm = world_memory(ws)
    while True:
        wm, k = world_damage_due(ws, wm)
        if k < 0:
            break
    wm, _, omega, acc = world_imu_due(ws, wm)
    y, m = wm.y, ws.mocap
    rot = vec3.quat_to_rot((y[10], y[11], y[12], y[13]))
    quad, quat, payload = world.mocap_pose(
        (y[0], y[1], y[2]), rot, plant.payload_state(ws.plant, y, wm.w)[0], m.normals[0],
        m.orientation_std_rad, m.position_std_m)
    return RestOutputs(wm.rotors.actual, omega, vec3.rot_to_quat(rot), acc, quad, quat, payload,
                       not world.in_windows(0, m.occlusions_ns))


@jitable
def mix_disturbance(mix: Any, rot: Mat3) -> tuple[Vec3, Vec3]:
    """The true lumped disturbance of a mix: (force world [N], torque body [N m]).

    The actual minus the nominal rotor wrench at the mix's speeds, (f - f_nom) R e3 and
    tau - tau_nom: what the FTDO estimates as (M+m) a_dis and tau_dis.
    """
    df = mix[8] - mix[4]
    return (df * rot[2], df * rot[5], df * rot[8]), \
        (mix[9] - mix[5], mix[10] - mix[6], mix[11] - mix[7])


# ------------------------------------------------------------------------------------------
# building the settings of a scenario's world


def world_settings(vehicle: Any, spec: Any, *, duration_s: float | None,
                   attitude_loop: Any = None, link: Any = None,
                   air_filter: Callable[..., None] | None = None,
                   noise_filter: Callable[..., None] | None = None,
                   interpreted: bool = False, autopilot_rate_hz: float | None = None
                   ) -> tuple[WorldSettings, Any]:
    """The :class:`WorldSettings` of a world, and the source of its further random draws.

    ``vehicle``: the vehicle file's (the nominal mixer; the plant flies ``spec.true_vehicle``
    where there is one); ``spec``: the :class:`~fts_aerial.core.scenario.WorldSpec`;
    ``attitude_loop``: fly the commands through the autopilot model of
    :class:`~fts_aerial.core.autopilot.AttitudeLoop` (None: to the mixer);
    ``autopilot_rate_hz``: an emulated PX4's loop at that rate instead, whose setpoints its
    link decodes (the plant node's MAVLink input); ``link``: the
    :class:`~fts_aerial.core.autopilot.LinkModel` of an offline run (None: none).
    ``duration_s``: the run's length (its random draws cover it); None: an open-ended run (a
    live flight), whose draws :class:`WorldRun` extends as it goes. ``air_filter``,
    ``noise_filter``: the Dryden and the motors' noise filter runs (the kernel's compiled
    ones, or the interpreted). ``interpreted``: the draws and rows as Python lists, so that an
    interpreted caller computes in Python floats.

    Returns (settings, the source of more draws: a :class:`_Draws`).
    """
    from fts_aerial.core.autopilot import AutopilotGains, LinkModel
    from fts_aerial.core.damage import Mixer, blade_damage_coefficients, mixer_matrix
    from fts_aerial.core.plant import ground_constants, plant_constants

    veh = vehicle
    mc = spec.mocap
    truth = spec.true_vehicle if spec.true_vehicle is not None else vehicle
    link = LinkModel() if link is None else link
    draws = _Draws(vehicle, spec, attitude_loop, autopilot_rate_hz)
    dyn = draws.dynamics
    y0, w0 = dyn.plant.hybrid_state
    fx = dyn.pack
    # the flight controller mixes as the controller's model does (GeometricSettings' mixer)
    nominal = Mixer(veh)
    events = sorted(spec.damage, key=lambda ev: ev.time_s)
    zeta_f, zeta_tau = np.ones(4), np.ones(4)
    damage_ns = np.array([0] + [ev.time_ns for ev in events], dtype=np.int64)
    damage_rows = np.zeros((len(events) + 1, 16))
    damage_rows[0] = np.array(spec.mixer(veh).actual_rows)
    for i, ev in enumerate(events):
        zeta_f[ev.rotor - 1], zeta_tau[ev.rotor - 1] = blade_damage_coefficients(ev.fraction)
        damage_rows[i + 1] = mixer_matrix(truth, zeta_f, zeta_tau, spec.com_offset_m).ravel()
    horizon_ns = None if duration_s is None else int(round(duration_s * NS))
    normals, uniforms, imu_rows, ap_rows = draws.initial(horizon_ns)
    ap_loop = attitude_loop
    ap = AutopilotGains()
    if autopilot_rate_hz is not None:  # an emulated PX4: its link decodes the setpoint
        ap_on, ap_period, tilt, kind, hover_thr = True, draws.ap_period_ns, math.pi, \
            autopilot.THRUST_HOVER, 0.5
    elif ap_loop is not None:
        ap_on, ap_period, tilt, kind, hover_thr = True, ap_loop.period_ns, \
            ap_loop.tilt_max_rad, ap_loop.thrust_model, ap_loop.hover_throttle
    else:
        ap_on, ap_period, tilt, kind, hover_thr = False, 0, 0.0, 0, 0.5
    cover_s = 1.0 if duration_s is None else duration_s + 1.0
    air = fx.air.cover(cover_s, air_filter or effects.dryden_run) \
        if fx.air.wind is not None else np.zeros((2, 3))
    noise = fx.noise.cover(cover_s, noise_filter or effects.gauss_markov_run) \
        if fx.noise.motors is not None else np.zeros((2, 4))
    imu, sim = draws.imu, draws.mocap
    lists = (lambda a: a.tolist()) if interpreted else (lambda a: a)
    ws = WorldSettings(
        plant=plant_constants(truth), ground=ground_constants(spec.ground),
        effects=fx.ec, air=air, motor_noise=noise, imbalance=fx.imbalance,
        battery=fx.battery, y0=y0, w0=w0, e0=dyn.e,
        rotors=RotorSettings(nominal._nominal_inv_rows, nominal._nominal_rows,
                             float(nominal._sq_min), float(nominal._sq_max), lists(damage_ns),
                             lists(damage_rows)),
        mocap=MocapSettings(mc.period_ns, mc.latency_ns, mc.dropout_probability,
                            mc.orientation_noise_std_rad, mc.position_noise_std_m,
                            lists(normals), lists(uniforms), lists(sim.dropouts_ns),
                            lists(sim.occlusions_ns)),
        imu=ImuSettings(spec.imu is not None, draws.imu_ns, imu.white_std, imu.walk_std,
                        imu.accel_std, draws.autopilot_std, imu.bias, lists(imu_rows),
                        lists(ap_rows)),
        autopilot=AutopilotSettings(ap_on, ap_period, tilt, kind, hover_thr,
                                    float(veh.total_mass_kg * veh.gravity_m_s2),
                                    float(veh.max_thrust_n), vec3.mat(veh.inertia), ap.k_att,
                                    ap.k_rate_p, ap.k_rate_i, ap.k_rate_d, ap.rate_max_rad_s,
                                    ap.integral_max),
        link=LinkSettings(link.command_latency_ns, bool(link.float32)),
        start_m=(y0[0], y0[1], y0[2]),
        stop_box_m=float('inf') if spec.stop_box_m is None else float(spec.stop_box_m))
    return ws, draws


class _Draws:
    """The random rows of a world's mocap and IMU, from the scenario's seed, in order.

    The same rows whether drawn for a whole run at once or block by block (the live plant).
    """

    def __init__(self, vehicle: Any, spec: Any, ap_loop: Any,
                 autopilot_rate_hz: float | None) -> None:
        from fts_aerial.core.world import ImuSimulator, MocapSimulator
        mc = spec.mocap
        self.mocap = MocapSimulator(mc)
        imu_hz = spec.imu_rate_hz or mc.rate_hz
        self.imu_ns = int(round(NS / imu_hz))
        self.imu = ImuSimulator(spec.imu, mc.seed, imu_hz)
        period_ns = int(round(NS / autopilot_rate_hz)) if autopilot_rate_hz is not None else \
            None if ap_loop is None else ap_loop.period_ns
        self.ap_period_ns = period_ns
        self.autopilot_std = 0.0 if spec.imu is None or period_ns is None else \
            spec.imu.gyro_noise_density / math.sqrt(period_ns * 1e-9)
        self.has_imu_model = spec.imu is not None
        self.frame_ns = mc.period_ns
        #: the plant in the world's effects at take-off (its effects' pack: the air's and the
        #: motors' noise samples, drawn from the seed as they are needed)
        self.dynamics = spec.dynamics(vehicle)

    def initial(self, horizon_ns: int | None) -> tuple[Any, Any, Any, Any]:
        """The rows for a run of ``horizon_ns`` (None: the first block of an open-ended one)."""
        from fts_aerial.core.world import DRAW_BLOCK
        if horizon_ns is None:
            frames = reports = periods = DRAW_BLOCK
        else:
            frames = horizon_ns // self.frame_ns + 2
            reports = horizon_ns // self.imu_ns + 2
            periods = 0 if self.ap_period_ns is None else horizon_ns // self.ap_period_ns + 2
        normals, uniforms = self.mocap.frame_draws(frames)
        imu_rows = self.imu.draws(reports) if self.has_imu_model else np.zeros((1, 9))
        ap_rows = self.imu.autopilot_draws(periods) \
            if self.has_imu_model and self.ap_period_ns is not None else np.zeros((1, 3))
        return normals, uniforms, imu_rows, ap_rows


# ------------------------------------------------------------------------------------------
# the live plant's driver


class ImuReport(NamedTuple):
    """One report of the flight controller.

    Its instant [ns from take-off], body rate [rad/s], attitude (w, x, y, z), specific force
    [m/s^2] body FLU.
    """

    t_ns: int
    omega_rad_s: Vec3
    quat_wxyz: tuple[float, float, float, float]
    specific_force_m_s2: Vec3


class FrameOut(NamedTuple):
    """One delivered mocap frame.

    Its capture instant [ns from take-off], quad position [m], quaternion (w, x, y, z), payload
    position [m] or None (occluded).
    """

    stamp_ns: int
    quad_position_m: Vec3
    quad_quat_wxyz: tuple[float, float, float, float]
    payload_position_m: Vec3 | None


class WorldRun:
    """A scenario's world flown event by event, for the live plant (interpreted steps).

    The node keeps the timers, threads and publishing; this keeps the world's memory and
    calls the steps in their order. An instant is taken in two halves, the commands of that
    instant between them: :meth:`begin` (damage, the IMU report, capture, the deliveries:
    what the node publishes), then :meth:`send` for each command that came, then :meth:`end`
    (the queue, the autopilot's period); :meth:`advance` to the next instant. The random draws
    are extended block by block as the flight goes on (the same rows as one draw for a whole
    run).
    """

    def __init__(self, vehicle: Any, spec: Any, *,
                 autopilot_rate_hz: float | None = None) -> None:
        self.settings, self._draws = world_settings(vehicle, spec, duration_s=None,
                                                    interpreted=True,
                                                    autopilot_rate_hz=autopilot_rate_hz)
        self._fx = self._draws.dynamics.pack
        self.buffers = world_buffers()
        self.memory = world_memory(self.settings)
        self.damage_applied: list[int] = []  # the scenario's events applied at begin()

    @property
    def t_ns(self) -> int:
        """The world's instant [ns from take-off]."""
        return self.memory.t_ns

    @property
    def status(self) -> int:
        """How the flight stands (``STATUS_*``)."""
        return self.memory.status

    def crash(self) -> Any:
        """The vehicle's crash into the floor (:class:`~fts_aerial.core.metrics.Crash`), or None.

        Its instant [s from take-off] and its speeds as it met the floor
        (:func:`world_touchdown`); None while it has not crashed.
        """
        from fts_aerial.core.metrics import Crash
        if self.memory.status != STATUS_CRASHED:
            return None
        return Crash.at(*world_touchdown(self.memory))

    def at_rest(self) -> tuple[ImuReport, FrameOut]:
        """What the vehicle gives while it waits for its flight (:func:`world_at_rest`)."""
        r = world_at_rest(self.settings)
        return (ImuReport(0, r.omega_rad_s, r.imu_quat_wxyz, r.specific_force_m_s2),
                FrameOut(0, r.quad_position_m, r.quad_quat_wxyz,
                         r.payload_position_m if r.has_payload else None))

    def take_off(self) -> list[int]:
        """The flight starts: instant 0's damage, IMU report and frame taken as given.

        They were seen before the flight (:meth:`at_rest`): the report and, without a latency,
        the frame are not given again; a frame with a latency is delivered after it. Returns
        the damage events applied (as :meth:`begin`).
        """
        return self.begin()[0]

    def outputs_due(self, t_ns: int) -> bool:
        """Whether the instant ``t_ns`` gives something out.

        An IMU report, a frame captured or one delivered.
        """
        m, ws = self.memory, self.settings
        if t_ns >= m.imu.next_ns or t_ns >= m.mocap.next_ns:
            return True
        mc = m.mocap
        return mc.head < mc.tail and \
            self.buffers.ring_stamp[mc.head % RING] + ws.mocap.latency_ns <= t_ns

    def set_rotors(self, actual_rows: Any) -> None:
        """The rotors' actual mixer rows (16) from now on (a damage set in flight)."""
        self.memory = world_set_rotors(self.memory, actual_rows)

    def begin(self) -> tuple[list[int], ImuReport | None, list[FrameOut]]:
        """The first half of the instant: (damage events applied, the IMU report, frames out).

        Damage events as indices into the scenario's events sorted by time (0: take-off's).
        """
        ws = self.settings
        self._cover()
        wm = self.memory
        applied = []
        while True:
            wm, k = world_damage_due(ws, wm)
            if k < 0:
                break
            applied.append(k)
        wm, due, omega, acc = world_imu_due(ws, wm)
        report = None
        if due:
            y = wm.y
            q = vec3.rot_to_quat(vec3.quat_to_rot((y[10], y[11], y[12], y[13])))
            report = ImuReport(wm.t_ns, omega, q, acc)
        wm = world_capture_due(ws, wm, self.buffers)
        frames = []
        while True:
            wm, due, stamp, p, q, pp, has_payload = world_delivery(ws, wm, self.buffers)
            if not due:
                break
            frames.append(FrameOut(stamp, p, q, pp if has_payload else None))
        self.memory = wm
        return applied, report, frames

    def send(self, thrust_n: float, torque_nm: Vec3, rotation_desired: Mat3) -> Any:
        """A command from the controller at this instant (:func:`world_send`); its mix."""
        self.memory, mix = world_send(self.settings, self.memory, self.buffers, thrust_n,
                                      torque_nm, rotation_desired)
        return mix

    def end(self, setpoint: Callable[[WorldMemory], tuple[Mat3, Vec3, float, bool]] | None
            = None) -> None:
        """The second half: the queued commands due, then the autopilot's period.

        ``setpoint(memory)`` gives the autopilot's setpoint (R_sp, feed-forward rates, thrust
        [N], whether there is one) where an emulated PX4 decides it; None: the memory's own.
        """
        ws = self.settings
        wm = world_queue_due(ws, self.memory, self.buffers)
        a = wm.autopilot
        if ws.autopilot.on and wm.t_ns >= a.next_ns:
            sp = (a.sp_rotation, a.sp_rates, a.sp_thrust_n, a.has_sp) if setpoint is None \
                else setpoint(wm)
            wm = world_autopilot_due(ws, wm, sp[0], sp[1], sp[2], sp[3])
        self.memory = wm

    def next_ns(self) -> int:
        """The world's next event [ns from take-off]."""
        return world_next_ns(self.settings, self.memory, self.buffers)

    def advance(self, t_next_ns: int) -> int:
        """Fly to ``t_next_ns`` (an event no later than :meth:`next_ns`); the switches (EVENTS).

        The memory's status says whether the flight goes on.
        """
        self._cover(t_next_ns)
        self.memory, events = world_advance(self.settings, self.memory, t_next_ns)
        return events

    def _cover(self, t_ns: int | None = None) -> None:
        """Extend the random rows and the air's samples so that they cover ``t_ns`` (and now)."""
        ws, wm, d = self.settings, self.memory, self._draws
        from fts_aerial.core.world import DRAW_BLOCK
        m = ws.mocap
        if wm.mocap.k + 2 >= len(m.uniforms):
            normals, uniforms = d.mocap.frame_draws(DRAW_BLOCK)
            m.normals.extend(normals.tolist())
            m.uniforms.extend(uniforms.tolist())
        i = ws.imu
        if d.has_imu_model and wm.imu.k + 2 >= len(i.rows):
            i.rows.extend(d.imu.draws(DRAW_BLOCK).tolist())
        if d.has_imu_model and d.ap_period_ns is not None and \
                wm.autopilot.k + 2 >= len(i.autopilot_rows):
            i.autopilot_rows.extend(d.imu.autopilot_draws(DRAW_BLOCK).tolist())
        t_s = (wm.t_ns if t_ns is None else t_ns) * 1e-9 + 1.0
        fx = self._fx
        air, noise = ws.air, ws.motor_noise
        if fx.air.wind is not None:
            air = fx.air.cover(t_s)
        if fx.noise.motors is not None:
            noise = fx.noise.cover(t_s)
        if air is not ws.air or noise is not ws.motor_noise:
            self.settings = ws._replace(air=air, motor_noise=noise)
