"""``controller`` node: FTDO + control on each new state, at most at the control rate.

In: /fts/state/odom, /fts/state/swing, /fts/goal, /fts/imu. Out: /fts/cmd (stamped with the
state it was computed from), /fts/disturbance/force (world), /fts/disturbance/torque (body).

Goals: a goal with a non-finite coordinate or outside the geofence box is rejected, logged and
counted; until a valid goal arrives the vehicle holds the position where the controller took
over. It takes over only once something that applies the commands subscribes to /fts/cmd (the
plant or the MAVLink bridge): an observer fed with commands nobody applies winds up. Subscribers
named in ``cmd_monitors`` (our recorder's data node /fts/recorder_data, ``ros2 bag record``'s
/rosbag2_recorder, /foxglove_bridge) only watch; to re-run the controller open loop on a
replayed bag, with only a recorder listening, set it to ``['']``. With ``goal_wait_s`` > 0
(simulations whose plant waits frozen for the first command) it takes over only once a goal is
there or that time has passed.

Safe behaviour when the state goes stale (no state for ``stale_timeout_s``, 50 ms by default):
the controller stops computing from the old state and instead, at the control rate, commands a
level attitude at the current yaw (from the IMU orientation) with the last hover thrust, i.e.
(M+m)(g - a_dis_hat_z) with the blade-damage compensation, reduced by
``failsafe.descent_fraction`` so that the vehicle sinks slowly. Without a recent IMU
orientation it publishes nothing, leaving the plant or the flight controller's own failsafe in
charge. When states return, normal control resumes with the disturbance estimates kept (only
the observer's integrators restart).

Release phase (``cmd_release.percentile``, 95 by default; 0 publishes each command the moment
it is computed): each command leaves at its state's stamp plus the 95th percentile of how long
the last 200 commands took to be ready (:class:`fts_aerial.core.timing.ReleaseClock`), held at
most ``cmd_release.max_hold_s`` (1.5 ms). So the commands keep the mocap frames' period instead
of passing on the variation of everything before them; the few ready later leave at once. The
hold polls the clock instead of sleeping (a sleep ends 0.1-0.5 ms late here and leaves the node
cold for the publication), for 0.15-0.3 ms of CPU a frame on average. The diagnostics report the
phase (``release_phase_ms``).
"""

from __future__ import annotations

import time
from enum import Enum
from typing import Any, Sequence

import numpy as np
from geometry_msgs.msg import PointStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState, MultiDOFJointState
from std_msgs.msg import Bool

from fts_aerial.core import vec3
from fts_aerial.core.controllers import (CONTROLLERS, ControlStep, hover_thrust_estimate,
                                         level_hold, make_controller)
from fts_aerial.core.params import ParamsError
from fts_aerial.core.plant import StateFloats
from fts_aerial.core.so3 import quat_to_rot
from fts_aerial.core.timing import ReleaseClock
from fts_aerial.core.vec3 import Vec3
from fts_aerial.nodes.common import (CdrInputs, Deadline, Diagnostics, RateMeter, WindowStats,
                                     declare, gains_parameters, now_ns, poll_for, run, topic_qos,
                                     vehicle_parameters)
from fts_aerial.nodes.trace import StageTrace
from msg_adapters import cdr, ros

__all__ = ['ControllerNode', 'Mode', 'main']

NS = 1_000_000_000


class Mode(Enum):
    """What the controller is doing."""

    WAITING = 'waiting for state'
    HOLD = 'holding the take-over position (no valid goal)'
    GOAL = 'flying to the goal'
    FAILSAFE = 'state stale: level attitude, descending'
    SILENT = 'state and IMU stale: not commanding'


class ControllerNode(Node):
    """FTDO + proposed / pd_ftdo / ec control."""

    def __init__(self) -> None:
        # no parameter services: parameters come from the files at start, and six fewer
        # entities in the wait set take a millisecond off the p99 latency of this hop
        super().__init__('controller', namespace='/fts', start_parameter_services=False)
        self.vehicle = vehicle_parameters(self)
        self.gains = gains_parameters(self)
        ctype = declare(self, 'controller_type', 'proposed',
                        f'one of {", ".join(CONTROLLERS)}', read_only=True)
        if ctype not in CONTROLLERS:
            raise ParamsError(f'node {self.get_fully_qualified_name()} parameters',
                              'controller_type', f'must be one of {", ".join(CONTROLLERS)}, '
                              f'got {ctype!r}')
        self.fence_min = np.array(declare(self, 'geofence.min_m', [-5.0, -5.0, 0.0],
                                          'geofence box lower corner, world [m]'), dtype=float)
        self.fence_max = np.array(declare(self, 'geofence.max_m', [5.0, 5.0, 4.0],
                                          'geofence box upper corner, world [m]'), dtype=float)
        if self.fence_min.shape != (3,) or self.fence_max.shape != (3,) or \
                not np.all(self.fence_min < self.fence_max):
            raise ParamsError(f'node {self.get_fully_qualified_name()} parameters',
                              'geofence.min_m', 'need three values below geofence.max_m')
        self.stale_timeout_s = declare(self, 'stale_timeout_s', 0.05,
                                       'no state for this long -> failsafe [s]', minimum=0.005,
                                       maximum=2.0)
        self.swing_timeout_s = declare(self, 'swing_timeout_s', 0.25,
                                       'swing older than this is taken as zero [s]',
                                       minimum=0.0, maximum=5.0)
        self.descent_fraction = declare(self, 'failsafe.descent_fraction', 0.05,
                                        'failsafe thrust below the hover thrust (fraction)',
                                        minimum=0.0, maximum=0.5)
        self.imu_timeout_s = declare(self, 'failsafe.imu_timeout_s', 0.1,
                                     'IMU orientation older than this is not used [s]',
                                     minimum=0.001, maximum=2.0)
        self.goal_wait_s = declare(self, 'goal_wait_s', 0.0,
                                   'wait this long for a goal before taking over (and holding '
                                   'the position) [s]; for simulations that start frozen',
                                   minimum=0.0, maximum=60.0)
        self._first_state_rx: float | None = None
        self._no_consumer_logged = False
        self.cmd_monitors = set(declare(
            self, 'cmd_monitors', ['/fts/recorder_data', '/rosbag2_recorder', '/foxglove_bridge'],
            'nodes (fully qualified) whose /fts/cmd subscription does not apply the commands',
            read_only=True))
        self._cmd_matched = -1  # /fts/cmd subscriptions when the consumers were last counted
        self._cmd_consumers = 0
        self.require_offboard = declare(self, 'require_offboard_active', False,
                                        'observer runs only while /fts/vehicle/offboard_active '
                                        'is true (commands stream regardless)')
        self.offboard_active = False
        self._release = ReleaseClock(
            declare(self, 'cmd_release.percentile', 95.0,
                    'each command leaves at its stamp + this percentile of recent readiness '
                    '(0: as soon as computed)', minimum=0.0, maximum=100.0, read_only=True),
            window=200,
            max_hold_ns=int(NS * declare(self, 'cmd_release.max_hold_s', 0.0015,
                                         'longest a computed command is held [s]',
                                         minimum=0.0, maximum=0.005, read_only=True)))
        self.create_subscription(Bool, '/fts/vehicle/offboard_active', self._on_offboard,
                                 topic_qos('/fts/vehicle/offboard_active'))
        self.core = make_controller(ctype, self.vehicle, self.gains)
        self.trace = StageTrace('controller')
        self.period_ns = int(round(NS / self.gains.rate_hz))
        self._cmd_pub = self.create_publisher(MultiDOFJointState, '/fts/cmd',
                                              topic_qos('/fts/cmd'))
        self._force_pub = self.create_publisher(Vector3Stamped, '/fts/disturbance/force',
                                                topic_qos('/fts/disturbance/force'))
        self._torque_pub = self.create_publisher(Vector3Stamped, '/fts/disturbance/torque',
                                                 topic_qos('/fts/disturbance/torque'))
        # the control path is taken and published as CDR (msg_adapters.cdr)
        self._inputs = CdrInputs(self)
        # swing before odom: when both of a frame are ready together, the executor takes them
        # in creation order, and the odometry that triggers the update must find its swing
        self._inputs.subscribe(JointState, '/fts/state/swing', cdr.swing_from_cdr, self._on_swing,
                               topic_qos('/fts/state/swing'))
        self._inputs.subscribe(Odometry, '/fts/state/odom', cdr.odom_parts_from_cdr,
                               self._on_odom, topic_qos('/fts/state/odom'))
        self.create_subscription(PointStamped, '/fts/goal', self._on_goal, topic_qos('/fts/goal'))
        # the IMU attitude is only needed by the failsafe: read then, it never wakes the node
        self._imu_sub = self._inputs.polled(Imu, '/fts/imu', cdr.imu_from_cdr,
                                            topic_qos('/fts/imu'))
        # restarted by every state: fires once the state is stale, then every half period for
        # the failsafe commands
        self._watchdog = Deadline(self, self.stale_timeout_s, self.period_ns * 1e-9 / 2.0,
                                  self._on_stale)
        self.mode = Mode.WAITING
        self.goal: Vec3 | None = None  # [m] world
        self.hold_position: Vec3 | None = None
        self.goals_accepted = 0
        self.goals_rejected = 0
        self.non_finite_outputs = 0
        self.states_skipped = 0
        self._swing: tuple[int, tuple[float, float], tuple[float, float]] | None = None
        self._imu: tuple[float, np.ndarray, np.ndarray | None] | None = None
        self._last_state_stamp: int | None = None
        self._last_state_rx = 0.0
        self._last_out: ControlStep | None = None
        self._rate = RateMeter()
        self._latency_ms = WindowStats()
        self._compute_ms = WindowStats()
        self._period_error_ms = WindowStats()
        self._last_publish_ns: int | None = None
        self.swing_missing = 0
        Diagnostics(self, self._diagnostics)
        self.get_logger().info(f'{ctype} controller at {self.gains.rate_hz:.0f} Hz, '
                               f'geofence {self.fence_min.tolist()} .. {self.fence_max.tolist()}')

    # inputs -------------------------------------------------------------------------------------
    def _on_goal(self, msg: Any) -> None:
        _, goal, frame = ros.goal_from_msg(msg)
        why = None
        if not np.all(np.isfinite(goal)):
            why = 'non-finite coordinate'
        elif frame not in ('', ros.WORLD_FRAME):
            why = f'frame {frame!r} is not {ros.WORLD_FRAME!r}'
        elif np.any(goal < self.fence_min) or np.any(goal > self.fence_max):
            why = (f'outside the geofence {self.fence_min.tolist()} .. '
                   f'{self.fence_max.tolist()}')
        if why is not None:
            self.goals_rejected += 1
            self.get_logger().warning(f'goal {goal.tolist()} rejected: {why}')
            return
        self.goal = vec3.vec(goal)
        self.goals_accepted += 1
        self.get_logger().info(f'goal {goal.tolist()} accepted')

    def _on_offboard(self, msg: Any) -> None:
        if bool(msg.data) != self.offboard_active:
            self.get_logger().info(f'vehicle offboard active: {bool(msg.data)}')
        self.offboard_active = bool(msg.data)

    def _on_swing(self, swing: tuple[int, tuple[float, float], tuple[float, float]]) -> None:
        self._swing = swing
        self.trace.mark('swing_rx', swing[0])

    def _read_imu(self) -> None:
        """Keep the newest finite IMU sample that came (its age from its stamp)."""
        for stamp, omega, quat in self._imu_sub.take_all():
            if np.all(np.isfinite(omega)) and (quat is None or np.all(np.isfinite(quat))):
                age_s = max(0.0, (now_ns(self) - stamp) * 1e-9)
                self._imu = (time.monotonic() - age_s, omega, quat)

    def _on_odom(self, odom: tuple[int, StateFloats]) -> None:
        t_rx = time.monotonic()
        t_rx_ns = now_ns(self)
        stamp, state = odom
        self.trace.mark('odom_rx', stamp)
        if self._first_state_rx is None:
            self._first_state_rx = t_rx
        if self.goal is None and t_rx - self._first_state_rx < self.goal_wait_s:
            return  # not taken over yet: waiting for a goal
        if self._count_cmd_consumers() == 0:
            # nobody applies the commands yet (plant or bridge not matched): running the
            # observer on inputs that are never applied would wind its estimate up
            if not self._no_consumer_logged:
                self.get_logger().warning('nothing that applies /fts/cmd has subscribed yet: '
                                          'not controlling')
                self._no_consumer_logged = True
            self._last_state_stamp = None
            return
        if self._last_state_stamp is not None:
            if stamp - self._last_state_stamp < self.period_ns // 2:
                self.states_skipped += 1  # faster than the control rate: decimate
                return
        swing, swing_rate = (0.0, 0.0), (0.0, 0.0)
        if self._swing is not None and \
                abs(stamp - self._swing[0]) <= self.swing_timeout_s * NS:
            swing, swing_rate = self._swing[1], self._swing[2]
        else:
            self.swing_missing += 1
        if self._last_state_stamp is None:
            self.core.reset()  # taking over
            dt = self.period_ns * 1e-9
        elif stamp - self._last_state_stamp > self.stale_timeout_s * NS or \
                self.mode in (Mode.FAILSAFE, Mode.SILENT):
            if self.mode in (Mode.FAILSAFE, Mode.SILENT):
                self.get_logger().info('state is back: control resumes (disturbance estimates '
                                       'kept)')
            self.core.resync()  # the blade damage did not go away with the gap
            dt = self.period_ns * 1e-9
        else:
            dt = (stamp - self._last_state_stamp) * 1e-9
        self._last_state_stamp = stamp
        self._last_state_rx = t_rx
        self._watchdog.restart()
        if self.hold_position is None:
            self.hold_position = state.position
        goal = self.goal if self.goal is not None else self.hold_position
        self.mode = Mode.GOAL if self.goal is not None else Mode.HOLD
        if self.require_offboard and not self.offboard_active:
            # the commands do not reach the rotors yet (disarmed, not in OFFBOARD): an observer
            # running on them would wind up
            self.core.reset()
        out = self.core.step(state.position, state.velocity, state.rotation,
                             state.angular_velocity, swing, swing_rate, goal, dt)
        if not out.is_finite():
            self.non_finite_outputs += 1
            self.get_logger().error('controller produced a non-finite command: not sent; '
                                    'observer restarted')
            self.core.reset()
            return
        self._last_out = out
        t_ready = now_ns(self)
        poll_for(self._release.release_ns(stamp, t_ready) - t_ready)
        t_pub = self._publish(stamp, out)
        self._compute_ms.add((t_ready - t_rx_ns) * 1e-6)  # state taken -> command ready
        self._latency_ms.add((t_pub - stamp) * 1e-6)
        if self._last_publish_ns is not None and dt <= 1.5 * self.period_ns * 1e-9:
            self._period_error_ms.add(abs((t_pub - self._last_publish_ns) * 1e-6 - dt * 1e3))
        self._last_publish_ns = t_pub

    def _count_cmd_consumers(self) -> int:
        """Subscribers of /fts/cmd that are not ``cmd_monitors`` (graph read on changes only)."""
        matched = self._cmd_pub.get_subscription_count()
        if matched != self._cmd_matched:
            infos = self.get_subscriptions_info_by_topic('/fts/cmd')
            # an endpoint is discovered before its node's name: until the name is known it
            # counts as nothing, and the graph is read again at the next state
            known = [i for i in infos if not i.node_name.startswith('_NODE_NAME_UNKNOWN')]
            if len(known) == len(infos):
                self._cmd_matched = matched
            self._cmd_consumers = sum(
                1 for info in known
                if f'{info.node_namespace.rstrip("/")}/{info.node_name}' not in self.cmd_monitors)
        return self._cmd_consumers

    def _publish(self, stamp: int, out: ControlStep) -> int:
        """Publish the command, then the estimates; the time the command left [ns]."""
        self._cmd_pub.publish(cdr.cmd_cdr(stamp, out))
        t_cmd = now_ns(self)
        self.trace.mark('cmd_published', stamp)
        self._force_pub.publish(cdr.vector3_cdr(stamp, ros.WORLD_FRAME,
                                                out.force_disturbance_hat_n))
        self._torque_pub.publish(cdr.vector3_cdr(stamp, ros.BODY_FRAME,
                                                 out.torque_disturbance_hat_nm))
        self._rate.tick()
        return t_cmd

    # safety -------------------------------------------------------------------------------------
    def _on_stale(self) -> None:
        if self._last_state_stamp is None:
            return
        now = time.monotonic()
        if now - self._last_state_rx <= self.stale_timeout_s:
            return
        # only once per control period
        if now - getattr(self, '_last_failsafe', 0.0) < self.period_ns * 1e-9 * 0.95:
            return
        self._last_failsafe = now
        self._read_imu()
        imu = self._imu
        if imu is None or imu[2] is None or now - imu[0] > self.imu_timeout_s:
            if self.mode is not Mode.SILENT:
                self.get_logger().error('state and IMU orientation stale: no command sent')
            self.mode = Mode.SILENT
            return
        if self.mode is not Mode.FAILSAFE:
            self.get_logger().error(f'no state for {1e3 * (now - self._last_state_rx):.0f} ms:'
                                    ' failsafe (level attitude, descending)')
        self.mode = Mode.FAILSAFE
        last = self._last_out
        force_hat = vec3.ZERO if last is None else last.force_disturbance_hat_n
        tau_hat = vec3.ZERO if last is None else last.torque_disturbance_hat_nm
        hover = hover_thrust_estimate(self.vehicle, np.array(force_hat))
        thrust, torque, r_d = level_hold(self.vehicle, self.gains, quat_to_rot(imu[2]), imu[1],
                                         hover * (1.0 - self.descent_fraction),
                                         np.array(tau_hat))
        position = self.hold_position if last is None else last.virtual_goal_m
        out = ControlStep(thrust_n=thrust, torque_nm=vec3.vec(torque),
                          rotation_desired=vec3.mat(r_d), angular_velocity_desired=vec3.ZERO,
                          virtual_goal_m=vec3.vec(position), force_disturbance_hat_n=force_hat,
                          torque_disturbance_hat_nm=tau_hat, f_gamma_n=vec3.ZERO)
        if out.is_finite():
            self._publish(now_ns(self), out)

    def _diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        level = {Mode.WAITING: 1, Mode.HOLD: 0, Mode.GOAL: 0, Mode.FAILSAFE: 2,
                 Mode.SILENT: 2}[self.mode]
        goal = list(self.goal) if self.goal is not None else None
        return level, self.mode.value, {
            'controller_type': self.core.name, 'cmd_rate_hz': self._rate.rate_hz(),
            'commands_published': self._rate.total,
            **self._latency_ms.summary('latency_ms'), **self._compute_ms.summary('compute_ms'),
            **self._period_error_ms.summary('period_error_ms'), 'goal_m': goal,
            'goals_accepted': self.goals_accepted, 'goals_rejected': self.goals_rejected,
            'states_skipped': self.states_skipped, 'swing_missing': self.swing_missing,
            'rejected_malformed': self._inputs.total_rejected,
            'non_finite_outputs': self.non_finite_outputs,
            'release_phase_ms': None if (phase := self._release.phase_ns()) is None
            else phase * 1e-6}


def main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run fts_aerial controller``."""
    return run(lambda _args: ControllerNode(), argv)


if __name__ == '__main__':
    raise SystemExit(main())
