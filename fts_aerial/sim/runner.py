"""Offline closed loop: :func:`run_closed_loop`, the flight fts-sim flies and logs.

The loop is the core's :func:`~fts_aerial.core.closed_loop.fly_closed_loop`, the one the
campaign's kernel compiles, run interpreted: plant at 1 kHz (RK4 substeps of 1 ms) in the
world's effects, the world model of :mod:`fts_aerial.core.world` (mocap with noise, latency,
dropouts, occlusions and frame loss; the IMU; the damage events), the estimator the live node
uses, the controller behind the supervision the live node's
:class:`~fts_aerial.core.supervisor.Supervisor` wraps (take-over, decimation, resync, the
stale-state failsafe) on each delivered state, zero-order hold, the damaged mixer. With
``scenario.attitude_loop`` the commands reach the mixer through the autopilot model of
:mod:`fts_aerial.core.autopilot` (tilt clamp, thrust model, attitude and rate loops at the
autopilot's rate), as through the MAVLink chain. A scenario with a ``sortie`` flies the flight
phases in front of the supervisor (:class:`LogHooks`).

All times are int nanoseconds on one grid so that logs, bags and metrics line up exactly.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from fts_aerial.core import vec3
from fts_aerial.core.closed_loop import (STATUS_CRASHED, STATUS_LEFT_BOX, STATUS_NON_FINITE,
                                         LoopArgs, fly_closed_loop, pack)
from fts_aerial.core.controllers import ControlStep, GeometricController, make_controller
from fts_aerial.core.estimator import SWING_LOST
from fts_aerial.core.flight import (FlightCommand, FlightPhases, SortieAction, SortieSequencer,
                                    cut_thrust_step, supervise_phase)
from fts_aerial.core.metrics import Crash
from fts_aerial.core.plant import EVENTS, PlantState, StateFloats, payload_state
from fts_aerial.core.so3 import rot_z
from fts_aerial.core.supervisor import Supervisor, SupervisorMemory, state_events, tick_events
from fts_aerial.core.timing import NS
from fts_aerial.core.vec3 import Vec3
from fts_aerial.core.world import MocapFrame
from fts_aerial.core.scenario import Scenario

__all__ = ['SimLog', 'run_closed_loop', 'initial_state', 'MocapSample', 'LogHooks']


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
    on a crash; ``crashed`` whether the vehicle hit the floor too fast or too tilted, and
    ``crash`` when and how fast (its velocity as it met the floor; None without a crash).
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
    crash: Crash | None = None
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
        controller: a name (``proposed``, ``pd_ftdo``, ``ec``) or a controller object (its
            settings; the loop keeps its own memory).
        duration_s: overrides the scenario's duration.
        keep_mocap: also keep every delivered mocap frame and IMU report (for bag writing).
        progress: called now and then with the fraction done.

    The loop is :func:`~fts_aerial.core.closed_loop.fly_closed_loop`, interpreted, with
    :class:`LogHooks`. With ``scenario.stop_box_m`` the run stops early, ``log.diverged`` set,
    once the vehicle is farther than that from its initial position along an axis.

    Raises:
        FloatingPointError: the plant's state became non-finite.
    """
    veh = scenario.vehicle
    ctrl = controller if isinstance(controller, GeometricController) else \
        make_controller(controller, veh, scenario.gains)
    if scenario.supervisor is None:
        raise ValueError(f'scenario {scenario.name!r} has no supervision settings (load_scenario '
                         'reads them from its controller file)')
    if duration_s is not None:
        scenario = scenario.with_duration(duration_s)
    log = SimLog(scenario=scenario.name, controller=ctrl.name)
    hooks = LogHooks(scenario, ctrl, log, pack(scenario, ctrl, interpreted=True),
                     keep_mocap=keep_mocap, progress=progress)
    args = hooks.args
    wall0 = time.perf_counter()
    rows, status, frames_lost, touchdown = fly_closed_loop(*args, hooks)
    log.wall_time_s = time.perf_counter() - wall0
    if status == STATUS_NON_FINITE:
        raise FloatingPointError('plant state became non-finite')
    hooks.finish(args.out[:rows], status, frames_lost, touchdown)
    return log


class LogHooks:
    """What :func:`~fts_aerial.core.closed_loop.fly_closed_loop` tells the runner's log.

    The log's rows: the loop's recorded rows (:data:`~fts_aerial.core.closed_loop.ROW_FIELDS`,
    the campaign kernel's very columns) and the fields they do not hold. The supervisor's and
    the plant's log lines, the delivered frames and IMU reports (``keep_mocap``), and a
    sortie's flight phases in front of the supervisor, as the live controller flies them
    (:func:`~fts_aerial.core.flight.supervise_phase`), driven by the sortie plan as
    fts-bringup drives it (:class:`~fts_aerial.core.flight.SortieSequencer`: take-off, the
    goal in the mission, the damage in flight, landing); the run ends a second after landing.
    """

    def __init__(self, scenario: Scenario, ctrl: GeometricController, log: SimLog,
                 args: LoopArgs, *, keep_mocap: bool,
                 progress: Callable[[float], None] | None) -> None:
        self.scenario, self.log, self.keep = scenario, log, keep_mocap
        self.t_ns = 0
        veh = scenario.vehicle
        self.c = args.world.plant
        self.mixer = scenario.world.mixer(veh)  # its damage, for the log's zeta_f
        self.events = sorted(scenario.damage, key=lambda e: e.time_s)
        self.sup = Supervisor(ctrl, scenario.supervisor,  # type: ignore[arg-type]
                              on_event=lambda level, text: log.events.append(
                                  (self.t_ns, level, text)))
        self.goal = np.array(scenario.goal_m, dtype=float)
        goal_set = self.sup.set_goal(self.goal) is None  # its log line, at t = 0
        self.progress_fn = progress
        self.duration_ns = int(args.duration_ns)
        self.report_every = max(1, self.duration_ns // 20)
        self.next_report = self.report_every
        self.flight: FlightPhases | None = None
        self.sortie: SortieSequencer | None = None
        self.phase_cmd: FlightCommand | None = None
        self.est: StateFloats | None = None  # the last accepted estimate, and its stamp [ns]
        self.est_stamp_ns = 0
        if scenario.sortie is not None and scenario.flight is not None:
            self.flight = FlightPhases(scenario.flight, cable_length_m=veh.cable_length_m,
                                       max_height_m=scenario.supervisor.fence_max_m[2],
                                       on_event=lambda level, text: log.events.append(
                                           (self.t_ns, level, f'flight: {text}')))
            self.sortie = SortieSequencer(scenario.sortie, damage=True, disarm=False)
            self.sup.goal = None  # the phases give the setpoints, the goal comes in the mission
            goal_set = False
            log.phases.append((0, self.flight.phase.value))
        #: the loop's arguments, with the goal as the supervisor took it
        self.args = args._replace(control=args.control._replace(goal_set=goal_set))

    # the loop's hooks -----------------------------------------------------------------------
    def damage(self, t_ns: int, k: int) -> None:
        """Damage event ``k`` is applied (0: the rotors as they are at t = 0)."""
        if k > 0:
            event = self.events[k - 1]
            self.mixer.set_damage(event.rotor, event.fraction)

    def imu(self, t_ns: int, k: int, omega: Vec3, specific_force: Vec3) -> None:
        """The flight controller's report ``k`` (kept with ``keep_mocap``)."""
        if self.keep:
            self.log.imu.append((t_ns, np.array(omega), np.array(specific_force)))

    def frame(self, stamp_ns: int, p: Vec3, q: tuple, payload: Vec3, has_payload: bool
              ) -> None:
        """A mocap frame delivered (kept with ``keep_mocap``)."""
        if self.keep:
            self.log.mocap.append(MocapFrame(int(stamp_ns), np.array(p), np.array(q),
                                             np.array(payload) if has_payload else None))

    def before_state(self, t_ns: int, stamp_ns: int, sm: SupervisorMemory,
                     cable_m: float, est: StateFloats, swing_status: int, goal: Vec3,
                     has_goal: bool,
                     cut: bool, flying: bool, actual: tuple
                     ) -> tuple[SupervisorMemory, Vec3, bool, bool, bool, tuple, bool]:
        """A sortie's phases and plan before the supervisor takes the state.

        Returns (memory, goal, has goal, cut thrust, flying, actual mixer rows, swing taken).
        """
        self.t_ns = t_ns
        self.est, self.est_stamp_ns = est, int(stamp_ns)  # the log's estimate from now on
        flight, sortie = self.flight, self.sortie
        if flight is None or sortie is None:
            return sm, goal, has_goal, cut, flying, actual, False
        t_s = t_ns * 1e-9
        sup = self.sup
        sup.memory = sm
        swing = None if swing_status == SWING_LOST else \
            (int(stamp_ns), est.swing, est.swing_rate)
        self.phase_cmd = supervise_phase(flight, sup, t_s, est, swing, cable_m, True)
        action = sortie.next(t_s, flight.phase)
        if action is not None:
            why: str | None = None
            if action is SortieAction.TAKEOFF:
                why = flight.takeoff(t_s)
            elif action is SortieAction.GOAL:
                why = sup.set_goal(self.goal)
                if why is None and sup.goal is not None:
                    why = flight.set_goal(sup.goal)
            elif action is SortieAction.DAMAGE:
                fractions = list(self.scenario.sortie.rotor_damage)  # type: ignore[union-attr]
                for rotor, fraction in enumerate(fractions, start=1):
                    if fraction > 0.0:
                        self.mixer.set_damage(rotor, fraction)
                actual = tuple(float(v) for v in self.mixer.actual_rows)
                self.log.events.append((t_ns, 'info', f'sortie: rotor damage {fractions}'))
            elif action is SortieAction.LAND:
                why = flight.land(t_s)
            sortie.result(t_s, action, why is None, why or '')
            flying = not sortie.finished
        if flight.phase.value != self.log.phases[-1][1]:
            self.log.phases.append((t_ns, flight.phase.value))
        g = sup.goal
        return (sup.memory, vec3.vec(g) if g is not None else vec3.ZERO, g is not None,
                self.phase_cmd.cut_thrust, flying, actual, True)

    def cut_command(self, est: StateFloats) -> ControlStep:
        """The level zero-thrust command of a phase that cuts the thrust."""
        assert self.phase_cmd is not None
        return cut_thrust_step(est, self.phase_cmd)

    def state_event(self, t_ns: int, code: int, was_mode: int, resuming: bool) -> None:
        """The supervisor's log lines of a state step."""
        for level, text in state_events(code, was_mode, resuming):
            self.log.events.append((t_ns, level, text))

    def tick_event(self, t_ns: int, code: int, was_mode: int, stale_for_s: float) -> None:
        """The supervisor's log lines of a watchdog tick."""
        for level, text in tick_events(code, was_mode, stale_for_s):
            self.log.events.append((t_ns, level, text))

    def record(self, t_ns: int, y: tuple, w: tuple, cmd: ControlStep) -> None:
        """The fields of a log row that the loop's recorded row does not hold.

        The estimate is the last one accepted (a failsafe's row: from before the gap).
        """
        log, est = self.log, self.est
        log.stamp_ns.append(int(t_ns))
        log.est_stamp_ns.append(self.est_stamp_ns)
        log.velocity_m_s.append(np.array(y[3:6]))
        log.swing_rate_rad_s.append(np.array(y[8:10]))
        log.rotation.append(vec3.matrix(vec3.quat_to_rot((y[10], y[11], y[12], y[13]))))
        log.angular_velocity_rad_s.append(np.array(y[14:17]))
        log.payload_position_m.append(np.array(payload_state(self.c, y, w)[0]))
        log.est_position_m.append(np.array(est.position))
        log.est_velocity_m_s.append(np.array(est.velocity))
        log.est_swing_rad.append(np.array(est.swing))
        log.est_swing_rate_rad_s.append(np.array(est.swing_rate))
        log.thrust_n.append(float(cmd.thrust_n))
        log.torque_nm.append(np.array(cmd.torque_nm))
        log.rotation_desired.append(vec3.matrix(cmd.rotation_desired))
        log.angular_velocity_desired_rad_s.append(np.array(cmd.angular_velocity_desired))
        log.virtual_goal_m.append(np.array(cmd.virtual_goal_m))
        log.zeta_f.append(self.mixer.zeta_f.copy())

    def world_events(self, t_ns: int, events: int) -> None:
        """The plant's switches (cable slack or taut, touchdowns, a crash) as log lines."""
        for bit, name in EVENTS:
            if events & bit:
                self.log.events.append((t_ns, 'error' if name == 'vehicle crashed' else 'info',
                                        f'plant: {name}'))

    def progress(self, t_ns: int) -> None:
        """Tell ``progress`` the fraction done, now and then."""
        self.t_ns = t_ns
        if self.progress_fn is not None and t_ns >= self.next_report:
            self.progress_fn(t_ns / self.duration_ns)
            self.next_report += self.report_every

    # after the loop --------------------------------------------------------------------------
    def finish(self, rows: np.ndarray, status: int, frames_lost: int,
               touchdown: tuple = (-1, 0.0, 0.0, 0.0)) -> None:
        """Take the loop's recorded rows and how it ended (``touchdown``: the loop's)."""
        log = self.log
        log.position_m = list(rows[:, 1:4])
        log.goal_m = list(rows[:, 4:7])
        log.swing_rad = list(rows[:, 7:9])
        log.motor_speeds_rad_s = list(rows[:, 9:13])
        log.force_hat_n = list(rows[:, 13:16])
        log.force_true_n = list(rows[:, 16:19])
        log.torque_hat_nm = list(rows[:, 19:22])
        log.torque_true_nm = list(rows[:, 22:25])
        log.failsafe = [bool(v) for v in rows[:, 25]]
        log.frames_lost = int(frames_lost)
        log.crashed = status == STATUS_CRASHED
        log.crash = Crash.at(*touchdown) if log.crashed else None
        log.diverged = status in (STATUS_CRASHED, STATUS_LEFT_BOX)
        if self.sortie is not None:
            log.sortie_failed = self.sortie.failed if self.sortie.finished else \
                f'not landed within the time limit ({self.duration_ns / NS:g} s)'
