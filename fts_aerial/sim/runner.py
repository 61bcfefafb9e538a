"""Offline closed loop.

Plant at 1 kHz (RK4 substeps of 1 ms), the world model of :mod:`fts_aerial.core.world` (mocap
with noise, latency, dropouts, occlusions and frame loss; the IMU; the damage events), the
estimator the live node uses, the controller behind the live node's
:class:`~fts_aerial.core.supervisor.Supervisor` (take-over, decimation, resync, the stale-state
failsafe) on each delivered state, zero-order hold, the damaged mixer. With
``scenario.attitude_loop`` the commands reach the mixer through the autopilot model of
:mod:`fts_aerial.core.autopilot` (tilt clamp, thrust model, attitude and rate loops on the true
state at the autopilot's rate), as through the MAVLink chain. A scenario with a ``sortie``
flies the flight phases in front of the supervisor, as the live controller does
(:func:`~fts_aerial.core.flight.supervise_phase`), driven by the sortie plan as fts-bringup
drives it (:class:`~fts_aerial.core.flight.SortieSequencer`: take-off, the goal in the
mission, the damage in flight, landing); the run ends a second after landing.

All times are int nanoseconds on one grid so that logs, bags and metrics line up exactly.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from fts_aerial.core import vec3
from fts_aerial.core.autopilot import (AttitudeRateController, float32_setpoint, limit_tilt,
                                       thrust_newtons, thrust_normalise)
from fts_aerial.core.controllers import ControlStep, GeometricController, make_controller
from fts_aerial.core.damage import Mixer, MixerOutput
from fts_aerial.core.estimator import Estimator, EstimatorOutput, SwingStatus
from fts_aerial.core.loop import NONE, next_event_ns
from fts_aerial.core.flight import (FlightCommand, FlightPhases, SortieAction, SortieSequencer,
                                    cut_thrust_step, supervise_phase)
from fts_aerial.core.plant import Plant, PlantState
from fts_aerial.core.so3 import rot_to_quat, rot_z
from fts_aerial.core.supervisor import Supervisor
from fts_aerial.core.timing import NS
from fts_aerial.core.world import (DamageSchedule, ImuSimulator, MocapFrame, MocapSimulator,
                                   left_box, true_disturbance)
from fts_aerial.core.scenario import Scenario

__all__ = ['SimLog', 'run_closed_loop', 'initial_state', 'MocapSample']


#: one simulated mocap frame (world ENU, m; quaternion w, x, y, z; payload None: occluded)
MocapSample = MocapFrame


@dataclass
class SimLog:
    """Time series of one run, one row per control step (arrays stacked at the end).

    Truth fields are the plant's; ``est_*`` the estimator's; command fields what the controller
    sent; ``force_true_n``/``torque_true_nm`` the lumped disturbance the damage causes (actual
    minus nominal rotor wrench; force in world, torque in body); ``failsafe`` whether a row's
    command is the stale-state failsafe's. ``events`` are the supervisor's log lines (stamp
    [ns], level, text) and the plant's switches (the cable going slack or taut, the payload and
    the vehicle meeting the floor); ``mocap`` the frames delivered (with ``keep_mocap``);
    ``diverged`` whether the run stopped early on a non-finite state, outside the scenario's
    ``stop_box_m`` or
    on a crash; ``crashed`` whether the vehicle hit the floor too fast or too tilted.
    """

    scenario: str
    controller: str
    stamp_ns: list[int] = field(default_factory=list)
    est_stamp_ns: list[int] = field(default_factory=list)
    position_m: list[np.ndarray] = field(default_factory=list)
    velocity_m_s: list[np.ndarray] = field(default_factory=list)
    swing_rad: list[np.ndarray] = field(default_factory=list)
    swing_rate_rad_s: list[np.ndarray] = field(default_factory=list)
    rotation: list[np.ndarray] = field(default_factory=list)
    angular_velocity_rad_s: list[np.ndarray] = field(default_factory=list)
    payload_position_m: list[np.ndarray] = field(default_factory=list)
    est_position_m: list[np.ndarray] = field(default_factory=list)
    est_velocity_m_s: list[np.ndarray] = field(default_factory=list)
    est_swing_rad: list[np.ndarray] = field(default_factory=list)
    est_swing_rate_rad_s: list[np.ndarray] = field(default_factory=list)
    goal_m: list[np.ndarray] = field(default_factory=list)
    thrust_n: list[float] = field(default_factory=list)
    torque_nm: list[np.ndarray] = field(default_factory=list)
    rotation_desired: list[np.ndarray] = field(default_factory=list)
    angular_velocity_desired_rad_s: list[np.ndarray] = field(default_factory=list)
    virtual_goal_m: list[np.ndarray] = field(default_factory=list)
    force_hat_n: list[np.ndarray] = field(default_factory=list)
    torque_hat_nm: list[np.ndarray] = field(default_factory=list)
    force_true_n: list[np.ndarray] = field(default_factory=list)
    torque_true_nm: list[np.ndarray] = field(default_factory=list)
    motor_speeds_rad_s: list[np.ndarray] = field(default_factory=list)
    zeta_f: list[np.ndarray] = field(default_factory=list)
    failsafe: list[bool] = field(default_factory=list)
    wall_time_s: float = 0.0
    mocap: list[MocapFrame] = field(default_factory=list)
    #: the flight controller's reports (stamp [ns], body rate [rad/s], specific force
    #: [m/s^2], body FLU) at each frame, with ``keep_mocap``
    imu: list[tuple[int, np.ndarray, np.ndarray | None]] = field(default_factory=list)
    events: list[tuple[int, str, str]] = field(default_factory=list)
    frames_lost: int = 0
    diverged: bool = False
    crashed: bool = False
    #: a sortie's flight phases as they began (stamp [ns], phase), and why it failed (or None)
    phases: list[tuple[int, str]] = field(default_factory=list)
    sortie_failed: str | None = None

    def arrays(self) -> dict[str, np.ndarray]:
        """Every series as a stacked numpy array (time in s as ``t_s``)."""
        out: dict[str, np.ndarray] = {}
        for name, value in self.__dict__.items():
            if isinstance(value, list) and name not in ('mocap', 'events', 'phases', 'imu'):
                out[name] = np.asarray(value)
        out['t_s'] = np.asarray(self.stamp_ns, dtype=np.int64) * 1e-9
        out['stamp_ns'] = np.asarray(self.stamp_ns, dtype=np.int64)
        return out


def initial_state(scenario: Scenario) -> PlantState:
    """At rest at the scenario's initial position and yaw, payload straight below."""
    return PlantState(position=np.array(scenario.initial_position_m, dtype=float),
                      rotation=rot_z(scenario.initial_yaw_rad))


def run_closed_loop(scenario: Scenario, controller: str | GeometricController, *,
                    duration_s: float | None = None, keep_mocap: bool = False,
                    progress: Callable[[float], None] | None = None) -> SimLog:
    """Fly ``scenario`` with ``controller`` and return the log.

    Args:
        scenario: the loaded scenario.
        controller: a name (``proposed``, ``pd_ftdo``, ``ec``) or a controller object.
        duration_s: overrides the scenario's duration.
        keep_mocap: also keep every delivered mocap frame (for bag writing).
        progress: called now and then with the fraction done.

    With ``scenario.stop_box_m`` the run stops early, ``log.diverged`` set, once the vehicle's
    state is not finite or it is farther than that from its initial position along an axis.
    """
    veh = scenario.vehicle
    ctrl = controller if isinstance(controller, GeometricController) else \
        make_controller(controller, veh, scenario.gains)
    log = SimLog(scenario=scenario.name, controller=ctrl.name)
    t_ns = 0
    if scenario.supervisor is None:
        raise ValueError(f'scenario {scenario.name!r} has no supervision settings (load_scenario '
                         'reads them from its controller file)')
    sup = Supervisor(ctrl, scenario.supervisor,
                     on_event=lambda level, text: log.events.append((t_ns, level, text)))
    duration_ns = int(round((duration_s if duration_s is not None else scenario.duration_s) * NS))
    half_period_ns = sup.period_ns // 2
    world = scenario.world.dynamics(veh)
    plant = world.plant
    start = np.array(scenario.initial_position_m, dtype=float)
    mixer = scenario.world.mixer(veh)
    estimator = Estimator(scenario.estimator)
    mocap = MocapSimulator(scenario.mocap)
    imu = ImuSimulator(scenario.imu, scenario.mocap.seed, scenario.mocap.rate_hz)
    frame_ns, latency_ns = scenario.mocap.period_ns, scenario.mocap.latency_ns
    damage = DamageSchedule(scenario.damage)
    goal = np.array(scenario.goal_m, dtype=float)
    sup.set_goal(goal)
    pending: deque[MocapFrame] = deque()  # captured, not yet delivered
    queued: deque[tuple[int, ControlStep]] = deque()  # sent, not yet at the rotors
    cmd_latency_ns = scenario.link.command_latency_ns  # the transport to the vehicle
    # the rotor speeds [rad/s] held by the zero-order hold (at rest until the first command)
    applied_speeds: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    est_out: EstimatorOutput | None = None
    last_state_ns: int | None = None
    next_frame = 0
    next_tick = 0
    wall0 = time.perf_counter()
    report_every = max(1, duration_ns // 20)
    next_report = report_every

    flight: FlightPhases | None = None
    sortie: SortieSequencer | None = None
    phase_cmd: FlightCommand | None = None
    if scenario.sortie is not None and scenario.flight is not None:
        flight = FlightPhases(scenario.flight, cable_length_m=veh.cable_length_m,
                              max_height_m=scenario.supervisor.fence_max_m[2],
                              on_event=lambda level, text: log.events.append(
                                  (t_ns, level, f'flight: {text}')))
        sortie = SortieSequencer(scenario.sortie, damage=True, disarm=False)
        sup.goal = None  # the phases give the setpoints, the goal comes in the mission
        log.phases.append((0, flight.phase.value))

    def sortie_step(t_s: float) -> bool:
        """Do what the sortie has due (as fts-bringup does over DDS); False once it is over."""
        assert flight is not None and sortie is not None
        action = sortie.next(t_s, flight.phase)
        if action is None:
            return True
        why: str | None = None
        if action is SortieAction.TAKEOFF:
            why = flight.takeoff(t_s)
        elif action is SortieAction.GOAL:
            why = sup.set_goal(goal)
            if why is None and sup.goal is not None:
                why = flight.set_goal(sup.goal)
        elif action is SortieAction.DAMAGE:
            for rotor, fraction in enumerate(scenario.sortie.rotor_damage, start=1):
                if fraction > 0.0:
                    mixer.set_damage(rotor, fraction)
            log.events.append((t_ns, 'info', 'sortie: rotor damage '
                               f'{list(scenario.sortie.rotor_damage)}'))
        elif action is SortieAction.LAND:
            why = flight.land(t_s)
        sortie.result(t_s, action, why is None, why or '')
        return not sortie.finished

    loop = scenario.attitude_loop
    autopilot = AttitudeRateController(veh.inertia) if loop is not None else None
    thrust_model = None if loop is None else (loop.thrust_model, veh.hover_thrust_n,
                                              loop.hover_throttle, veh.max_thrust_n)
    setpoint: tuple[vec3.Mat3, float] | None = None  # the autopilot's R_sp and thrust [N]
    rotors: MixerOutput | None = None  # what the autopilot's last period made the rotors do
    next_autopilot = 0

    def apply(cmd: ControlStep) -> MixerOutput:
        """A command reaches the vehicle: the rotors' wrench, or the autopilot's setpoint."""
        nonlocal applied_speeds, setpoint
        if loop is None or thrust_model is None:
            rotor = mixer.apply(cmd.thrust_n, cmd.torque_nm)
            applied_speeds = tuple(rotor.motor_speeds_rad_s.tolist())
            return rotor
        thrust = min(max(cmd.thrust_n, 0.0), veh.max_thrust_n)
        r_sp = limit_tilt(cmd.rotation_desired, loop.tilt_max_rad)
        u = thrust_normalise(*thrust_model, thrust)
        if scenario.link.float32:  # SET_ATTITUDE_TARGET's fields
            r_sp, u = float32_setpoint(r_sp, u)
        setpoint = (r_sp, thrust_newtons(*thrust_model, u))
        return rotors if rotors is not None else mixer.apply(cmd.thrust_n, cmd.torque_nm)

    def send(cmd: ControlStep, failsafe: bool) -> None:
        if cmd_latency_ns > 0:
            queued.append((t_ns + cmd_latency_ns, cmd))
            rotor = rotors if loop is not None and rotors is not None else \
                mixer.apply(cmd.thrust_n, cmd.torque_nm)
        else:
            rotor = apply(cmd)
        if est_out is not None:
            _record(log, t_ns, plant, est_out, sup.goal or sup.hold_position, cmd, rotor, mixer,
                    failsafe)

    flying = True  # False once a sortie is over
    while t_ns <= duration_ns:
        for event in damage.due(t_ns):
            mixer.set_damage(event.rotor, event.fraction)
        if t_ns >= next_frame:
            st = plant.state
            # the flight controller's report (never lost), then the mocap frame
            omega, acc = imu.measure(st.angular_velocity, world.specific_force())
            if keep_mocap:
                log.imu.append((t_ns, omega, acc))
            sup.on_imu(t_ns * 1e-9, omega, rot_to_quat(st.rotation))
            estimator.add_gyro(t_ns, omega)
            frame = mocap.capture(t_ns, t_ns, st.position, st.rotation, plant.payload_position)
            if frame is not None:
                pending.append(frame)
            next_frame += frame_ns
        while pending and pending[0].stamp_ns + latency_ns <= t_ns:
            frame = pending.popleft()
            if keep_mocap:
                log.mocap.append(frame)
            if frame.payload_position_m is not None:
                estimator.add_payload(frame.stamp_ns, frame.payload_position_m)
            out = estimator.add_quad_pose(frame.stamp_ns, frame.quad_position_m,
                                          frame.quad_quaternion_wxyz)
            if out is None:
                continue
            est_out = out
            swing = None if out.swing_status is SwingStatus.LOST else \
                (out.stamp_ns, out.floats.swing, out.floats.swing_rate)
            if flight is not None:
                phase_cmd = supervise_phase(flight, sup, t_ns * 1e-9, out.floats, swing,
                                            out.cable_length_measured_m, True)
                if not sortie_step(t_ns * 1e-9):
                    flying = False
                if flight.phase.value != log.phases[-1][1]:
                    log.phases.append((t_ns, flight.phase.value))
            elif swing is not None:
                sup.on_swing(*swing)
            cut = phase_cmd is not None and phase_cmd.cut_thrust
            cmd = sup.on_state(t_ns * 1e-9, out.stamp_ns, out.floats, offboard=not cut)
            if cmd is not None and cut and phase_cmd is not None:
                cmd = cut_thrust_step(out.floats, phase_cmd)
            if cmd is not None:
                last_state_ns = t_ns
                send(cmd, False)
        if last_state_ns is not None and t_ns >= next_tick:
            if t_ns - last_state_ns > sup.params.stale_timeout_s * NS and not (
                    phase_cmd is not None and phase_cmd.cut_thrust):  # no failsafe thrust
                cmd = sup.on_tick(t_ns * 1e-9)
                if cmd is not None:
                    send(cmd, True)
            next_tick = t_ns + half_period_ns
        while queued and queued[0][0] <= t_ns:
            apply(queued.popleft()[1])
        if autopilot is not None and loop is not None and t_ns >= next_autopilot:
            if setpoint is not None:
                st = plant.state
                omega_ap = imu.autopilot_rate(st.angular_velocity, loop.period_ns * 1e-9)
                tau = autopilot.torque(st.rotation, omega_ap, vec3.matrix(setpoint[0]),
                                       np.zeros(3), loop.period_ns * 1e-9)
                rotors = mixer.apply(setpoint[1], tau)
                applied_speeds = tuple(rotors.motor_speeds_rad_s.tolist())
            next_autopilot += loop.period_ns
        if t_ns >= duration_ns or not flying:
            break
        t_event = damage.next_ns()
        t_next = next_event_ns(
            t_ns, duration_ns, next_frame, NONE if t_event is None else t_event,
            pending[0].stamp_ns + latency_ns if pending else NONE,
            queued[0][0] if queued else NONE, next_autopilot if loop is not None else NONE,
            next_tick, NONE if last_state_ns is None else
            last_state_ns + int(sup.params.stale_timeout_s * NS) + 1)
        switches = len(plant.transitions)
        world.advance(t_ns * 1e-9, applied_speeds, mixer.actual_rows,  # type: ignore[arg-type]
                      (t_next - t_ns) * 1e-9)
        t_ns = t_next
        if len(plant.transitions) > switches:
            for _, what in plant.transitions[switches:]:
                log.events.append((t_ns, 'error' if what == 'vehicle crashed' else 'info',
                                   f'plant: {what}'))
            if plant.crashed:
                log.crashed = log.diverged = True
                break
        if scenario.stop_box_m is not None and left_box(
                plant.state.position, plant.state.velocity, start, scenario.stop_box_m):
            log.diverged = True
            break
        if progress is not None and t_ns >= next_report:
            progress(t_ns / duration_ns)
            next_report += report_every
    log.wall_time_s = time.perf_counter() - wall0
    log.frames_lost = mocap.frames_lost
    if sortie is not None:
        log.sortie_failed = sortie.failed if sortie.finished else \
            f'not landed within the time limit ({duration_ns / NS:g} s)'
    return log


def _record(log: SimLog, t_ns: int, plant: Plant, est_out: EstimatorOutput, goal: object,
            cmd: ControlStep, rotor: MixerOutput, mixer: Mixer, failsafe: bool) -> None:
    truth = plant.state
    rot = truth.rotation
    est = est_out.state
    log.stamp_ns.append(t_ns)
    log.est_stamp_ns.append(est_out.stamp_ns)
    log.position_m.append(truth.position)
    log.velocity_m_s.append(truth.velocity)
    log.swing_rad.append(truth.swing)
    log.swing_rate_rad_s.append(truth.swing_rate)
    log.rotation.append(rot)
    log.angular_velocity_rad_s.append(truth.angular_velocity)
    log.payload_position_m.append(plant.payload_position)
    log.est_position_m.append(est.position)
    log.est_velocity_m_s.append(est.velocity)
    log.est_swing_rad.append(est.swing)
    log.est_swing_rate_rad_s.append(est.swing_rate)
    log.goal_m.append(np.array(goal, dtype=float))
    log.thrust_n.append(cmd.thrust_n)
    log.torque_nm.append(np.array(cmd.torque_nm))
    log.rotation_desired.append(vec3.matrix(cmd.rotation_desired))
    log.angular_velocity_desired_rad_s.append(np.array(cmd.angular_velocity_desired))
    log.virtual_goal_m.append(np.array(cmd.virtual_goal_m))
    log.force_hat_n.append(np.array(cmd.force_disturbance_hat_n))
    log.torque_hat_nm.append(np.array(cmd.torque_disturbance_hat_nm))
    force_true, torque_true = true_disturbance(rotor, rot)
    log.force_true_n.append(force_true)
    log.torque_true_nm.append(torque_true)
    log.motor_speeds_rad_s.append(rotor.motor_speeds_rad_s)
    log.zeta_f.append(mixer.zeta_f.copy())
    log.failsafe.append(failsafe)
