"""``plant`` node: the simulated vehicle, in wall-clock time or driving simulated time.

It flies the world of :mod:`fts_aerial.core.world_loop` (the steps the offline loop flies):
the plant (2)-(8) in the world's effects, the damage events, the mocap frames
(``/mocap/quad/pose``, ``/mocap/payload/pose``: noise, latency, dropouts, payload occlusions,
frame loss), the flight controller's IMU (``/fts/imu``; with the MAVLink input the emulated PX4
sends it as ATTITUDE_QUATERNION and HIGHRES_IMU and the bridge publishes ``/fts/imu``) and the
ground truth (``/sim/truth/...``, ``/sim/rotor_health``, ``/sim/motor_speeds``). Commands come
from ``/fts/cmd`` (thrust and torque through the nominal mixer to the damaged rotors) or, with
``input: mavlink``, from the emulated PX4's attitude loop on the setpoints its link decodes.
The node keeps the threads, the timers and the publishing; the world's timing (the command
queue, the damage schedule, the autopilot's periods, the accelerometer's mean, the stop box,
the floor) is the core's.

Before its flight the vehicle rests where it starts and is seen as its first instant sees it
(:meth:`~fts_aerial.core.world_loop.WorldRun.at_rest`), once a frame period, until the first
command (``input: ros``) or until the emulated PX4 is armed and in OFFBOARD (``mavlink``):
that instant is t = 0 of the scenario (its damage times count from it).

``clock`` (default ``wall``):

- ``wall``: the flight runs in real time. Frames sit on an exact grid of the mocap period
  from take-off; each is computed ``frame_lead_s`` ahead of its instant (with the commands
  known then; a command acts from the instant it arrived, or at once where the simulation is
  already past it) and released at its instant, the last ``frame_spin_s`` of the wait
  polling the clock (a sleep ends 0.1-0.5 ms late on a virtual machine); a frame's ground
  truth leaves 1 ms after the command that answers it (or before the next frame).
- ``sim``: the plant drives simulated time in lockstep (:mod:`fts_aerial.core.lockstep`). Its
  own clock is the simulated one (starting at 1 s: 0 means "no clock yet" to a ROS 2 node), it
  publishes ``/clock`` at each instant something happens, waits until every node of
  ``lockstep.nodes`` has taken that time, publishes what the world gives then, waits until
  the graph has answered (the commands of that instant are in), then moves on. So a flight is
  a function of its scenario and seed, as fast as the graph answers (``lockstep.pace``: at most
  that many times real time; before take-off always real time). A node that does not answer
  within ``lockstep.timeout_s`` of the wall clock is named in the log and the plant stops with
  exit code 3; an observer (``lockstep.observers``, the recorder) that falls more than
  ``lockstep.observer_lag_s`` of simulated time behind holds the flight until it catches up.
  With ``flight_duration_s`` the flight ends there (``flight_over`` in /diagnostics), as it
  ends on a crash or out of the stop box.

Blade damage comes from the scenario's events and can be set at runtime: ``rotor_damage`` =
four fractions Delta H / H, e.g. ``ros2 param set /fts/plant rotor_damage "[0.3, 0.0, 0.0,
0.0]"`` (taken at the next instant).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Callable, Sequence

import numpy as np
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.clock_type import ClockType
from rclpy.node import Node
from rclpy.time import Time
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState, MultiDOFJointState
from std_msgs.msg import Float64MultiArray

from fts_aerial.core import vec3
from fts_aerial.core.lockstep import Ledger
from fts_aerial.core.node_params import NodeParameters
from fts_aerial.core.params import Fields, ParamsError, VehicleParams, vehicle_from_mapping
from fts_aerial.core.plant import CABLE_MODES, EVENTS, VEHICLE_MODES, StateFloats, payload_state
from fts_aerial.core.scenario import FLIGHT_KEYS, WorldSpec, world_from_fields
from fts_aerial.core.timing import NS
from fts_aerial.core.world_loop import (STATUS_CRASHED, STATUS_LEFT_BOX, STATUS_OK, FrameOut,
                                        ImuReport, WorldRun, mix_disturbance)
from fts_aerial.nodes.clock import now_ns, poll_for
from fts_aerial.nodes.diagnostics import Diagnostics, RateMeter, WindowStats
from fts_aerial.nodes.entry import opened, run
from fts_aerial.nodes.lockstep import LOCKSTEP_TOPIC, PublishCounts
from fts_aerial.nodes.params import declare, node_parameters
from fts_aerial.nodes.qos import topic_qos
from fts_aerial.nodes.trace import StageTrace
from msg_adapters import cdr, ros
from msg_adapters.mavlink import ThrustKind

__all__ = ['PlantNode', 'PlantConfig', 'PlantInput', 'ClockKind', 'LockstepSettings',
           'plant_config', 'main', 'EXIT_NO_ANSWER', 'SIM_START_NS']

#: a frame's ground truth is published this long after its command arrived (wall clock) [s]
TRUTH_DELAY_S = 0.001
#: the simulated clock's start [ns]: 0 means "no clock yet" to a ROS 2 node
SIM_START_NS = NS
#: the plant's exit code when a node stopped answering in lockstep
EXIT_NO_ANSWER = 3
#: while waiting for the graph, /clock goes out again this often [s] (a lost sample)
CLOCK_AGAIN_S = 0.25
#: how long a node of lockstep.nodes may take to send its first report (wall clock) [s]
STARTUP_S = 60.0
#: at rest, how long the plant waits for a message to be taken before it takes it for lost
#: before discovery settled (sent before its taker had found the sender) [s]
SETTLE_S = 0.5


class PlantInput(StrEnum):
    """Where the plant takes its commands from."""

    ROS = 'ros'  # /fts/cmd
    MAVLINK = 'mavlink'  # SET_ATTITUDE_TARGET through the emulated PX4


class ClockKind(StrEnum):
    """Whose time the flight runs on (the plant's ``clock``)."""

    WALL = 'wall'  #: real time: the system clock
    SIM = 'sim'  #: simulated time, which the plant drives in lockstep with the graph


@dataclass(frozen=True)
class EmulatorSettings:
    """The emulated PX4 of the ``mavlink`` input (``mavlink.*``; all have defaults)."""

    url: str = 'udpin:127.0.0.1:14580'
    system_id: int = 1
    thrust_model: str = 'hover'
    hover_throttle: float = 0.5
    loss_timeout_s: float = 1.0
    failsafe_descent_fraction: float = 0.1
    autopilot_rate_hz: float = 500.0
    signing_key_file: str = ''
    battery_voltage_v: float = 16.0  # a 4S LiPo at 4.0 V a cell, as SYS_STATUS reports it
    battery_remaining_pct: float = 85.0


@dataclass(frozen=True)
class LockstepSettings:
    """Lockstep's knobs (``lockstep.*``), read with ``clock: sim``.

    ``nodes``: the nodes that must answer every instant (fully qualified names);
    ``observers``: nodes that may fall behind by ``observer_lag_s`` of simulated time [s];
    ``timeout_s``: how long a node may take to answer, wall clock [s]; ``pace``: at most this
    many times real time after take-off (0: as fast as the graph answers);
    ``rest_from_goal``: the vehicle is seen only once /fts/controller has taken its goal (the
    clock runs meanwhile), so its rest before the first command is fts-sim's, the same every
    time (a flight that starts on its goal; a sortie or OFFBOARD starts when its operator says).
    """

    nodes: tuple[str, ...] = ('/fts/estimator', '/fts/controller')
    observers: tuple[str, ...] = ('/fts/recorder',)
    timeout_s: float = 10.0
    pace: float = 0.0
    observer_lag_s: float = 1.0
    rest_from_goal: bool = False


@dataclass(frozen=True)
class PlantConfig:
    """The plant node's parameters: the vehicle, the scenario's world, the knobs."""

    vehicle: VehicleParams
    world: WorldSpec
    input: PlantInput = PlantInput.ROS
    frame_lead_s: float = 0.0015
    frame_spin_s: float = 0.0003
    mavlink: EmulatorSettings = EmulatorSettings()
    clock: ClockKind = ClockKind.WALL
    lockstep: LockstepSettings = LockstepSettings()
    flight_duration_s: float = 0.0
    source: str = ''


def _names(f: Fields, key: str) -> tuple[str, ...]:
    value = f.raw(key)
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ParamsError(f.source, f.key(key), f'expected a list of node names, got {value!r}')
    names = tuple(v for v in value if v)
    bad = [v for v in names if not v.startswith('/')]
    if bad:
        raise ParamsError(f.source, f.key(key), f'{bad[0]!r}: a node is named fully, '
                          'e.g. /fts/controller')
    return names


def _lockstep(f: Fields) -> LockstepSettings:
    d = LockstepSettings()
    out = LockstepSettings(
        nodes=_names(f, 'nodes') if f.has('nodes') else d.nodes,
        observers=_names(f, 'observers') if f.has('observers') else d.observers,
        timeout_s=f.number('timeout_s', minimum=0.5, maximum=600.0) if f.has('timeout_s')
        else d.timeout_s,
        pace=f.number('pace', minimum=0.0, maximum=1000.0) if f.has('pace') else d.pace,
        observer_lag_s=f.number('observer_lag_s', minimum=0.05, maximum=60.0)
        if f.has('observer_lag_s') else d.observer_lag_s,
        rest_from_goal=f.boolean('rest_from_goal') if f.has('rest_from_goal')
        else d.rest_from_goal)
    f.finish()
    return out


def plant_config(params: NodeParameters) -> PlantConfig:
    """Build the plant's configuration (strict: ParamsError names the files and the key).

    Required: ``vehicle.*`` and the scenario's world keys (``scenario.initial_position_m``,
    ``initial_yaw_rad``, ``damage``, ``mocap``:
    :func:`fts_aerial.core.scenario.world_from_fields`); the knobs ``input`` (ros or
    mavlink), ``frame_lead_s``, ``frame_spin_s``, ``mavlink.*``, ``clock`` (wall or sim),
    ``lockstep.*`` and ``flight_duration_s`` have the defaults of :class:`PlantConfig`,
    :class:`EmulatorSettings` and :class:`LockstepSettings`. With ``clock: sim`` the plant
    drives the clock: ``use_sim_time`` must not be set.
    """
    source = params.source
    vehicle = vehicle_from_mapping(params.section('vehicle'), source)
    sf = Fields(params.section('scenario'), source, 'scenario.')
    for key in FLIGHT_KEYS:  # the flight's, not the world's: fts-sim reads them
        if sf.has(key):
            sf.raw(key)
    world = world_from_fields(sf, vehicle)
    sf.finish()
    try:
        world.plant(vehicle)
    except ValueError as exc:
        raise ParamsError(source, 'scenario', f'initial state: {exc}') from None
    f = params.fields(('input', 'frame_lead_s', 'frame_spin_s', 'mavlink', 'rotor_damage',
                       'clock', 'lockstep', 'flight_duration_s'))
    kind = f.string('input', tuple(i.value for i in PlantInput)) if f.has('input') else 'ros'
    lead = f.number('frame_lead_s', minimum=0.0, maximum=0.005) if f.has('frame_lead_s') \
        else PlantConfig.frame_lead_s
    spin = f.number('frame_spin_s', minimum=0.0, maximum=0.002) if f.has('frame_spin_s') \
        else PlantConfig.frame_spin_s
    if lead * world.mocap.rate_hz >= 0.5:
        raise ParamsError(source, 'frame_lead_s', 'must be below half the mocap period')
    clock = ClockKind(f.string('clock', tuple(c.value for c in ClockKind))) \
        if f.has('clock') else ClockKind.WALL
    if clock is ClockKind.SIM and params.use_sim_time:
        raise ParamsError(source, 'use_sim_time', 'the plant drives the clock with clock: sim '
                          '(it publishes /clock): leave use_sim_time out for it')
    lockstep = _lockstep(f.sub('lockstep')) if f.has('lockstep') else LockstepSettings()
    duration = f.number('flight_duration_s', minimum=0.0) if f.has('flight_duration_s') \
        else 0.0
    mavlink = EmulatorSettings()
    if f.has('mavlink'):
        m = f.sub('mavlink')
        d = EmulatorSettings()

        def integer(name: str, lo: int, hi: int, default: int) -> int:
            if not m.has(name):
                return default
            value = m.raw(name)
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise ParamsError(source, m.key(name), f'expected an integer in {lo}..{hi}, '
                                  f'got {value!r}')
            return value
        mavlink = EmulatorSettings(
            url=m.string('url') if m.has('url') else d.url,
            system_id=integer('system_id', 1, 255, d.system_id),
            thrust_model=m.string('thrust_model', tuple(k.value for k in ThrustKind))
            if m.has('thrust_model') else d.thrust_model,
            hover_throttle=m.number('hover_throttle', minimum=0.05, maximum=0.95)
            if m.has('hover_throttle') else d.hover_throttle,
            loss_timeout_s=m.number('loss_timeout_s', minimum=0.05, maximum=10.0)
            if m.has('loss_timeout_s') else d.loss_timeout_s,
            failsafe_descent_fraction=m.number('failsafe_descent_fraction', minimum=0.0,
                                               maximum=0.5)
            if m.has('failsafe_descent_fraction') else d.failsafe_descent_fraction,
            autopilot_rate_hz=m.number('autopilot_rate_hz', minimum=50.0, maximum=1000.0)
            if m.has('autopilot_rate_hz') else d.autopilot_rate_hz,
            signing_key_file=m.string('signing_key_file') if m.has('signing_key_file')
            else d.signing_key_file,
            battery_voltage_v=m.number('battery_voltage_v', minimum=0.0, maximum=60.0)
            if m.has('battery_voltage_v') else d.battery_voltage_v,
            battery_remaining_pct=m.number('battery_remaining_pct', minimum=0.0, maximum=100.0)
            if m.has('battery_remaining_pct') else d.battery_remaining_pct)
        m.finish()
    if f.has('rotor_damage'):
        f.raw('rotor_damage')  # a runtime parameter (checked when set)
    f.finish()
    params.finish()
    return PlantConfig(vehicle=vehicle, world=world, input=PlantInput(kind), frame_lead_s=lead,
                       frame_spin_s=spin, mavlink=mavlink, clock=clock, lockstep=lockstep,
                       flight_duration_s=duration, source=source)


class _Stop(Exception):
    """The node is shutting down: the driver ends."""


class _Inbox:
    """What the executor's callbacks hand the driver thread, under one condition."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.commands: deque[tuple[int, Any]] = deque()  # (arrival [ns, node clock], cmd)
        self.damage: deque[list[float]] = deque()  # rotor_damage requests
        self.cmd_rx = 0  # /fts/cmd messages taken (counted once handled)

    def notify(self) -> None:
        """Wake the driver."""
        with self.cond:
            self.cond.notify_all()


class PlantNode(Node):
    """The simulated vehicle with blade damage (module docstring)."""

    def __init__(self, args: Sequence[str] = ()) -> None:
        super().__init__('plant', namespace='/fts')
        cfg = plant_config(node_parameters(self, args))
        self.config = cfg
        self.vehicle = cfg.vehicle
        world = cfg.world
        self.mocap_model = world.mocap
        self.sim = cfg.clock is ClockKind.SIM
        mav = cfg.input is PlantInput.MAVLINK
        # the live ROS input has no attitude loop between /fts/cmd and the rotors (fts-sim's
        # attitude_loop models PX4's, which the emulated PX4 of the MAVLink input runs)
        self.run = WorldRun(self.vehicle, world,
                            autopilot_rate_hz=cfg.mavlink.autopilot_rate_hz if mav else None)
        self.mixer = world.mixer(self.vehicle)  # the damage, for rotor_health and the parameter
        self._events = sorted(world.damage, key=lambda e: e.time_s)
        self._rest_imu, self._rest_frame = self.run.at_rest()
        self.latency_ns = world.mocap.latency_ns
        self.frame_ns = world.mocap.period_ns
        self.imu_ns = self.run.settings.imu.period_ns
        self.lead_ns = int(NS * cfg.frame_lead_s)
        self.spin_ns = int(NS * cfg.frame_spin_s)
        self.trace = StageTrace('plant')
        declare(self, 'rotor_damage', [0.0, 0.0, 0.0, 0.0],
                'blade damage fraction Delta H / H of each rotor; set it to damage in flight')
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._inbox = _Inbox()
        self._start_ns: int | None = None  # the node clock at take-off [ns]
        self._takeoff_wall_ns = 0
        self.flight_over = ''  # why the flight ended ('' while it goes on)
        self.exit_code = 0
        self.frames = RateMeter(self._clock_s)
        self.cmds = RateMeter(self._clock_s)
        self.rejected_cmds = 0
        self.damage_log: list[dict[str, Any]] = []
        self._release_late_ms = WindowStats()  # release time - frame instant (wall clock)
        self.frames_late = 0  # wall clock: frames not sent, their instant long past
        self._truth_out: list[tuple[Any, Any]] = []  # (publisher, payload) of the last frame
        self._truth_due_wall_ns: int | None = None
        self._waited_s = 0.0  # lockstep: wall time spent waiting for the graph
        self._status_told = STATUS_OK
        q = topic_qos
        self._quad_pub = self.create_publisher(PoseStamped, '/mocap/quad/pose',
                                               q('/mocap/quad/pose'))
        self._payload_pub = self.create_publisher(PoseStamped, '/mocap/payload/pose',
                                                  q('/mocap/payload/pose'))
        # with the MAVLink input the emulated PX4 reports its attitude over MAVLink and the
        # bridge is /fts/imu's one publisher, as with a real vehicle
        self._imu_pub = self.create_publisher(Imu, '/fts/imu', q('/fts/imu')) if not mav \
            else None
        self._odom_pub = self.create_publisher(Odometry, '/sim/truth/odom', q('/sim/truth/odom'))
        self._swing_pub = self.create_publisher(JointState, '/sim/truth/swing',
                                                q('/sim/truth/swing'))
        self._force_pub = self.create_publisher(Vector3Stamped, '/sim/truth/disturbance/force',
                                                q('/sim/truth/disturbance/force'))
        self._torque_pub = self.create_publisher(Vector3Stamped, '/sim/truth/disturbance/torque',
                                                 q('/sim/truth/disturbance/torque'))
        self._health_pub = self.create_publisher(Float64MultiArray, '/sim/rotor_health',
                                                 q('/sim/rotor_health'))
        self._speed_pub = self.create_publisher(Float64MultiArray, '/sim/motor_speeds',
                                                q('/sim/motor_speeds'))
        self._clock_pub = self.create_publisher(Clock, '/clock', q('/clock')) if self.sim \
            else None
        self.px4: Any = None
        if not mav:
            self.create_subscription(MultiDOFJointState, '/fts/cmd', self._on_cmd,
                                     q('/fts/cmd'), raw=True)
        else:
            self._setup_mavlink(cfg)
        self._ledger = Ledger(cfg.lockstep.nodes)
        self._counts = PublishCounts(self)
        if self.sim:
            self.create_subscription(DiagnosticStatus, LOCKSTEP_TOPIC, self._on_report,
                                     q(LOCKSTEP_TOPIC), raw=True)
            clock = self.get_clock()
            clock._set_ros_time_is_active(True)  # rclpy's own switch (TimeSource calls it)
            self._set_clock(SIM_START_NS)
        self._counts.count()
        self._closing = False
        self._driver = threading.Thread(target=self._drive, name='plant-driver', daemon=True)
        self._diag = Diagnostics(self, self._diagnostics)
        if self.px4 is not None and not self.sim:
            self.create_timer(1.0, self.px4.send_heartbeat)
        mc = world.mocap
        self.get_logger().info(
            f'plant at {list(world.initial_position_m)} m, mocap {mc.rate_hz:.0f} Hz, noise '
            f'{mc.position_noise_std_m * 1e3:.2f} mm / '
            f'{np.degrees(mc.orientation_noise_std_rad):.3f} deg, latency '
            f'{mc.latency_s * 1e3:.1f} ms, {len(mc.dropouts_s)} dropouts, '
            f'{len(mc.payload_occlusions_s)} payload occlusions, frame loss '
            f'{mc.dropout_probability:.1%}, {len(world.damage)} damage events; '
            f'{world.effects.describe()}; clock {cfg.clock}'
            + (f' (lockstep with {", ".join(cfg.lockstep.nodes) or "no node"})' if self.sim
               else '') + '; waiting for the '
            + ('first /fts/cmd' if not mav else 'vehicle to be armed and in OFFBOARD'))

    # set-up -------------------------------------------------------------------------------------
    def _setup_mavlink(self, cfg: PlantConfig) -> None:
        from fts_aerial.sim.px4_emulator import Px4Emulator
        from msg_adapters.mavlink import ThrustModel
        m = cfg.mavlink
        try:
            model = ThrustModel(m.thrust_model, self.vehicle.hover_thrust_n, m.hover_throttle,
                                self.vehicle.max_thrust_n)
        except ValueError as exc:
            raise ParamsError(cfg.source, 'mavlink.thrust_model', str(exc)) from exc
        self.failsafe_descent = m.failsafe_descent_fraction
        self.px4 = Px4Emulator(m.url, model, system_id=m.system_id,
                               loss_timeout_s=m.loss_timeout_s,
                               battery_voltage_v=m.battery_voltage_v,
                               battery_remaining_pct=m.battery_remaining_pct,
                               signing_key_file=m.signing_key_file or None,
                               logger=self.get_logger(), source=cfg.source,
                               url_key='mavlink.url', key_file_key='mavlink.signing_key_file',
                               clock_ns=lambda: now_ns(self))
        self.px4.link.on_received = self._inbox.notify
        self._next_heartbeat_ns = 0

    def open(self) -> 'PlantNode':
        """Open the emulated PX4's link (MAVLink input) and start the driver; returns the node."""
        if self.px4 is not None:
            self.px4.open()  # the link's socket and receive thread (closed in close())
            m = self.config.mavlink
            self.get_logger().info(f'MAVLink input on {m.url} (system {m.system_id}), thrust '
                                   f'model {m.thrust_model}')
        self.context.on_shutdown(self._on_shutdown)
        self._driver.start()
        return self

    def close(self) -> None:
        """Stop the driver and close the MAVLink link."""
        self._on_shutdown()
        if self._driver.ident is not None:
            self._driver.join(timeout=5.0)
        if self.px4 is not None:
            self.px4.close()

    def _on_shutdown(self) -> None:
        self._closing = True
        self._truth_out = []  # a frame's truth after a stale command: not for the bag
        self._inbox.notify()

    # inputs (executor thread) -------------------------------------------------------------------
    def _on_cmd(self, data: bytes) -> None:
        try:
            try:
                cmd = cdr.cmd_floats_from_cdr(data)
            except ros.AdapterError as exc:
                self.rejected_cmds += 1
                self.get_logger().warning(f'/fts/cmd rejected: {exc}')
                return
            if not cmd.is_finite():
                self.rejected_cmds += 1
                self.get_logger().warning('/fts/cmd with a non-finite field rejected')
                return
            self.trace.mark('cmd_rx', cmd.stamp_ns)
            self.cmds.tick()
            with self._inbox.cond:
                self._inbox.commands.append((now_ns(self), cmd))
        finally:
            with self._inbox.cond:
                self._inbox.cmd_rx += 1  # handled (the lockstep count of what was taken)
                self._inbox.cond.notify_all()

    def _on_report(self, data: bytes) -> None:
        try:
            report = cdr.lockstep_report_from_cdr(data)
        except ros.AdapterError as exc:
            self.get_logger().warning(f'{LOCKSTEP_TOPIC}: {exc}', throttle_duration_sec=5)
            return
        with self._inbox.cond:
            if self._ledger.take(report):
                self._inbox.cond.notify_all()

    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        for p in params:
            if p.name == 'rotor_damage':
                values = list(p.value) if p.value is not None else []
                if len(values) != 4 or not all(isinstance(v, float) and 0.0 <= v < 1.0
                                               for v in values):
                    return SetParametersResult(successful=False,
                                               reason='rotor_damage needs four fractions in '
                                               '[0, 1)')
                with self._inbox.cond:
                    self._inbox.damage.append(values)
                    self._inbox.cond.notify_all()
        return SetParametersResult(successful=True)

    # the clock ----------------------------------------------------------------------------------
    def _clock_s(self) -> float:
        return now_ns(self) * 1e-9

    def _set_clock(self, t_ns: int) -> None:
        """Simulated time: the plant's own clock (its timers, the emulated PX4) is ``t_ns``."""
        self.get_clock().set_ros_time_override(Time(nanoseconds=int(t_ns),
                                                    clock_type=ClockType.ROS_TIME))

    # the driver ---------------------------------------------------------------------------------
    def _drive(self) -> None:
        try:
            if self.sim:
                self._drive_lockstep()
            else:
                self._drive_wall()
        except _Stop:
            pass
        except Exception as exc:  # noqa: BLE001 -- told, and the node stops
            if not self._closing:
                self.get_logger().error(f'the simulation stopped: {type(exc).__name__}: {exc}')
                self.exit_code = 1
                self.context.try_shutdown()

    # -- lockstep
    def _drive_lockstep(self) -> None:
        t = SIM_START_NS
        if self.config.lockstep.rest_from_goal:
            t = self._before_the_goal(t)
        # at rest as fts-sim's vehicle waits (core.closed_loop._wait_at_rest): the IMU from
        # the rest's first instant on, each frame captured on its grid from then and delivered
        # its latency later, until the first command (or armed and in OFFBOARD)
        next_imu, next_frame = t, t + self.latency_ns
        # from the goal on (discovery has settled) every message of the rest is waited for:
        # the first command is taken at the instant it answers, as fts-sim's; else (the
        # flight starts when an operator arms, after the pre-flight check) only for every
        # node to take the time, at most at real-time pace; the counts start at take-off
        strict = self.config.lockstep.rest_from_goal
        while True:
            self._set_clock(t)
            imu = self._rest_imu if t == next_imu else None
            frame = self._rest_frame if t == next_frame else None
            self._instant(t, lambda: self._publish(t, imu, [frame] if frame else [],
                                                   rest=True), channels=strict,
                          settling=strict)
            commands = self._take_commands()
            if (self.px4 is None and commands) or (self.px4 is not None and self.px4.flying):
                break
            if t == next_imu:
                next_imu += self.imu_ns
            if t == next_frame:
                next_frame += self.frame_ns
            t_next = min(next_imu, next_frame)
            self._pace(t_next, 1.0, t)
            t = t_next
        if not strict:
            self._wait_answered(t, quiet_after_s=SETTLE_S)
            with self._inbox.cond:
                self._ledger.baseline(*self._counts_now())
        self._take_off(t, 'first command: flying' if self.px4 is None else
                       'armed and in OFFBOARD: flying')
        self._damage_events(self.run.take_off())
        first = True
        while True:
            run = self.run
            t = self._start_ns + run.t_ns
            self._set_clock(t)
            if first:
                applied, imu, frames = [], None, []  # instant 0 was seen at rest
            else:
                applied, imu, frames = run.begin()
            self._damage_events(applied)
            captured = run.t_ns == 0 or run.memory.mocap.next_ns != self._next_capture
            self._next_capture = run.memory.mocap.next_ns
            with self._inbox.cond:
                due_timer = self._ledger.next_timer_ns(t - 1) == t
            if not first and (imu is not None or frames or captured or due_timer):
                self._instant(t, lambda: self._publish(t, imu, frames))
                commands = self._take_commands()
            self._apply_damage_requests()
            for _, cmd in commands:
                run.send(cmd.thrust_n, cmd.torque_nm, vec3.IDENTITY)
            commands = []
            run.end(self._setpoint if self.px4 is not None else None)
            if captured:
                self._hold_truth(t)
                self._flush_truth()
            first = False
            if self._flight_ends(t):
                break
            t_next = run.next_ns()
            with self._inbox.cond:
                due = self._ledger.next_timer_ns(t)
            if due is not None:
                t_next = min(t_next, due - self._start_ns)
            self._pace(self._start_ns + t_next, self.config.lockstep.pace)
            self._advance(t_next)
        self._hold()

    _next_capture = 0

    def _instant(self, t: int, publish: Callable[[], None], channels: bool = True,
                 settling: bool = False, wait: bool = True) -> None:
        """One instant with the graph: /clock, its answer, what the world gives, the answer.

        ``wait`` False: no answer is waited for. ``channels`` False: the answer is every node
        having taken the time. ``settling`` (at
        rest, discovery perhaps not settled): a message still missing after
        :data:`SETTLE_S` was sent before its taker had found the sender and will never come;
        the counts start again from there (:meth:`~fts_aerial.core.lockstep.Ledger.baseline`).
        """
        assert self._clock_pub is not None
        self._clock_pub.publish(cdr.clock_cdr(t))
        if not wait:  # at rest before an operator's flight: real time, nobody waited for
            publish()
            return
        quiet = SETTLE_S if settling else None
        for _ in range(2):
            if not self._wait_answered(t, channels, quiet_after_s=quiet):
                with self._inbox.cond:
                    self._ledger.baseline(*self._counts_now())
            if _ == 0:
                publish()

    def _before_the_goal(self, t: int) -> int:
        """Run the clock at real time, the vehicle not yet seen, until the controller has its goal.

        Returns the instant the rest begins (fts-sim's vehicle rests with its goal known).
        """
        ctl = '/fts/controller'
        while True:
            self._set_clock(t)
            self._instant(t, lambda: None, channels=False)
            with self._inbox.cond:
                report = self._ledger.reports.get(ctl)
                if report is not None and report.rx.get('/fts/goal', 0) > 0:
                    return t
            self._pace(t + self.imu_ns, 1.0, t)
            t += self.imu_ns

    def _counts_now(self) -> tuple[dict[str, int], dict[str, int]]:
        rx = {'/fts/cmd': self._inbox.cmd_rx} if self.px4 is None else {}
        with self._counts.lock:
            tx = dict(self._counts.tx)
        if self.px4 is not None:
            more_rx, more_tx = self.px4.link.lockstep_counters()
            rx.update(more_rx)
            tx.update(more_tx)
        return rx, tx

    def _wait_answered(self, t: int, channels: bool = True,
                       quiet_after_s: float | None = None) -> bool:
        """Until the graph has answered the instant ``t`` (core.lockstep.Ledger.answered).

        And until every observer that reported is within ``observer_lag_s`` of it. Past
        ``lockstep.timeout_s`` of the wall clock: the nodes it waits for are named, and the
        plant stops (exit code :data:`EXIT_NO_ANSWER`); with ``quiet_after_s`` it returns
        False after that long instead, when every node has taken the time and only messages
        are missing (one lost before discovery settled). True: answered.
        """
        ls = self.config.lockstep
        lag_ns = int(ls.observer_lag_s * NS)
        wall0 = time.monotonic()
        again = wall0 + CLOCK_AGAIN_S
        with self._inbox.cond:
            while True:
                if self._closing:
                    raise _Stop
                rx, tx = self._counts_now()
                verdict = self._ledger.answered(t, rx, tx, channels)
                waiting = list(verdict.waiting_for)
                for name in ls.observers:
                    seen = self._ledger.observer_clock_ns(name)
                    if seen is not None and seen < t - lag_ns:
                        waiting.append(f'{name}: {(t - seen) * 1e-9:.2f} s of simulated time '
                                       'behind')
                if not waiting:
                    self._waited_s += time.monotonic() - wall0
                    return True
                now = time.monotonic()
                # what is sent to the plant itself always comes (its readers were matched before
                # the graph started the flight): only another taker's message can be lost
                if quiet_after_s is not None and now - wall0 > quiet_after_s and \
                        self._ledger.answered(t, rx, tx, channels=False).answered and \
                        not any(w.startswith('the plant:') for w in verdict.waiting_for):
                    return False
                # a node not heard from yet is starting (a Python node and its discovery can
                # take tens of seconds on a loaded machine): bringup's own limit for it
                starting = any(name not in self._ledger.reports for name in ls.nodes)
                if now - wall0 > (max(ls.timeout_s, STARTUP_S) if starting else ls.timeout_s):
                    self._no_answer(t, waiting)
                if now >= again:  # a /clock sample lost on the way: the same time again
                    assert self._clock_pub is not None
                    self._clock_pub.publish(cdr.clock_cdr(t))
                    again = now + CLOCK_AGAIN_S
                self._inbox.cond.wait(timeout=0.05)

    def _no_answer(self, t: int, waiting: list[str]) -> None:
        ls = self.config.lockstep
        text = (f'lockstep: no answer for {ls.timeout_s:g} s (wall clock) at simulated time '
                f'{(t - (self._start_ns or t)) * 1e-9:.3f} s of the flight: '
                + '; '.join(waiting))
        self.get_logger().error(text)
        self.flight_over = text
        self.exit_code = EXIT_NO_ANSWER
        self._diag.publish()
        self.context.try_shutdown()
        raise _Stop

    def _pace(self, t_next: int, pace: float, t_rest: int | None = None) -> None:
        """Simulated time at most ``pace`` times real time (0: as fast as it goes)."""
        if pace <= 0.0:
            return
        if t_rest is not None:  # at rest: real time from the plant's start
            if not hasattr(self, '_rest_wall'):
                self._rest_wall = (time.monotonic(), SIM_START_NS)
            wall0, sim0 = self._rest_wall
        else:
            wall0, sim0 = self._takeoff_wall_ns * 1e-9, self._start_ns or 0
        due = wall0 + (t_next - sim0) * 1e-9 / pace
        with self._inbox.cond:  # woken by every message: wait again until it is due
            while not self._closing and (wait := due - time.monotonic()) > 0:
                self._inbox.cond.wait(timeout=wait)
        if self._closing:
            raise _Stop

    def _flight_ends(self, t: int) -> bool:
        """Whether the flight is over at ``t`` (its duration, a crash, out of the box)."""
        run, cfg = self.run, self.config
        why = ''
        if run.status == STATUS_CRASHED:
            crash = run.crash()
            why = (f'the vehicle crashed into the floor at {crash.time_s:.3f} s, '
                   f'{crash.speed_m_s:.2f} m/s ({crash.vertical_speed_m_s:.2f} m/s down)')
        elif run.status == STATUS_LEFT_BOX:
            why = 'the vehicle left the stop box'
        elif run.status != STATUS_OK:
            why = 'the simulation diverged (a non-finite state)'
        elif cfg.flight_duration_s > 0 and run.t_ns >= int(round(cfg.flight_duration_s * NS)):
            why = f'its {cfg.flight_duration_s:g} s are flown'
        if not why:
            return False
        wall = time.monotonic_ns() - self._takeoff_wall_ns
        rtf = run.t_ns / wall if wall > 0 else math.inf
        self.flight_over = why
        self.get_logger().info(f'flight over at {run.t_ns * 1e-9:.3f} s: {why}; '
                               f'{run.t_ns * 1e-9:.2f} s of simulated time in {wall * 1e-9:.2f} s '
                               f'(real-time factor {rtf:.2f}); waited {self._waited_s:.2f} s '
                               'for the graph')
        self._diag.publish()
        return True

    def _hold(self) -> None:
        """The flight is over: hold the clock until the node stops."""
        with self._inbox.cond:
            while not self._closing:
                self._inbox.cond.wait(timeout=0.5)

    # -- wall clock
    def _drive_wall(self) -> None:
        start = now_ns(self)
        k_imu = k_frame = 1
        while True:  # at rest until the flight starts
            t = start + min(k_imu * self.imu_ns, k_frame * self.frame_ns)
            commands = self._sleep_until(t, rest=True)
            if (self.px4 is None and commands) or (self.px4 is not None and self.px4.flying):
                arrival = commands[0][0] if commands else now_ns(self)
                break
            imu = self._rest_imu if t == start + k_imu * self.imu_ns else None
            frame = self._rest_frame if t == start + k_frame * self.frame_ns else None
            self._publish(t, imu, [frame] if frame else [], rest=True)
            if imu is not None:
                k_imu += 1
            if frame is not None:
                k_frame += 1
        self._take_off(arrival, 'first command: flying' if self.px4 is None else
                       'armed and in OFFBOARD: flying')
        run = self.run
        self._damage_events(run.take_off())
        for _, cmd in commands:
            run.send(cmd.thrust_n, cmd.torque_nm, vec3.IDENTITY)
        run.end(self._setpoint if self.px4 is not None else None)
        self._hold_truth(self._start_ns or 0)
        self._truth_due_wall_ns = time.monotonic_ns() + int(TRUTH_DELAY_S * NS)
        while not self._closing:
            assert self._start_ns is not None
            t_next = run.next_ns()
            outputs = run.outputs_due(t_next)
            wake = self._start_ns + t_next - (self.lead_ns if outputs else 0)
            commands = self._sleep_until(wake)
            for arrival, cmd in commands:  # each from the instant it arrived
                at = max(arrival - self._start_ns, run.t_ns)
                if at < t_next:
                    self._advance(at)
                    self._damage_events(run.begin()[0])
                run.send(cmd.thrust_n, cmd.torque_nm, vec3.IDENTITY)
                run.end(self._setpoint if self.px4 is not None else None)
            self._apply_damage_requests()
            self._advance(t_next)
            applied, imu, frames = run.begin()
            self._damage_events(applied)
            t = self._start_ns + t_next
            captured = run.memory.mocap.next_ns != self._next_capture
            self._next_capture = run.memory.mocap.next_ns
            if imu is not None or frames:
                self._flush_truth()  # the last frame's, if no command brought it out
                late = now_ns(self) - t
                if late > self.frame_ns:  # its instant long past (a stall): not sent
                    self.frames_late += 1
                else:
                    self._release_at(t)
                    self._publish(t, imu, frames)
            run.end(self._setpoint if self.px4 is not None else None)
            if captured:
                self._hold_truth(t)

    def _sleep_until(self, t_ns: int, rest: bool = False) -> list[tuple[int, Any]]:
        """Wait for the node-clock instant ``t_ns``: the commands that came meanwhile.

        At rest, the first command ends the wait. In flight the held ground truth leaves
        ``TRUTH_DELAY_S`` after a command came (or at ``t_ns``).
        """
        taken: list[tuple[int, Any]] = []
        with self._inbox.cond:
            while True:
                if self._closing:
                    raise _Stop
                if self._inbox.commands:
                    taken.extend(self._inbox.commands)
                    self._inbox.commands.clear()
                    if rest:
                        return taken
                    if self._truth_out and self._truth_due_wall_ns is None:
                        self._truth_due_wall_ns = time.monotonic_ns() + int(TRUTH_DELAY_S * NS)
                if not rest and self._truth_due_wall_ns is not None and \
                        time.monotonic_ns() >= self._truth_due_wall_ns:
                    self._truth_due_wall_ns = None
                    self._flush_truth()
                wait_ns = t_ns - now_ns(self)
                if self.px4 is not None and rest and self.px4.flying:
                    return taken
                if wait_ns <= 0:
                    return taken
                if not rest and self._truth_due_wall_ns is not None:
                    wait_ns = min(wait_ns, self._truth_due_wall_ns - time.monotonic_ns())
                self._inbox.cond.wait(timeout=max(wait_ns, 0) * 1e-9)

    def _release_at(self, t_ns: int) -> None:
        """Wait until the node-clock instant ``t_ns`` (at most the frame lead) and stat it.

        Sleeps until ``frame_spin_s`` before it, then polls the clock.
        """
        wait = min(t_ns - now_ns(self), self.lead_ns)
        if wait > self.spin_ns:
            time.sleep((wait - self.spin_ns) * 1e-9)
        poll_for(min(t_ns - now_ns(self), self.lead_ns))
        self._release_late_ms.add((now_ns(self) - t_ns) * 1e-6)

    # -- both
    def _take_off(self, t_ns: int, why: str) -> None:
        self._start_ns = t_ns
        self._takeoff_wall_ns = time.monotonic_ns()
        self._next_capture = 0
        self.get_logger().info(why)

    def _take_commands(self) -> list[tuple[int, Any]]:
        with self._inbox.cond:
            taken = list(self._inbox.commands)
            self._inbox.commands.clear()
        return taken

    def _advance(self, t_next: int) -> None:
        """The world to ``t_next`` [ns from take-off]; its switches logged."""
        run = self.run
        if run.status != STATUS_OK:
            return  # out of the stop box (or non-finite): the vehicle stays where it left
        if self.sim:
            self._set_clock((self._start_ns or 0) + run.t_ns)
        events = run.advance(t_next)
        for bit, name in EVENTS:
            if events & bit:
                text = f'{name} at {t_next * 1e-9:.2f} s'
                if name == 'vehicle crashed':
                    self.get_logger().error(text + ': it stays on the floor')
                else:
                    self.get_logger().info(text)
        if run.status != STATUS_OK and run.status != self._status_told:
            self._status_told = run.status
            y = run.memory.y
            where = [round(v, 2) for v in y[:3]]
            if run.status == STATUS_LEFT_BOX:
                box = self.config.world.stop_box_m
                self.get_logger().error(
                    f'the vehicle left the stop box ({box:g} m around '
                    f'{list(self.config.world.initial_position_m)}) at {t_next * 1e-9:.2f} s, at '
                    f'{where} m: the simulated flight has diverged and stops there')
            elif run.status != STATUS_CRASHED:
                self.get_logger().error(f'the simulated state is not finite at '
                                        f'{t_next * 1e-9:.2f} s: the simulation stops there')

    def _damage_events(self, applied: list[int]) -> None:
        """The scenario's damage events the world applied (indices; 0: take-off's rows)."""
        for k in applied:
            if k > 0:
                ev = self._events[k - 1]
                self._set_damage(ev.rotor, ev.fraction)

    def _apply_damage_requests(self) -> None:
        with self._inbox.cond:
            requests = list(self._inbox.damage)
            self._inbox.damage.clear()
        for values in requests:
            for rotor, frac in enumerate(values, start=1):
                if frac != self.mixer.damage_fraction[rotor - 1]:
                    self._set_damage(rotor, frac)

    def _set_damage(self, rotor: int, fraction: float) -> None:
        self.mixer.set_damage(rotor, fraction)
        self.run.set_rotors(self.mixer.actual_rows)
        stamp = (self._start_ns or now_ns(self)) + self.run.t_ns
        self.damage_log.append({'stamp_ns': stamp, 'rotor': rotor, 'fraction': fraction})
        self.get_logger().warning(f'rotor {rotor} blades cut by {fraction * 100:.0f}% '
                                  f'at t = {self.run.t_ns * 1e-9:.2f} s')

    def _setpoint(self, wm: Any) -> tuple[Any, Any, float, bool]:
        """The emulated PX4's setpoint for its autopilot's period (the world's ``end``).

        Its last valid setpoint; after the offboard-loss timeout (or before any) its failsafe:
        level at the current yaw, descending; no thrust while disarmed.
        """
        px4 = self.px4
        y = wm.y
        rot = vec3.quat_to_rot((y[10], y[11], y[12], y[13]))
        sp = px4.setpoint()
        if px4.check_loss(((self._start_ns or 0) + wm.t_ns) * 1e-9) or sp is None:
            yaw = math.atan2(rot[3], rot[0])
            r_sp = (math.cos(yaw), -math.sin(yaw), 0.0, math.sin(yaw), math.cos(yaw), 0.0, 0.0,
                    0.0, 1.0)
            w_ff = (0.0, 0.0, 0.0)
            thrust = self.vehicle.hover_thrust_n * (1.0 - self.failsafe_descent)
        else:
            r_sp = vec3.mat(sp.rotation) if sp.use_attitude else rot
            w_ff = vec3.vec(sp.rates) if sp.use_rates else (0.0, 0.0, 0.0)
            thrust = sp.thrust_n
        if not px4.armed:
            thrust = 0.0
        return r_sp, w_ff, thrust, True

    # publishing ---------------------------------------------------------------------------------
    def _publish(self, t: int, imu: ImuReport | None, frames: list[FrameOut],
                 rest: bool = False) -> None:
        """What the world gives at the node-clock instant ``t``: IMU report, frames, telemetry.

        Frames carry their capture stamps (at rest: ``t`` less the latency).
        """
        if imu is not None:
            if self._imu_pub is not None:
                self._imu_pub.publish(cdr.imu_cdr(t, imu.omega_rad_s, imu.quat_wxyz,
                                                  imu.specific_force_m_s2))
            if self.px4 is not None:
                self.px4.send_attitude(np.array(vec3.matrix(vec3.quat_to_rot(imu.quat_wxyz))),
                                       np.array(imu.omega_rad_s),
                                       np.array(imu.specific_force_m_s2), t)
        for frame in frames:
            stamp = t - self.latency_ns if rest else (self._start_ns or 0) + frame.stamp_ns
            if frame.payload_position_m is not None:
                self._payload_pub.publish(cdr.pose_cdr(stamp, frame.payload_position_m,
                                                       (1.0, 0.0, 0.0, 0.0)))
            self._quad_pub.publish(cdr.pose_cdr(stamp, frame.quad_position_m,
                                                frame.quad_quat_wxyz))
            self.trace.mark('frame_released', stamp)
            self.frames.tick()
        if self.px4 is not None:
            self._telemetry(t, imu)

    def _telemetry(self, t: int, imu: ImuReport | None) -> None:
        """The emulated PX4's heartbeat (simulated time: every second) and its streams."""
        px4 = self.px4
        if self.sim and t >= self._next_heartbeat_ns:
            px4.send_heartbeat()
            self._next_heartbeat_ns = t + NS
        y, w = self.run.memory.y, self.run.memory.w
        rot = np.array(vec3.matrix(vec3.quat_to_rot((y[10], y[11], y[12], y[13]))))
        omega = np.array(imu.omega_rad_s) if imu is not None else np.array(y[14:17])
        on_floor = VEHICLE_MODES[int(w[7])] != 'airborne'
        thrust = self.run.memory.rotors.mix[8]
        throttle = px4.model.normalise(thrust) if px4.armed else 0.0
        px4.send_telemetry(t * 1e-9, rotation_enu=rot, omega_flu=omega,
                           position_enu=np.array(y[0:3]), velocity_enu=np.array(y[3:6]),
                           throttle=throttle, on_floor=on_floor)

    def _hold_truth(self, t: int) -> None:
        """The ground truth of the instant ``t`` (stamped with it), to go out later."""
        if self._start_ns is None or self._closing:
            return
        wm = self.run.memory
        y, w = wm.y, wm.w
        rot = vec3.quat_to_rot((y[10], y[11], y[12], y[13]))
        state = StateFloats((y[0], y[1], y[2]), (y[3], y[4], y[5]), (y[6], y[7]), (y[8], y[9]),
                            rot, (y[14], y[15], y[16]))
        force, torque = mix_disturbance(wm.rotors.mix, rot)
        cable = None
        if self.config.world.ground is not None:  # over a floor the cable may be slack
            payload = payload_state(self.run.settings.plant, y, w)[0]
            cable = (math.dist(payload, (y[0], y[1], y[2])), payload[2])
        self._truth_out = [
            (self._odom_pub, cdr.odom_cdr(t, state)),
            (self._swing_pub, cdr.swing_cdr(t, state.swing, state.swing_rate, cable)),
            (self._force_pub, cdr.vector3_cdr(t, ros.WORLD_FRAME, force)),
            (self._torque_pub, cdr.vector3_cdr(t, ros.BODY_FRAME, torque)),
            (self._health_pub, cdr.float_array_cdr(self.mixer.zeta_f, 'zeta_f')),
            (self._speed_pub, cdr.float_array_cdr(wm.rotors.speeds, 'motor_speed_rad_s'))]

    def _flush_truth(self) -> None:
        """Publish the held ground truth (odometry first: the arrays take its stamp)."""
        out, self._truth_out = self._truth_out, []
        for pub, msg in out:
            pub.publish(msg)

    def _diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        flying = self._start_ns is not None
        run = self.run
        y, w = run.memory.y, run.memory.w
        payload = payload_state(run.settings.plant, y, w)[0]
        extra = {} if self.px4 is None else {**self.px4.counters(), 'armed': self.px4.armed,
                                             'offboard': self.px4.offboard,
                                             'failsafe': self.px4.failsafe}
        wall = time.monotonic_ns() - self._takeoff_wall_ns
        values = {
            'clock': str(self.config.clock),
            'sim_time_s': run.t_ns * 1e-9 if flying else 0.0,
            'mocap_rate_hz': self.frames.rate_hz(),
            'mocap_frames_lost': run.memory.mocap.lost, 'frames_late_not_sent': self.frames_late,
            'cmd_rate_hz': self.cmds.rate_hz(), 'commands_rejected': self.rejected_cmds,
            **self._release_late_ms.summary('frame_release_late_ms'),
            'position_m': [round(v, 4) for v in y[0:3]],
            'swing_deg': [round(math.degrees(v), 3) for v in y[6:8]],
            'rotor_damage': self.mixer.damage_fraction.tolist(),
            'payload_position_m': [round(v, 4) for v in payload],
            'cable': CABLE_MODES[int(w[0])], 'vehicle': VEHICLE_MODES[int(w[7])],
            'flight_over': self.flight_over,
            'realtime_factor': round(run.t_ns / wall, 3) if flying and wall > 0 else None,
            **extra}
        if self.sim:
            values['lockstep_waited_s'] = round(self._waited_s, 3)
        if VEHICLE_MODES[int(w[7])] == 'crashed':
            crash = run.crash()  # its instant [s from take-off] and impact speeds [m/s]
            if crash is not None:
                values.update(crash.values())
            return 2, 'vehicle crashed into the floor', values
        if run.status == STATUS_LEFT_BOX:
            return 2, 'diverged: the vehicle left the stop box, the simulation has stopped', values
        if self.exit_code == EXIT_NO_ANSWER:
            return 2, self.flight_over, values
        if self.flight_over:
            return 0, f'flight over: {self.flight_over}', values
        return 0, 'flying' if flying else 'waiting for the first command', values


def main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run fts_aerial plant``."""
    return run(opened(PlantNode), argv)


if __name__ == '__main__':
    raise SystemExit(main())
