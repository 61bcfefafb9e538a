"""``controller`` node: FTDO + control on each new state, at most at the control rate.

In: /fts/state/odom, /fts/state/swing, /fts/goal, /fts/imu. Out: /fts/cmd (stamped with the
state it was computed from), /fts/disturbance/force (world), /fts/disturbance/torque (body).

Thin: what the controller does with states, goals and IMU samples (take-over, hold until a
goal, geofence, decimation to the control rate, resync after a gap, the stale-state failsafe)
is :class:`fts_aerial.core.supervisor.Supervisor`, which the offline runner drives too. The node
adds what needs the graph: it tells the supervisor whether something that applies the commands
subscribes to /fts/cmd (the plant or the MAVLink bridge; subscribers named in ``cmd_monitors``,
e.g. our recorder's /fts/recorder_data, ``ros2 bag record``'s /rosbag2_recorder and
/foxglove_bridge, only watch; to re-run the controller open loop on a replayed bag set it to
``['']``) and, with ``require_offboard_active``, whether /fts/vehicle/offboard_active is true.
A watchdog restarted by every state calls the failsafe once the state is stale
(``stale_timeout_s``), then every half period.

Parameters: ``vehicle.*``, ``gains.*`` and the settings of ``controller.yaml``, read strictly
(:func:`controller_config`): a missing, unknown, mistyped or out-of-range key stops the node
with one line naming the files and the key.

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
from typing import Any, Sequence

from geometry_msgs.msg import PointStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState, MultiDOFJointState
from std_msgs.msg import Bool

from fts_aerial.core.controllers import CONTROLLERS, ControlStep, make_controller
from fts_aerial.core.node_params import NodeParameters
from fts_aerial.core.params import (ControllerGains, VehicleParams, gains_from_mapping,
                                    vehicle_from_mapping)
from fts_aerial.core.plant import StateFloats
from fts_aerial.core.supervisor import (ControllerSettings, Mode, Supervisor,
                                        controller_settings_from_mapping)
from fts_aerial.core.timing import NS, ReleaseClock
from fts_aerial.nodes.clock import Deadline, now_ns, poll_for
from fts_aerial.nodes.diagnostics import Diagnostics, RateMeter, WindowStats
from fts_aerial.nodes.entry import run
from fts_aerial.nodes.inputs import CdrInputs
from fts_aerial.nodes.params import node_parameters
from fts_aerial.nodes.qos import topic_qos
from fts_aerial.nodes.trace import StageTrace
from msg_adapters import cdr, ros

__all__ = ['ControllerNode', 'Mode', 'controller_config', 'main']


def controller_config(params: NodeParameters
                      ) -> tuple[VehicleParams, ControllerGains, ControllerSettings]:
    """The controller's vehicle, gains and settings (strict; ParamsError names the key)."""
    source = params.source
    vehicle = vehicle_from_mapping(params.section('vehicle'), source)
    gains = gains_from_mapping(params.section('gains'), source)
    own = params.mapping(k for k in params.values if k not in ('vehicle', 'gains'))
    settings = controller_settings_from_mapping(own, source, controllers=tuple(CONTROLLERS))
    params.finish()
    return vehicle, gains, settings


class ControllerNode(Node):
    """FTDO + proposed / pd_ftdo / ec control."""

    def __init__(self, args: Sequence[str] = ()) -> None:
        # no parameter services: parameters come from the files at start, and six fewer
        # entities in the wait set take a millisecond off the p99 latency of this hop
        super().__init__('controller', namespace='/fts', start_parameter_services=False)
        self.vehicle, self.gains, settings = controller_config(node_parameters(self, args))
        self.settings = settings
        self.cmd_monitors = set(settings.cmd_monitors)
        self.require_offboard = settings.require_offboard_active
        self._cmd_matched = -1  # /fts/cmd subscriptions when the consumers were last counted
        self._cmd_consumers = 0
        self.offboard_active = False
        self._release = ReleaseClock(settings.release_percentile, window=200,
                                     max_hold_ns=int(NS * settings.release_max_hold_s))
        self.create_subscription(Bool, '/fts/vehicle/offboard_active', self._on_offboard,
                                 topic_qos('/fts/vehicle/offboard_active'))
        self.core = make_controller(settings.controller_type, self.vehicle, self.gains)
        self.supervisor = Supervisor(self.core, settings.supervisor, on_event=self._log_event)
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
        sp = settings.supervisor
        self._watchdog = Deadline(self, sp.stale_timeout_s, self.period_ns * 1e-9 / 2.0,
                                  self._on_stale)
        self._rate = RateMeter()
        self._latency_ms = WindowStats()
        self._compute_ms = WindowStats()
        self._period_error_ms = WindowStats()
        self._last_publish_ns: int | None = None
        Diagnostics(self, self._diagnostics)
        self.get_logger().info(f'{settings.controller_type} controller at '
                               f'{self.gains.rate_hz:.0f} Hz, geofence {list(sp.fence_min_m)} .. '
                               f'{list(sp.fence_max_m)}')

    def _log_event(self, level: str, text: str) -> None:
        # one call site per severity: rclpy refuses a site whose severity changes
        log = self.get_logger()
        if level == 'error':
            log.error(text)
        elif level == 'warning':
            log.warning(text)
        else:
            log.info(text)

    @property
    def mode(self) -> Mode:
        """What the controller is doing (the supervisor's mode)."""
        return self.supervisor.mode

    # inputs -------------------------------------------------------------------------------------
    def _on_goal(self, msg: Any) -> None:
        _, goal, frame = ros.goal_from_msg(msg)
        self.supervisor.set_goal(goal, frame)

    def _on_offboard(self, msg: Any) -> None:
        if bool(msg.data) != self.offboard_active:
            self.get_logger().info(f'vehicle offboard active: {bool(msg.data)}')
        self.offboard_active = bool(msg.data)

    def _on_swing(self, swing: tuple[int, tuple[float, float], tuple[float, float]]) -> None:
        self.supervisor.on_swing(*swing)
        self.trace.mark('swing_rx', swing[0])

    def _read_imu(self) -> None:
        """Hand the IMU samples that came to the supervisor (their age from their stamps)."""
        for stamp, omega, quat in self._imu_sub.take_all():
            age_s = max(0.0, (now_ns(self) - stamp) * 1e-9)
            self.supervisor.on_imu(time.monotonic() - age_s, omega, quat)

    def _on_odom(self, odom: tuple[int, StateFloats]) -> None:
        t_rx = time.monotonic()
        t_rx_ns = now_ns(self)
        stamp, state = odom
        self.trace.mark('odom_rx', stamp)
        sup = self.supervisor
        dt = sup.last_dt_s(stamp)
        out = sup.on_state(t_rx, stamp, state, consumers=self._count_cmd_consumers() > 0,
                           offboard=self.offboard_active or not self.require_offboard)
        if sup.last_state_stamp_ns == stamp:
            self._watchdog.restart()  # the state was taken
        if out is None:
            return
        t_ready = now_ns(self)
        poll_for(self._release.release_ns(stamp, t_ready) - t_ready)
        t_pub = self._publish(stamp, out)
        self._compute_ms.add((t_ready - t_rx_ns) * 1e-6)  # state taken -> command ready
        self._latency_ms.add((t_pub - stamp) * 1e-6)
        if self._last_publish_ns is not None and dt is not None and \
                dt <= 1.5 * self.period_ns * 1e-9:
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
        self._read_imu()
        out = self.supervisor.on_tick(time.monotonic())
        if out is not None:
            self._publish(now_ns(self), out)

    def _diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        sup = self.supervisor
        return sup.level(), sup.mode.value, {
            'controller_type': self.core.name, 'cmd_rate_hz': self._rate.rate_hz(),
            'commands_published': self._rate.total,
            **self._latency_ms.summary('latency_ms'), **self._compute_ms.summary('compute_ms'),
            **self._period_error_ms.summary('period_error_ms'),
            'goal_m': None if sup.goal is None else list(sup.goal),
            'goals_accepted': sup.goals_accepted, 'goals_rejected': sup.goals_rejected,
            'states_skipped': sup.states_skipped, 'swing_missing': sup.swing_missing,
            'rejected_malformed': self._inputs.total_rejected,
            'non_finite_outputs': sup.non_finite_outputs,
            'failsafe_commands': sup.failsafe_commands,
            'release_phase_ms': None if (phase := self._release.phase_ns()) is None
            else phase * 1e-6}


def main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run fts_aerial controller``."""
    return run(ControllerNode, argv)


if __name__ == '__main__':
    raise SystemExit(main())
