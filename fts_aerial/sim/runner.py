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
phases in front of the supervisor and the sortie plan, in the loop itself as the campaign
kernel does; :class:`LogHooks` logs them.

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
from fts_aerial.core.fence import FENCE_INSIDE
from fts_aerial.core.flight import (ACCEPTED, ACTION_DAMAGE, ACTION_GOAL, ACTION_LAND,
                                    ACTION_TAKEOFF, FlightMemory, Phase, SortieMemory,
                                    command_events, phase_of, sortie_failure_text,
                                    sortie_memory, update_events)
from fts_aerial.core.metrics import Crash
from fts_aerial.core.plant import EVENTS, PlantState, StateFloats, payload_state
from fts_aerial.core.so3 import rot_z
from fts_aerial.core.supervisor import Supervisor, state_events, tick_events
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
    sortie's: the loop flies its phases in front of the supervisor and its plan (take-off, the
    goal in the mission, the damage in flight, landing; the run ends a second after landing),
    as the kernel does; here they are only logged: the phases as they began, the phases' and
    the plan's log lines (:func:`~fts_aerial.core.flight.update_events`,
    :func:`~fts_aerial.core.flight.command_events`, the supervisor's goal line) and why the
    sortie failed.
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
        self.progress_fn = progress
        self.duration_ns = int(args.duration_ns)
        self.report_every = max(1, self.duration_ns // 20)
        self.next_report = self.report_every
        self.est: StateFloats | None = None  # the last accepted estimate, and its stamp [ns]
        self.est_stamp_ns = 0
        self.sortie = args.control.sortie
        self.sortie_memory: SortieMemory = sortie_memory(self.sortie.plan)
        self.sortie_answer = ''  # a refused landing's answer
        self.sup.set_goal(self.goal)  # its log line, at t = 0 (the loop has the same verdict)
        if self.sortie.on:  # the phases give the setpoints; the goal comes in the mission
            log.phases.append((0, Phase.IDLE.value))
        #: the loop's arguments
        self.args = args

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

    def before_state(self, t_ns: int, stamp_ns: int, est: StateFloats) -> None:
        """A state comes to the supervisor: the log's estimate from now on."""
        self.t_ns = t_ns
        self.est, self.est_stamp_ns = est, int(stamp_ns)

    def _flight_event(self, level: str, text: str) -> None:
        self.log.events.append((self.t_ns, level, f'flight: {text}'))

    def flight_update(self, t_ns: int, code: int, was: FlightMemory, now: FlightMemory
                      ) -> None:
        """The log lines of the sortie's phases' control period (``code``: its ``UPDATE_*``)."""
        so = self.sortie
        for level, text in update_events(code, was, now, so.flight, so.fence_min_m,
                                         so.fence_max_m):
            self._flight_event(level, text)

    def sortie_action(self, t_ns: int, action: int, inside: int, code: int, was: FlightMemory,
                      now: FlightMemory) -> None:
        """The log lines of the sortie plan's ``action`` (``ACTION_*``), done with ``code``.

        ``inside`` the fence's verdict on the goal of ``ACTION_GOAL``.
        """
        fs, t_s = self.sortie.flight, t_ns * 1e-9
        if action == ACTION_TAKEOFF:
            for level, text in command_events('takeoff', code, was, now, fs, t_s,
                                              fs.takeoff_height_m):
                self._flight_event(level, text)
        elif action == ACTION_GOAL:
            self.sup.set_goal(self.goal)  # its log line (the fence's verdict, as the loop's)
            if inside == FENCE_INSIDE:
                for level, text in command_events('goal', code, was, now, fs):
                    self._flight_event(level, text)
        elif action == ACTION_DAMAGE:
            fractions = list(self.scenario.sortie.rotor_damage)  # type: ignore[union-attr]
            for rotor, fraction in enumerate(fractions, start=1):
                if fraction > 0.0:
                    self.mixer.set_damage(rotor, fraction)
            self.log.events.append((t_ns, 'info', f'sortie: rotor damage {fractions}'))
        elif action == ACTION_LAND:
            events = command_events('land', code, was, now, fs)
            for level, text in events:
                self._flight_event(level, text)
            if code != ACCEPTED:
                self.sortie_answer = events[0][1]

    def sortie_state(self, t_ns: int, now: FlightMemory, plan: SortieMemory) -> None:
        """After the sortie's period: the phase as it began, and where the plan is."""
        phase = phase_of(now.phase).value
        if phase != self.log.phases[-1][1]:
            self.log.phases.append((t_ns, phase))
        self.sortie_memory = plan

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
        if self.sortie.on:
            plan = self.sortie_memory
            log.sortie_failed = sortie_failure_text(plan, self.sortie.plan, self.sortie_answer) \
                if plan.finished else \
                f'not landed within the time limit ({self.duration_ns / NS:g} s)'
