"""``plant`` node: the simulated vehicle in real time.

It takes /fts/cmd (thrust and torque through the damaged mixer; each command acts from the
instant it arrived), integrates the plant (2)-(8) in RK4 substeps of at most 1 ms up to each
mocap frame's instant (and when the damage is changed), and publishes what a mocap system would
(/mocap/quad/pose, /mocap/payload/pose at ``scenario.mocap.rate_hz`` with noise, latency,
dropouts and payload occlusions), /fts/imu (body rate and attitude, as a flight controller
reports them; with the MAVLink input the emulated PX4 sends them as ATTITUDE_QUATERNION and the
bridge publishes /fts/imu) and ground truth on /sim/truth/..., /sim/rotor_health and
/sim/motor_speeds.

A real mocap system stamps a frame when it is captured and delivers it ``latency_s`` later. So
that a latency of 0 means 0, the plant computes each frame ``frame_lead_s`` ahead of its instant
(integrating to the instant with the command then held) and releases it at the instant; without
the lead the frame would leave as late as the timer wakes up plus the integration takes
(0.7 ms p50 here). The last ``frame_spin_s`` (0.3 ms) of that wait polls the clock: a sleep
alone ends 0.1-0.5 ms late on a virtual machine.

The vehicle waits, frozen at its initial state, until the first command arrives: that instant is
t = 0 of the scenario (damage event times count from it). Blade damage comes from the scenario's
events and can be set at runtime: ``rotor_damage`` = four fractions Delta H / H, e.g.
``ros2 param set /fts/plant rotor_damage "[0.3, 0.0, 0.0, 0.0]"``.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Sequence

import numpy as np
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState, MultiDOFJointState
from std_msgs.msg import Float64MultiArray

from fts_aerial.core.node_params import NodeParameters
from fts_aerial.core.params import Fields, ParamsError, VehicleParams, vehicle_from_mapping
from fts_aerial.core.so3 import rot_to_quat, rot_z, yaw_of
from fts_aerial.core.timing import NS
from fts_aerial.core.world import (DamageSchedule, ImuSimulator, MocapFrame, MocapSimulator,
                                   imu_specific_force, left_box, true_disturbance)
from fts_aerial.nodes.clock import Deadline, now_ns, poll_for
from fts_aerial.nodes.diagnostics import Diagnostics, RateMeter, WindowStats
from fts_aerial.nodes.entry import opened, run
from fts_aerial.nodes.params import declare, node_parameters
from fts_aerial.nodes.qos import topic_qos
from fts_aerial.nodes.trace import StageTrace
from fts_aerial.core.scenario import FLIGHT_KEYS, WorldSpec, world_from_fields
from msg_adapters import cdr, ros
from msg_adapters.mavlink import ThrustKind

__all__ = ['PlantNode', 'PlantConfig', 'PlantInput', 'plant_config', 'main']

#: a frame's ground truth is published this long after its command arrived [s]
TRUTH_DELAY_S = 0.001


class PlantInput(StrEnum):
    """Where the plant takes its commands from."""

    ROS = 'ros'  # /fts/cmd
    MAVLINK = 'mavlink'  # SET_ATTITUDE_TARGET through the emulated PX4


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
class PlantConfig:
    """The plant node's parameters: the vehicle, the scenario's world, the knobs."""

    vehicle: VehicleParams
    world: WorldSpec
    input: PlantInput = PlantInput.ROS
    frame_lead_s: float = 0.0015
    frame_spin_s: float = 0.0003
    mavlink: EmulatorSettings = EmulatorSettings()
    source: str = ''


def plant_config(params: NodeParameters) -> PlantConfig:
    """Build the plant's configuration (strict: ParamsError names the files and the key).

    Required: ``vehicle.*`` and the scenario's world keys (``scenario.initial_position_m``,
    ``initial_yaw_rad``, ``damage``, ``mocap``:
    :func:`fts_aerial.core.scenario.world_from_fields`);
    the knobs ``input`` (ros or mavlink), ``frame_lead_s``, ``frame_spin_s`` and ``mavlink.*``
    have the defaults of :class:`PlantConfig` and :class:`EmulatorSettings`.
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
    f = params.fields(('input', 'frame_lead_s', 'frame_spin_s', 'mavlink', 'rotor_damage'))
    kind = f.string('input', tuple(i.value for i in PlantInput)) if f.has('input') else 'ros'
    lead = f.number('frame_lead_s', minimum=0.0, maximum=0.005) if f.has('frame_lead_s') \
        else PlantConfig.frame_lead_s
    spin = f.number('frame_spin_s', minimum=0.0, maximum=0.002) if f.has('frame_spin_s') \
        else PlantConfig.frame_spin_s
    if lead * world.mocap.rate_hz >= 0.5:
        raise ParamsError(source, 'frame_lead_s', 'must be below half the mocap period')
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
                       frame_spin_s=spin, mavlink=mavlink, source=source)


class PlantNode(Node):
    """Real-time simulated vehicle with blade damage."""

    def __init__(self, args: Sequence[str] = ()) -> None:
        super().__init__('plant', namespace='/fts')
        cfg = plant_config(node_parameters(self, args))
        self.config = cfg
        self.vehicle = cfg.vehicle
        world = cfg.world
        self.mocap_model = world.mocap
        self.mocap = MocapSimulator(world.mocap)
        # the IMU stream: with each frame, or at the scenario's imu_rate_hz on a grid of its own
        self._imu_ns = None if world.imu_rate_hz is None else int(round(NS / world.imu_rate_hz))
        self.imu = ImuSimulator(world.imu, world.mocap.seed,
                                world.imu_rate_hz or world.mocap.rate_hz)
        self._last_imu_ns = -1  # sim time of the last IMU report in flight [ns]
        self._last_gyro: Any = np.zeros(3)  # its body rate [rad/s]
        self.latency_ns = world.mocap.latency_ns
        self.lead_ns = int(NS * cfg.frame_lead_s)
        self.spin_ns = int(NS * cfg.frame_spin_s)
        self.damage = DamageSchedule(world.damage)
        initial = world.initial_position_m
        self.mixer = world.mixer(self.vehicle)
        self.trace = StageTrace('plant')
        self.world = world.dynamics(self.vehicle)  # the plant in the world's effects
        self.plant = self.world.plant
        self._stop_box = (world.initial_position_m, world.stop_box_m)
        self.diverged = False  # out of the scenario's stop box: the simulation has stopped
        self._switches_logged = 0  # of plant.transitions
        declare(self, 'rotor_damage', [0.0, 0.0, 0.0, 0.0],
                'blade damage fraction Delta H / H of each rotor; set it to damage in flight')
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._wrench = (0.0, np.zeros(3))
        self._truth_dis = (np.zeros(3), np.zeros(3))
        self._speeds = np.zeros(4)
        self._start_ns: int | None = None
        self._last_frame_ns = -1  # sim time of the last frame sent in flight [ns]
        self._sim_ns = 0
        # captured frames not yet released: (due [ns], payload, quad pose); a frame due
        # between two ticks (a latency that is no multiple of the tick) leaves from the
        # release thread at its instant, the others from the tick
        self._pending: deque[tuple[int, Any, Any]] = deque()
        self._pending_cv = threading.Condition()
        # commands not yet applied: (sim time of arrival [ns], thrust [N], torque [N m])
        self._cmds: deque[tuple[int, float, tuple[float, float, float]]] = deque()
        self._truth_out: list[tuple[Any, Any]] = []  # (publisher, message) of the last frame
        self.frames = RateMeter()
        self.cmds = RateMeter()
        self.rejected_cmds = 0
        self.damage_log: list[dict[str, Any]] = []
        q = topic_qos
        self._quad_pub = self.create_publisher(PoseStamped, '/mocap/quad/pose',
                                               q('/mocap/quad/pose'))
        self._payload_pub = self.create_publisher(PoseStamped, '/mocap/payload/pose',
                                                  q('/mocap/payload/pose'))
        # with the MAVLink input the emulated PX4 reports its attitude over MAVLink and the
        # bridge is /fts/imu's one publisher, as with a real vehicle: two publishers would
        # interleave their stamps, and the estimator drops a gyro sample that is not later
        self._imu_pub = self.create_publisher(Imu, '/fts/imu', q('/fts/imu')) \
            if cfg.input is PlantInput.ROS else None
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
        self.px4: Any = None
        if cfg.input is PlantInput.ROS:
            self.create_subscription(MultiDOFJointState, '/fts/cmd', self._on_cmd,
                                     q('/fts/cmd'), raw=True)
        else:
            self._setup_mavlink(cfg)
        # from the moment shutdown starts no more frames: a frame the timer delivers late during
        # shutdown would carry a state integrated through a stale command into the bag
        self._closing = False
        self.context.on_shutdown(self._on_shutdown)
        self._frame_ns = world.mocap.period_ns
        self._frame_timer = self.create_timer(self._frame_ns * 1e-9, self._on_frame)
        if self.latency_ns > 0:
            threading.Thread(target=self._release_loop, name='plant-release',
                             daemon=True).start()
        self._phase_timer: Any = None
        self._imu_timer = None if self._imu_ns is None else \
            self.create_timer(self._imu_ns * 1e-9, self._on_imu)
        self._imu_phase_timer: Any = None
        self._release_late_ms = WindowStats()  # release time - frame instant
        # a frame's ground truth leaves this long after its command came (the controller has
        # finished publishing by then), or at the next frame if no command comes
        self._truth_due = Deadline(self, TRUTH_DELAY_S, 1.0, self._on_truth_due)
        Diagnostics(self, self._diagnostics)
        mc = world.mocap
        self.get_logger().info(
            f'plant at {list(initial)} m, mocap {mc.rate_hz:.0f} Hz, noise '
            f'{mc.position_noise_std_m * 1e3:.2f} mm / '
            f'{np.degrees(mc.orientation_noise_std_rad):.3f} deg, latency '
            f'{mc.latency_s * 1e3:.1f} ms, {len(mc.dropouts_s)} dropouts, '
            f'{len(mc.payload_occlusions_s)} payload occlusions, frame loss '
            f'{mc.dropout_probability:.1%}, {len(world.damage)} damage events; '
            f'{world.effects.describe()}; waiting for the first /fts/cmd')

    def _setup_mavlink(self, cfg: PlantConfig) -> None:
        from fts_aerial.core.autopilot import AttitudeRateController
        from fts_aerial.sim.px4_emulator import Px4Emulator
        from msg_adapters.mavlink import ThrustModel
        m = cfg.mavlink
        try:
            model = ThrustModel(m.thrust_model, self.vehicle.hover_thrust_n, m.hover_throttle,
                                self.vehicle.max_thrust_n)
        except ValueError as exc:
            raise ParamsError(cfg.source, 'mavlink.thrust_model', str(exc)) from exc
        self.failsafe_descent = m.failsafe_descent_fraction
        self.autopilot_dt = 1.0 / m.autopilot_rate_hz
        self.px4 = Px4Emulator(m.url, model, system_id=m.system_id,
                               loss_timeout_s=m.loss_timeout_s,
                               battery_voltage_v=m.battery_voltage_v,
                               battery_remaining_pct=m.battery_remaining_pct,
                               signing_key_file=m.signing_key_file or None,
                               logger=self.get_logger(), source=cfg.source,
                               url_key='mavlink.url', key_file_key='mavlink.signing_key_file')
        self.autopilot = AttitudeRateController(self.vehicle.inertia)

    def open(self) -> 'PlantNode':
        """Open the emulated PX4's link (MAVLink input); returns the node."""
        if self.px4 is not None:
            self.px4.open()  # the link's socket and receive thread (closed in close())
            self.create_timer(1.0, self.px4.send_heartbeat)
            m = self.config.mavlink
            self.get_logger().info(f'MAVLink input on {m.url} (system {m.system_id}), thrust '
                                   f'model {m.thrust_model}')
        return self

    def _autopilot_step(self, dt: float) -> None:
        """One autopilot period: setpoint (or failsafe) -> torque -> damaged rotors -> plant."""
        assert self.px4 is not None
        st = self.plant.state
        sp = self.px4.setpoint()
        if self.px4.check_loss() or sp is None:
            r_sp, w_ff = rot_z(yaw_of(st.rotation)), np.zeros(3)
            thrust = self.vehicle.hover_thrust_n * (1.0 - self.failsafe_descent)
        else:
            r_sp = sp.rotation if sp.use_attitude else st.rotation
            w_ff = sp.rates if sp.use_rates else np.zeros(3)
            thrust = sp.thrust_n
        if not self.px4.armed:
            thrust = 0.0
        omega = st.angular_velocity if self._start_ns is None else \
            self.imu.autopilot_rate(st.angular_velocity, dt)  # its own read of its gyro
        tau = self.autopilot.torque(st.rotation, omega, r_sp, w_ff, dt)
        self._set_wrench(thrust, tau)
        self._fly(dt)

    # simulation clock ---------------------------------------------------------------------------
    def _advance_to_now(self, grid_ns: int | None = None) -> int:
        """Integrate up to the wall clock and return now [ns].

        With ``grid_ns`` integrate only up to that sim time if it is earlier.
        """
        now = now_ns(self)
        if self._start_ns is None:
            return now
        target = now - self._start_ns
        if grid_ns is not None:
            target = grid_ns
        while True:
            if self.diverged:  # as offline, a flight out of its stop box ends: time goes on,
                self._sim_ns = max(self._sim_ns, target)  # the vehicle stays where it left
                break
            # a command takes effect at the sim time it arrived (at once if the simulation is
            # already past it: a frame is integrated ahead of its instant)
            while self._cmds and self._cmds[0][0] <= self._sim_ns:
                _, thrust, torque = self._cmds.popleft()
                self._last_cmd = (thrust, torque)
                self._set_wrench(thrust, torque)
            if self._sim_ns >= target:
                break
            nxt = target
            if self._cmds:
                nxt = min(nxt, self._cmds[0][0])
            t_event = self.damage.next_ns()
            if t_event is not None and t_event <= nxt:
                nxt = max(t_event, self._sim_ns)
            if nxt > self._sim_ns and self.px4 is not None:
                # autopilot in the loop: step in its periods
                step_ns = int(self.autopilot_dt * 1e9)
                nxt = min(nxt, self._sim_ns + step_ns)
                self._autopilot_step((nxt - self._sim_ns) * 1e-9)
                self._sim_ns = nxt
            elif nxt > self._sim_ns:
                self._fly((nxt - self._sim_ns) * 1e-9)
                self._sim_ns = nxt
            for event in self.damage.due(self._sim_ns):
                self._apply_damage(event.rotor, event.fraction)
            self._check_box()
        return now

    def _check_box(self) -> None:
        """Stop the simulation once the vehicle is out of the scenario's ``stop_box_m``."""
        start, box = self._stop_box
        st = self.plant.state
        if box is not None and not self.diverged and left_box(st.position, st.velocity, start,
                                                              box):
            self.diverged = True
            self.get_logger().error(
                f'the vehicle left the stop box ({box:g} m around {list(start)}) at '
                f'{self._sim_ns * 1e-9:.2f} s, at {np.round(st.position, 2).tolist()} m: the '
                'simulated flight has diverged and stops there')

    def _apply_damage(self, rotor: int, fraction: float) -> None:
        self.mixer.set_damage(rotor, fraction)
        stamp = (self._start_ns or now_ns(self)) + self._sim_ns
        self.damage_log.append({'stamp_ns': stamp, 'rotor': rotor, 'fraction': fraction})
        self.get_logger().warning(f'rotor {rotor} blades cut by {fraction * 100:.0f}% '
                                  f'at t = {self._sim_ns * 1e-9:.2f} s')
        self._reapply()

    def _reapply(self) -> None:
        if self._last_cmd is not None:
            self._set_wrench(*self._last_cmd)

    _last_cmd: tuple[float, Sequence[float]] | None = None

    def _fly(self, dt: float) -> None:
        """The plant in its world for ``dt`` [s] from now, the rotors at the held speeds."""
        self.world.advance(self._sim_ns * 1e-9, tuple(self._speeds.tolist()),  # type: ignore
                           self.mixer.actual_rows, dt)

    def _set_wrench(self, thrust: float, torque: Sequence[float]) -> None:
        out = self.mixer.apply(thrust, torque)
        self._wrench = (out.thrust_n, out.torque_nm)
        self._truth_dis = true_disturbance(out, self.plant.state.rotation)
        self._speeds = out.motor_speeds_rad_s

    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        for p in params:
            if p.name == 'rotor_damage':
                values = list(p.value) if p.value is not None else []
                if len(values) != 4 or not all(isinstance(v, float) and 0.0 <= v < 1.0
                                               for v in values):
                    return SetParametersResult(successful=False,
                                               reason='rotor_damage needs four fractions in '
                                               '[0, 1)')
                self._advance_to_now()
                for rotor, frac in enumerate(values, start=1):
                    if frac != self.mixer.damage_fraction[rotor - 1]:
                        self._apply_damage(rotor, frac)
        return SetParametersResult(successful=True)

    # inputs and outputs -------------------------------------------------------------------------
    def _on_cmd(self, data: bytes) -> None:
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
        if self._start_ns is None:
            self._take_off('first command: flying')
        # applied from its arrival on when the simulation next integrates (at the next frame,
        # or a damage change): this callback runs at the plant's priority in the middle of the
        # controller's publication, and integrating here delayed the command's other
        # subscribers
        self._cmds.append((now_ns(self) - self._start_ns, cmd.thrust_n, cmd.torque_nm))
        self.cmds.tick()
        self._truth_due.restart()

    def _take_off(self, why: str) -> None:
        self._start_ns = now_ns(self)
        # frames at take-off + k periods, each computed frame_lead_s ahead: a one-shot timer
        # phases the frame timer to that lead
        self._frame_timer.cancel()
        self._phase_timer = self.create_timer(
            (self._frame_ns - self.lead_ns) * 1e-9, self._phase_frames)
        if self._imu_timer is not None and self._imu_ns is not None:
            self._imu_timer.cancel()
            self._imu_phase_timer = self.create_timer(
                (self._imu_ns - self.lead_ns) * 1e-9, self._phase_imu)
        self.get_logger().info(why)
        for event in self.damage.due(0):
            self._apply_damage(event.rotor, event.fraction)

    def _phase_frames(self) -> None:
        if self._phase_timer is not None:
            self.destroy_timer(self._phase_timer)
            self._phase_timer = None
        self._frame_timer.reset()
        self._on_frame()

    def _phase_imu(self) -> None:
        if self._imu_phase_timer is not None:
            self.destroy_timer(self._imu_phase_timer)
            self._imu_phase_timer = None
        assert self._imu_timer is not None
        self._imu_timer.reset()
        self._on_imu()

    def _on_imu(self) -> None:
        """One report of the vehicle's IMU on its own grid (with ``imu_rate_hz``).

        As a frame: integrated up to the grid instant, released at it; the frames whose
        latency has passed leave with it too.
        """
        if self._closing:
            return
        st = self.plant.state
        if self._start_ns is None:  # frozen before take-off: exact reports
            stamp = now_ns(self)
            gyro, acc = st.angular_velocity, self._at_rest_force()
        else:
            assert self._imu_ns is not None
            grid = self._grid_instant(self._imu_ns, self._last_imu_ns)
            if grid is None:
                return  # a timer's catch-up after a stall: that report is out already
            self._last_imu_ns = grid
            self._advance_to_now(grid)
            stamp = self._start_ns + self._sim_ns
            st = self.plant.state
            gyro, acc = self.imu.measure(st.angular_velocity, self._period_force())
            self._last_gyro = gyro
            self._release_at(stamp)
        if self._imu_pub is not None:
            self._imu_pub.publish(cdr.imu_cdr(stamp, gyro, rot_to_quat(st.rotation), acc))
        if self.px4 is not None:
            self.px4.send_attitude(st.rotation, gyro, acc, stamp)
        self._release_frames(stamp)

    def _period_force(self) -> Any:
        """The accelerometer's report now: the mean specific force since the last report.

        :func:`~fts_aerial.core.world.imu_specific_force`; the instant's at the first report.
        """
        st = self.plant.state
        prev, self._imu_prev = self._imu_prev, (self._sim_ns, st.velocity.copy())
        if prev is None or self._sim_ns <= prev[0]:
            return self.world.specific_force()
        return np.array(imu_specific_force(tuple(prev[1]), tuple(st.velocity),
                                           (self._sim_ns - prev[0]) * 1e-9,
                                           tuple(st.rotation.ravel()),
                                           self.vehicle.gravity_m_s2))

    _imu_prev: tuple[int, Any] | None = None  # (sim time [ns], velocity [m/s]) of the last

    def _at_rest_force(self) -> Any:
        """What the accelerometer of the frozen vehicle reads: R^T g e3 (it does not move)."""
        return self.plant.state.rotation.T @ np.array([0.0, 0.0, self.vehicle.gravity_m_s2])

    def _grid_instant(self, period_ns: int, last_ns: int) -> int | None:
        """The sim time [ns] of the grid instant a timer firing now (its lead ahead) is for.

        The nearest multiple of ``period_ns`` since take-off, not before the simulation's own
        time; None if it is not after ``last_ns`` (the one already sent).
        """
        assert self._start_ns is not None
        grid = round((now_ns(self) + self.lead_ns - self._start_ns) / period_ns) * period_ns
        return None if grid <= last_ns else max(grid, self._sim_ns)

    def _release_frames(self, now_stamp_ns: int) -> None:
        """Publish the captured frames due by ``now_stamp_ns`` (capture + latency)."""
        with self._pending_cv:
            while self._pending and self._pending[0][0] <= now_stamp_ns:
                release_ns, payload_msg, quad_msg = self._pending.popleft()
                if payload_msg is not None:
                    self._payload_pub.publish(payload_msg)
                self._quad_pub.publish(quad_msg)
                self.trace.mark('frame_released', release_ns - self.latency_ns)  # its stamp
                self.frames.tick()

    def _queue_frame(self, due_ns: int, payload_msg: Any, quad_msg: Any) -> None:
        with self._pending_cv:
            self._pending.append((due_ns, payload_msg, quad_msg))
            self._pending_cv.notify()

    def _release_loop(self) -> None:
        """The release thread (with a latency): each frame leaves at capture + latency."""
        while not self._closing:
            with self._pending_cv:
                if not self._pending:
                    self._pending_cv.wait(0.05)
                    continue
                due = self._pending[0][0]
            wait = due - now_ns(self)
            if wait > self.spin_ns:
                time.sleep((wait - self.spin_ns) * 1e-9)
            poll_for(due - now_ns(self))
            self._release_frames(due)

    def _release_at(self, t_ns: int) -> None:
        """Wait until the wall-clock instant ``t_ns`` (at most the frame lead).

        Sleeps until ``frame_spin_s`` before it, then polls the clock (node clock = system
        clock, as ``time.time_ns``).
        """
        wait = min(t_ns - now_ns(self), self.lead_ns)
        if wait > self.spin_ns:
            time.sleep((wait - self.spin_ns) * 1e-9)
        poll_for(min(t_ns - now_ns(self), self.lead_ns))
        self._release_late_ms.add((now_ns(self) - t_ns) * 1e-6)

    def _on_shutdown(self) -> None:
        self._closing = True
        self._truth_out = []  # a frame integrated through a stale command: not for the bag

    def _on_frame(self) -> None:
        if self._closing:
            return
        if self.px4 is not None and self._start_ns is None and self.px4.flying:
            self._take_off('armed and in OFFBOARD: flying')
            return  # the first frame comes phased to take-off
        self._flush_truth()  # the previous frame's, if no command brought it out
        self._log_switches()
        # frames on an exact grid, as a mocap system's frame clock gives them: the timer fires
        # frame_lead_s before the grid instant (plus its jitter), the plant integrates up to the
        # instant (commands, arriving between frames, move the simulation on to the wall clock)
        # and the frame leaves at the instant
        grid = None
        if self._start_ns is not None:
            grid = self._grid_instant(self._frame_ns, self._last_frame_ns)
            if grid is None:
                return  # a timer's catch-up after a stall: that frame is out already
            self._last_frame_ns = grid
        now = self._advance_to_now(grid)
        stamp = now if self._start_ns is None else self._start_ns + self._sim_ns
        st = self.plant.state
        if self._start_ns is None:
            # frozen before take-off: exact frames, so that the scenario's random stream
            # (noise, losses, the gyro's noise) starts at t = 0 as it does offline
            frame = MocapFrame(stamp, st.position, rot_to_quat(st.rotation),
                               self.plant.payload_position)
            gyro, acc = st.angular_velocity, self._at_rest_force()
        else:  # the flight controller's report (with imu_rate_hz: on its own grid)
            if self._imu_ns is None:
                gyro, acc = self.imu.measure(st.angular_velocity, self._period_force())
            frame = self.mocap.capture(self._sim_ns, stamp, st.position, st.rotation,
                                       self.plant.payload_position)
        if frame is not None:
            payload = None if frame.payload_position_m is None else \
                cdr.pose_cdr(stamp, frame.payload_position_m, (1.0, 0.0, 0.0, 0.0))
            self._queue_frame(stamp + self.latency_ns, payload,
                              cdr.pose_cdr(stamp, frame.quad_position_m,
                                           frame.quad_quaternion_wxyz))
        if self._start_ns is not None:
            self._release_at(stamp)
        if self._imu_pub is not None and self._imu_ns is None:
            self._imu_pub.publish(cdr.imu_cdr(stamp, gyro, rot_to_quat(st.rotation), acc))
        self._release_frames(stamp)
        if self.px4 is not None:
            if self._imu_ns is None:
                self.px4.send_attitude(st.rotation, gyro, acc, stamp)
            elif self._start_ns is not None:
                gyro = self._last_gyro  # the IMU's last report
            on_floor = self.plant.vehicle_mode != 'airborne'
            throttle = self.px4.model.normalise(self._wrench[0]) if self.px4.armed else 0.0
            self.px4.send_telemetry(time.monotonic(), rotation_enu=st.rotation,
                                    omega_flu=gyro, position_enu=st.position,
                                    velocity_enu=st.velocity, throttle=throttle,
                                    on_floor=on_floor)
        if self._start_ns is None:
            return  # ground truth only from take-off on: t = 0 of a bag is the flight's start
        # ground truth of this frame (stamped with it) leaves TRUTH_DELAY_S after the frame's
        # command has come back: its six messages would otherwise take the CPU and the
        # recorder's attention while the estimator and the controller work on the frame, and
        # sent from the command's callback they delayed the controller's publication
        payload = self.plant.payload_position
        # over a floor the cable may be slack: its length and the payload's height go along
        cable = None if self.plant.ground is None else \
            (float(np.linalg.norm(payload - st.position)), float(payload[2]))
        self._truth_out = [
            (self._odom_pub, cdr.odom_cdr(stamp, st)),
            (self._swing_pub, cdr.swing_cdr(stamp, st.swing, st.swing_rate, cable)),
            (self._force_pub, cdr.vector3_cdr(stamp, ros.WORLD_FRAME, self._truth_dis[0])),
            (self._torque_pub, cdr.vector3_cdr(stamp, ros.BODY_FRAME, self._truth_dis[1])),
            (self._health_pub, cdr.float_array_cdr(self.mixer.zeta_f, 'zeta_f')),
            (self._speed_pub, cdr.float_array_cdr(self._speeds, 'motor_speed_rad_s'))]

    def _on_truth_due(self) -> None:
        self._truth_due.cancel()
        self._flush_truth()

    def _flush_truth(self) -> None:
        """Publish the held ground truth (odometry first: the arrays take its stamp)."""
        out, self._truth_out = self._truth_out, []
        for pub, msg in out:
            pub.publish(msg)

    def _log_switches(self) -> None:
        """Log the plant's new switches (cable slack or taut, touchdowns, a crash)."""
        new = self.plant.transitions[self._switches_logged:]
        self._switches_logged += len(new)
        for t_s, what in new:
            if what == 'vehicle crashed':
                self.get_logger().error(f'{what} at {t_s:.2f} s: it stays on the floor')
            else:
                self.get_logger().info(f'{what} at {t_s:.2f} s')

    def _diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        flying = self._start_ns is not None
        st = self.plant.state
        extra = {} if self.px4 is None else {**self.px4.counters(), 'armed': self.px4.armed,
                                             'offboard': self.px4.offboard,
                                             'failsafe': self.px4.failsafe}
        values = {
            'sim_time_s': self._sim_ns * 1e-9, 'mocap_rate_hz': self.frames.rate_hz(),
            'mocap_frames_lost': self.mocap.frames_lost,
            'cmd_rate_hz': self.cmds.rate_hz(), 'commands_rejected': self.rejected_cmds,
            **self._release_late_ms.summary('frame_release_late_ms'),
            'position_m': np.round(st.position, 4).tolist(),
            'swing_deg': np.round(np.degrees(st.swing), 3).tolist(),
            'rotor_damage': self.mixer.damage_fraction.tolist(),
            'payload_position_m': np.round(self.plant.payload_position, 4).tolist(),
            'cable': self.plant.cable_mode, 'vehicle': self.plant.vehicle_mode, **extra}
        if self.plant.crashed:
            return 2, 'vehicle crashed into the floor', values
        if self.diverged:
            return 2, 'diverged: the vehicle left the stop box, the simulation has stopped', values
        return 0, 'flying' if flying else 'waiting for the first command', values

    def close(self) -> None:
        """Close the MAVLink link."""
        if self.px4 is not None:
            self.px4.close()


def main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run fts_aerial plant``."""
    return run(opened(PlantNode), argv)


if __name__ == '__main__':
    raise SystemExit(main())
