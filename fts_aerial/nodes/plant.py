"""``plant`` node: the simulated vehicle in real time.

It takes /fts/cmd (thrust and torque through the damaged mixer; each command acts from the
instant it arrived), integrates the plant (2)-(8) in RK4 substeps of at most 1 ms up to each
mocap frame's instant (and when the damage is changed), and publishes what a mocap system would
(/mocap/quad/pose, /mocap/payload/pose at ``scenario.mocap.rate_hz`` with noise, latency,
dropouts and payload occlusions), /fts/imu (body rate and attitude, as a flight controller
reports them) and ground truth on /sim/truth/..., /sim/rotor_health and /sim/motor_speeds.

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

import math
import time
from collections import deque
from typing import Any, Sequence

import numpy as np
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState, MultiDOFJointState
from std_msgs.msg import Float64MultiArray

from fts_aerial.core.damage import Mixer
from fts_aerial.core.params import ParamsError
from fts_aerial.core.plant import Plant, PlantState
from fts_aerial.core.so3 import exp_so3, rot_to_quat, rot_z, yaw_of
from fts_aerial.nodes.common import (Deadline, Diagnostics, RateMeter, WindowStats, declare,
                                     now_ns, poll_for, run, topic_qos, vehicle_parameters)
from fts_aerial.nodes.trace import StageTrace
from msg_adapters import cdr, ros

__all__ = ['PlantNode', 'main', 'windows_from_flat']

NS = 1_000_000_000
#: a frame's ground truth is published this long after its command arrived [s]
TRUTH_DELAY_S = 0.001


def windows_from_flat(values: Sequence[float], source: str, key: str) -> list[tuple[int, int]]:
    """[start, end, start, end, ...] in s -> [(start_ns, end_ns), ...] (checked)."""
    values = [float(v) for v in values]
    if len(values) % 2:
        raise ParamsError(source, key, 'needs pairs of start and end times [s]')
    out = []
    for i in range(0, len(values), 2):
        start, end = values[i], values[i + 1]
        if not (math.isfinite(start) and math.isfinite(end)) or end <= start or start < 0:
            raise ParamsError(source, f'{key}[{i}]', f'window {start}..{end} s is not valid')
        out.append((int(start * NS), int(end * NS)))
    return out


class PlantNode(Node):
    """Real-time simulated vehicle with blade damage."""

    def __init__(self) -> None:
        super().__init__('plant', namespace='/fts')
        source = f'node {self.get_fully_qualified_name()} parameters'
        self.vehicle = vehicle_parameters(self)
        s = 'scenario.'
        initial = declare(self, s + 'initial_position_m', [0.0, 0.0, 1.0],
                          'initial multirotor position, world [m]')
        yaw = declare(self, s + 'initial_yaw_rad', 0.0, 'initial yaw [rad]', dynamic_typing=True)
        times = declare(self, s + 'damage.time_s', [0.0], 'damage event times [s]')
        rotors = declare(self, s + 'damage.rotor', [0], 'damage event rotors (1..4; 0 = none)')
        fractions = declare(self, s + 'damage.fraction', [0.0], 'damage fractions Delta H / H')
        m = s + 'mocap.'
        self.mocap_rate_hz = declare(self, m + 'rate_hz', 100.0, 'mocap frame rate [Hz]',
                                     minimum=1.0, maximum=1000.0)
        self.pos_std = declare(self, m + 'position_noise_std_m', 0.0,
                               'white noise on mocap positions [m]', minimum=0.0, maximum=1.0,
                               dynamic_typing=True)
        self.rot_std = declare(self, m + 'orientation_noise_std_rad', 0.0,
                               'white noise on the mocap orientation [rad]', minimum=0.0,
                               maximum=1.0, dynamic_typing=True)
        self.latency_ns = int(NS * float(declare(self, m + 'latency_s', 0.0,
                                                 'capture-to-delivery latency [s]',
                                                 minimum=0.0, maximum=1.0,
                                                 dynamic_typing=True)))
        seed = declare(self, m + 'seed', 0, 'noise seed', dynamic_typing=True)
        self.lead_ns = int(NS * float(declare(self, 'frame_lead_s', 0.0015,
                                              'a frame is computed this long before its '
                                              'instant and released at it [s]', minimum=0.0,
                                              maximum=0.005)))
        self.spin_ns = int(NS * float(declare(self, 'frame_spin_s', 0.0003,
                                              'the last part of the wait for a frame\'s instant '
                                              'is spent polling the clock, as a sleep wakes '
                                              'up 0.1-0.5 ms late here [s]', minimum=0.0,
                                              maximum=0.002)))
        self.drop_p = declare(self, m + 'dropout_probability', 0.0,
                              'chance that a mocap frame is lost', minimum=0.0, maximum=1.0)
        drop_flat = declare(self, m + 'dropouts_s', [0.0],
                            'mocap dropout windows [start, end, ...] s from take-off ([0] none)')
        occl_flat = declare(self, m + 'payload_occlusions_s', [0.0],
                            'payload occlusion windows [start, end, ...] s ([0] none)')
        self.dropouts = [] if list(drop_flat) == [0.0] else \
            windows_from_flat(drop_flat, source, m + 'dropouts_s')
        self.occlusions = [] if list(occl_flat) == [0.0] else \
            windows_from_flat(occl_flat, source, m + 'payload_occlusions_s')
        self.rng = np.random.default_rng(int(seed))
        self.events = []
        for i, (t, rotor, frac) in enumerate(zip(times, rotors, fractions)):
            if int(rotor) == 0:
                continue
            if int(rotor) not in (1, 2, 3, 4) or not 0.0 <= float(frac) < 1.0 or float(t) < 0:
                raise ParamsError(source, f'{s}damage[{i}]',
                                  f'event (t={t}, rotor={rotor}, fraction={frac}) is not valid')
            self.events.append((int(float(t) * NS), int(rotor), float(frac)))
        self.events.sort()
        self.mixer = Mixer(self.vehicle)
        self.trace = StageTrace('plant')
        self.plant = Plant(self.vehicle, PlantState(position=np.array(initial, dtype=float),
                                                    rotation=rot_z(float(yaw))))
        declare(self, 'rotor_damage', [0.0, 0.0, 0.0, 0.0],
                'blade damage fraction Delta H / H of each rotor; set it to damage in flight')
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._wrench = (0.0, np.zeros(3))
        self._truth_dis = (np.zeros(3), np.zeros(3))
        self._speeds = np.zeros(4)
        self._start_ns: int | None = None
        self._sim_ns = 0
        self._pending: deque[tuple[int, Any, Any]] = deque()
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
        self._imu_pub = self.create_publisher(Imu, '/fts/imu', q('/fts/imu'))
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
        self.input = declare(self, 'input', 'ros', "'ros' (/fts/cmd) or 'mavlink' (SET_ATTITUDE_"
                             "TARGET through an emulated PX4)", read_only=True)
        self.px4 = None
        if self.input == 'ros':
            self.create_subscription(MultiDOFJointState, '/fts/cmd', self._on_cmd,
                                     q('/fts/cmd'), raw=True)
        elif self.input == 'mavlink':
            self._setup_mavlink(source)
        else:
            raise ParamsError(source, 'input', f"must be 'ros' or 'mavlink', got {self.input!r}")
        # from the moment shutdown starts no more frames: a frame the timer delivers late during
        # shutdown would carry a state integrated through a stale command into the bag
        self._closing = False
        self.context.on_shutdown(self._on_shutdown)
        self._frame_ns = int(round(NS / self.mocap_rate_hz))
        if self.lead_ns >= self._frame_ns // 2:
            raise ParamsError(source, 'frame_lead_s', 'must be below half the mocap period')
        self._frame_timer = self.create_timer(1.0 / self.mocap_rate_hz, self._on_frame)
        self._phase_timer: Any = None
        self._release_late_ms = WindowStats()  # release time - frame instant
        # a frame's ground truth leaves this long after its command came (the controller has
        # finished publishing by then), or at the next frame if no command comes
        self._truth_due = Deadline(self, TRUTH_DELAY_S, 1.0, self._on_truth_due)
        Diagnostics(self, self._diagnostics)
        self.get_logger().info(
            f'plant at {np.round(initial, 3).tolist()} m, mocap {self.mocap_rate_hz:.0f} Hz, '
            f'noise {self.pos_std * 1e3:.2f} mm / {math.degrees(self.rot_std):.3f} deg, '
            f'{len(self.events)} damage events; waiting for the first /fts/cmd')

    def _setup_mavlink(self, source: str) -> None:
        from fts_aerial.core.autopilot import AttitudeRateController
        from fts_aerial.nodes.mavlink_bridge import load_signing_key, open_connection
        from fts_aerial.nodes.px4_emulator import Px4Emulator
        from msg_adapters.mavlink import ThrustModel
        m = 'mavlink.'
        url = declare(self, m + 'url', 'udpin:127.0.0.1:14580', 'where the vehicle listens')
        sysid = declare(self, m + 'system_id', 1, 'vehicle system id', minimum=1, maximum=255)
        kind = declare(self, m + 'thrust_model', 'hover', 'hover or quadratic (as the bridge)')
        hover_throttle = declare(self, m + 'hover_throttle', 0.5, 'normalised hover thrust',
                                 minimum=0.05, maximum=0.95)
        loss = declare(self, m + 'loss_timeout_s', 1.0, 'offboard-loss failsafe after [s]',
                       minimum=0.05, maximum=10.0)
        self.failsafe_descent = declare(self, m + 'failsafe_descent_fraction', 0.1,
                                        'failsafe thrust below hover (fraction)', minimum=0.0,
                                        maximum=0.5)
        self.autopilot_dt = 1.0 / declare(self, m + 'autopilot_rate_hz', 500.0,
                                          'attitude controller rate [Hz]', minimum=50.0,
                                          maximum=1000.0)
        key_file = declare(self, m + 'signing_key_file', '', 'signing key (empty: off)')
        max_thrust = 4.0 * self.vehicle.thrust_coeff * self.vehicle.motor_speed_max_rad_s ** 2
        try:
            model = ThrustModel(kind, self.vehicle.hover_thrust_n, hover_throttle, max_thrust)
        except ValueError as exc:
            raise ParamsError(source, m + 'thrust_model', str(exc)) from exc
        conn = open_connection(url, system_id=sysid, component_id=1, source=source)
        self.px4 = Px4Emulator(conn, model, loss_timeout_s=loss,
                               signing_key=load_signing_key(key_file) if key_file else None,
                               logger=self.get_logger())
        self.autopilot = AttitudeRateController(self.vehicle.inertia)
        self.create_timer(1.0, self.px4.send_heartbeat)
        self.get_logger().info(f'MAVLink input on {url} (system {sysid}), thrust model {kind}')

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
        tau = self.autopilot.torque(st.rotation, st.angular_velocity, r_sp, w_ff, dt)
        self._set_wrench(thrust, tau)
        f, tau_act = self._wrench
        self.plant.step(f, tau_act, dt)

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
            if self.events and self.events[0][0] <= nxt:
                nxt = max(self.events[0][0], self._sim_ns)
            if nxt > self._sim_ns and self.px4 is not None:
                # autopilot in the loop: step in its periods
                step_ns = int(self.autopilot_dt * 1e9)
                nxt = min(nxt, self._sim_ns + step_ns)
                self._autopilot_step((nxt - self._sim_ns) * 1e-9)
                self._sim_ns = nxt
            elif nxt > self._sim_ns:
                f, tau = self._wrench
                self.plant.step(f, tau, (nxt - self._sim_ns) * 1e-9)
                self._sim_ns = nxt
            while self.events and self.events[0][0] <= self._sim_ns:
                _, rotor, frac = self.events.pop(0)
                self._apply_damage(rotor, frac)
        return now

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

    def _set_wrench(self, thrust: float, torque: Sequence[float]) -> None:
        out = self.mixer.apply(thrust, torque)
        self._wrench = (out.thrust_n, out.torque_nm)
        r = self.plant.state.rotation
        self._truth_dis = ((out.thrust_n - out.nominal_thrust_n) * r[:, 2],
                           out.torque_nm - out.nominal_torque_nm)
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
        self.get_logger().info(why)
        while self.events and self.events[0][0] <= 0:
            _, rotor, frac = self.events.pop(0)
            self._apply_damage(rotor, frac)

    def _phase_frames(self) -> None:
        if self._phase_timer is not None:
            self.destroy_timer(self._phase_timer)
            self._phase_timer = None
        self._frame_timer.reset()
        self._on_frame()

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

    def _lost(self, windows: list[tuple[int, int]]) -> bool:
        return any(a <= self._sim_ns < b for a, b in windows)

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
        # frames on an exact grid, as a mocap system's frame clock gives them: the timer fires
        # frame_lead_s before the grid instant (plus its jitter), the plant integrates up to the
        # instant (commands, arriving between frames, move the simulation on to the wall clock)
        # and the frame leaves at the instant
        grid = None
        if self._start_ns is not None:
            grid = round((now_ns(self) + self.lead_ns - self._start_ns) / self._frame_ns) * \
                self._frame_ns
            grid = max(grid, self._sim_ns)
        now = self._advance_to_now(grid)
        stamp = now if self._start_ns is None else self._start_ns + self._sim_ns
        st = self.plant.state
        rot = st.rotation
        if self.rot_std > 0:
            rot = rot @ exp_so3(self.rng.normal(0.0, self.rot_std, 3))
        noise = (lambda: self.rng.normal(0.0, self.pos_std, 3)) if self.pos_std > 0 \
            else (lambda: 0.0)
        quad = cdr.pose_cdr(stamp, st.position + noise(), rot_to_quat(rot))
        payload = cdr.pose_cdr(stamp, self.plant.payload_position + noise(), (1.0, 0.0, 0.0, 0.0))
        imu = cdr.imu_cdr(stamp, st.angular_velocity, rot_to_quat(st.rotation))
        dropped = self._lost(self.dropouts) or (self.drop_p > 0 and self.rng.random() <
                                                self.drop_p)
        if not dropped:
            self._pending.append((stamp + self.latency_ns,
                                  None if self._lost(self.occlusions) else payload, quad))
        if self._start_ns is not None:
            self._release_at(stamp)
        self._imu_pub.publish(imu)
        while self._pending and self._pending[0][0] <= stamp:
            release_ns, payload_msg, quad_msg = self._pending.popleft()
            if payload_msg is not None:
                self._payload_pub.publish(payload_msg)
            self._quad_pub.publish(quad_msg)
            self.trace.mark('frame_released', release_ns - self.latency_ns)  # its stamp
            self.frames.tick()
        if self.px4 is not None:
            self.px4.send_attitude(st.rotation, st.angular_velocity)
        if self._start_ns is None:
            return  # ground truth only from take-off on: t = 0 of a bag is the flight's start
        # ground truth of this frame (stamped with it) leaves TRUTH_DELAY_S after the frame's
        # command has come back: its six messages would otherwise take the CPU and the
        # recorder's attention while the estimator and the controller work on the frame, and
        # sent from the command's callback they delayed the controller's publication
        self._truth_out = [
            (self._odom_pub, cdr.odom_cdr(stamp, st)),
            (self._swing_pub, cdr.swing_cdr(stamp, st.swing, st.swing_rate)),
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

    def _diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        flying = self._start_ns is not None
        st = self.plant.state
        extra = {} if self.px4 is None else {**self.px4.counters(), 'armed': self.px4.armed,
                                             'offboard': self.px4.offboard,
                                             'failsafe': self.px4.failsafe}
        values = {
            'sim_time_s': self._sim_ns * 1e-9, 'mocap_rate_hz': self.frames.rate_hz(),
            'cmd_rate_hz': self.cmds.rate_hz(), 'commands_rejected': self.rejected_cmds,
            **self._release_late_ms.summary('frame_release_late_ms'),
            'position_m': np.round(st.position, 4).tolist(),
            'swing_deg': np.round(np.degrees(st.swing), 3).tolist(),
            'rotor_damage': self.mixer.damage_fraction.tolist(), **extra}
        return 0, 'flying' if flying else 'waiting for the first command', values

    def close(self) -> None:
        """Close the MAVLink link."""
        if self.px4 is not None:
            self.px4.close()


def main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run fts_aerial plant``."""
    return run(lambda _args: PlantNode(), argv)


if __name__ == '__main__':
    raise SystemExit(main())
