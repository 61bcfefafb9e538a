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

Flight phases (``flight.enabled: true``; default false: airborne from the start, as before):
:class:`fts_aerial.core.flight.FlightPhases` runs take-off, mission, landing and abort
(docs/flight.md). Each state feeds it the vehicle state, the cable status of /fts/state/swing
(joints ``cable_length``, ``payload_height``) and whether the vehicle is armed and in offboard
(/fts/vehicle/offboard_active; with no publisher of that topic, as in the ``sim`` profile, once
something applies /fts/cmd). Its setpoint is the supervisor's goal; the swing goes to the control
law only with the cable taut and the payload off the floor (zero otherwise); where it cuts the
thrust the node publishes a level zero-thrust command (the observer held reset) and no failsafe
command. The phase goes out on /fts/flight/phase (latched) and in the diagnostics (``phase``).
Services /fts/flight/takeoff, /fts/flight/land, /fts/flight/abort (std_srvs/Trigger) answer
success false with the reason where the phase refuses; /fts/goal is taken only in mission
(``goals_refused_phase`` counts the others). The take-off height is the parameter
``flight.takeoff_height_m``, which ``fts-flight takeoff --height H`` sets through the
parameter services (started only with the phases) before it calls the take-off.
"""

from __future__ import annotations

from typing import Any, Sequence

from geometry_msgs.msg import PointStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_service import ParameterService
from sensor_msgs.msg import Imu, JointState, MultiDOFJointState
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from fts_aerial.core.controllers import CONTROLLERS, ControlStep, make_controller
from fts_aerial.core.flight import (FlightCommand, FlightParams, FlightPhases, Phase,
                                    cut_thrust_step, flight_params_from_fields, supervise_phase)
from fts_aerial.core.node_params import ROS_KEYS, NodeParameters
from fts_aerial.core.params import (ControllerGains, Fields, VehicleParams, gains_from_mapping,
                                    vehicle_from_mapping)
from fts_aerial.core.plant import StateFloats
from fts_aerial.core.supervisor import (ControllerSettings, Mode, Supervisor,
                                        controller_settings_from_mapping)
from fts_aerial.core.timing import NS, ReleaseClock
from fts_aerial.nodes.clock import Deadline, clock_s, now_ns, poll_for
from fts_aerial.nodes.diagnostics import Diagnostics, RateMeter, WindowStats
from fts_aerial.nodes.entry import run
from fts_aerial.nodes.inputs import CdrInputs
from fts_aerial.nodes.lockstep import sim_time
from fts_aerial.nodes.params import declare, node_parameters
from fts_aerial.nodes.qos import topic_qos
from fts_aerial.nodes.trace import StageTrace
from msg_adapters import cdr, ros

__all__ = ['ControllerNode', 'Mode', 'controller_config', 'main']


def controller_config(params: NodeParameters
                      ) -> tuple[VehicleParams, ControllerGains, ControllerSettings,
                                 FlightParams]:
    """The controller's vehicle, gains, settings and flight phases (strict; ParamsError).

    The ``flight:`` section may be left out (:data:`fts_aerial.core.flight.FLIGHT_DEFAULTS`).
    """
    source = params.source
    vehicle = vehicle_from_mapping(params.section('vehicle'), source)
    gains = gains_from_mapping(params.section('gains'), source)
    own = params.mapping(k for k in params.values
                         if k not in ('vehicle', 'gains', 'flight', *ROS_KEYS))
    settings = controller_settings_from_mapping(own, source, controllers=tuple(CONTROLLERS))
    section = params.section('flight') if params.has('flight') else {}
    flight = flight_params_from_fields(Fields(section, source, 'flight.'),
                                       cable_length_m=vehicle.cable_length_m)
    params.finish()
    return vehicle, gains, settings, flight


class ControllerNode(Node):
    """FTDO + proposed / pd_ftdo / ec control."""

    #: on simulated time it answers in lockstep (fts_aerial.nodes.lockstep)
    LOCKSTEP = True

    def __init__(self, args: Sequence[str] = ()) -> None:
        # no parameter services: parameters come from the files at start, and six fewer
        # entities in the wait set take a millisecond off the p99 latency of this hop
        super().__init__('controller', namespace='/fts', start_parameter_services=False)
        self.vehicle, self.gains, settings, flight = controller_config(
            node_parameters(self, args))
        self.settings = settings
        self.cmd_monitors = set(settings.cmd_monitors)
        self.require_offboard = settings.require_offboard_active
        self._cmd_matched = -1  # /fts/cmd subscriptions when the consumers were last counted
        self._cmd_consumers = 0
        self.offboard_active = False
        # on simulated time a command leaves when it is ready: holding the wall clock would
        # only slow the graph, and the release's phase is the wall clock's
        self.sim = sim_time(self)
        self._release = ReleaseClock(0.0 if self.sim else settings.release_percentile,
                                     window=200,
                                     max_hold_ns=int(NS * settings.release_max_hold_s))
        self._offboard_sub = self.create_subscription(
            Bool, '/fts/vehicle/offboard_active', self._on_offboard,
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
        self._inputs = CdrInputs(self, buffered=self.sim)
        # swing before odom: when both of a frame are ready together, the executor takes them
        # in creation order, and the odometry that triggers the update must find its swing
        self.flight: FlightPhases | None = None
        if flight.enabled:
            self.flight = FlightPhases(flight, cable_length_m=self.vehicle.cable_length_m,
                                       max_height_m=settings.supervisor.fence_max_m[2],
                                       on_event=self._log_event)
        self._swing_rx: tuple[int, tuple[float, float], tuple[float, float]] | None = None
        self._cable_rx: tuple[float, float] | None = None
        self.goals_refused_phase = 0
        self._armed_seen = False
        if self.flight is None:
            self._inputs.subscribe(JointState, '/fts/state/swing', cdr.swing_from_cdr,
                                   self._on_swing, topic_qos('/fts/state/swing'))
        else:
            self._inputs.subscribe(JointState, '/fts/state/swing', cdr.swing_cable_from_cdr,
                                   self._on_swing_cable, topic_qos('/fts/state/swing'))
        self._inputs.subscribe(Odometry, '/fts/state/odom', cdr.odom_parts_from_cdr,
                               self._on_odom, topic_qos('/fts/state/odom'))
        self.create_subscription(PointStamped, '/fts/goal', self._on_goal, topic_qos('/fts/goal'))
        # the IMU attitude is only needed by the failsafe: read then, it never wakes the node
        self._imu_sub = self._inputs.polled(Imu, '/fts/imu', cdr.imu_from_cdr,
                                            topic_qos('/fts/imu'))
        # restarted by every state: fires once the state is stale (older than the timeout by
        # 1 ns, core.loop.next_event_ns's rule), then every half period for the failsafe
        # commands
        sp = settings.supervisor
        self._watchdog = Deadline(self, sp.stale_timeout_s + 1e-9, self.period_ns * 1e-9 / 2.0,
                                  self._on_stale)
        self._rate = RateMeter(clock_s(self))
        self._latency_ms = WindowStats()
        self._compute_ms = WindowStats()
        self._period_error_ms = WindowStats()
        self._last_publish_ns: int | None = None
        if self.flight is not None:
            self._open_flight()
        Diagnostics(self, self._diagnostics)
        self.get_logger().info(f'{settings.controller_type} controller at '
                               f'{self.gains.rate_hz:.0f} Hz, geofence {list(sp.fence_min_m)} .. '
                               f'{list(sp.fence_max_m)}')

    def _open_flight(self) -> None:
        """The phase topic, the three services and the take-off height parameter."""
        assert self.flight is not None
        self._phase_pub = self.create_publisher(String, '/fts/flight/phase',
                                                topic_qos('/fts/flight/phase'))
        self._phase_sent: str | None = None
        self.create_service(Trigger, '/fts/flight/takeoff', self._on_takeoff)
        self.create_service(Trigger, '/fts/flight/land', self._on_land)
        self.create_service(Trigger, '/fts/flight/abort', self._on_abort)
        declare(self, 'flight.takeoff_height_m', self.flight.params.takeoff_height_m,
                'height above the floor of the next take-off [m] (fts-flight takeoff --height)',
                dynamic_typing=True)
        # the loader's value: rclpy lets a file's /fts/controller section outrank a -p override,
        # the loader (and the command line's user) the other way round
        self.set_parameters([Parameter('flight.takeoff_height_m',
                                       value=float(self.flight.params.takeoff_height_m))])
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._parameter_service = ParameterService(self)
        self._publish_phase()

    def _takeoff_height_m(self) -> float:
        return float(self.get_parameter('flight.takeoff_height_m').value)

    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        assert self.flight is not None
        for p in params:
            if p.name != 'flight.takeoff_height_m':
                return SetParametersResult(successful=False,
                                           reason=f'{p.name}: not a parameter to set')
            value = p.value
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                return SetParametersResult(successful=False,
                                           reason=f'{p.name}: expected a number, got {value!r}')
            why = self.flight.height_refusal(float(value))
            if why is not None:
                return SetParametersResult(successful=False, reason=f'{p.name}: {why}')
        return SetParametersResult(successful=True)

    def _answer(self, response: Any, why: str | None, done: str) -> Any:
        response.success = why is None
        response.message = done if why is None else why
        self._publish_phase()
        return response

    def _on_takeoff(self, request: Any, response: Any) -> Any:
        assert self.flight is not None
        height = self._takeoff_height_m()
        return self._answer(response, self.flight.takeoff(self._now_s(), height),
                            f'takeoff to {height:g} m above the floor')

    def _on_land(self, request: Any, response: Any) -> Any:
        assert self.flight is not None
        return self._answer(response, self.flight.land(self._now_s()), 'landing')

    def _on_abort(self, request: Any, response: Any) -> Any:
        assert self.flight is not None
        return self._answer(response, self.flight.abort(self._now_s()), 'aborting')

    def _now_s(self) -> float:
        """The node clock [s]: the supervisor's and the phases' time.

        Simulated with ``use_sim_time``.
        """
        return now_ns(self) * 1e-9

    def _publish_phase(self) -> None:
        assert self.flight is not None
        phase = self.flight.phase.value
        if phase != self._phase_sent:
            self._phase_pub.publish(String(data=phase))
            self._phase_sent = phase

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
        if self.flight is None:
            self.supervisor.set_goal(goal, frame)
            return
        if self.flight.goal_refusal() is not None:
            self.goals_refused_phase += 1
            self.flight.set_goal(goal)  # refused: logged and counted with the reason
            return
        if self.supervisor.set_goal(goal, frame) is None and self.supervisor.goal is not None:
            self.flight.set_goal(self.supervisor.goal)

    def _on_offboard(self, msg: Any) -> None:
        if bool(msg.data) != self.offboard_active:
            self.get_logger().info(f'vehicle offboard active: {bool(msg.data)}')
        self.offboard_active = bool(msg.data)

    def _on_swing(self, swing: tuple[int, tuple[float, float], tuple[float, float]]) -> None:
        self.supervisor.on_swing(*swing)
        self.trace.mark('swing_rx', swing[0])

    def _on_swing_cable(self, swing: tuple[int, tuple[float, float], tuple[float, float],
                                           tuple[float, float] | None]) -> None:
        self._swing_rx = swing[:3]
        self._cable_rx = swing[3]
        self.trace.mark('swing_rx', swing[0])

    def _armed_offboard(self, consumers: bool) -> bool:
        """/fts/vehicle/offboard_active; without a publisher of it (sim), ``consumers``."""
        if self._offboard_sub.get_publisher_count() > 0:
            return self.offboard_active
        return consumers

    def _flight_step(self, t_s: float, stamp: int, state: StateFloats, consumers: bool
                     ) -> tuple[FlightCommand, bool]:
        """Run the phases on this state: (their command, whether the commands fly)."""
        assert self.flight is not None
        armed = self._armed_seen = self._armed_offboard(consumers)
        swing = self._swing_rx
        fresh = swing is not None and \
            abs(stamp - swing[0]) <= self.settings.supervisor.swing_timeout_s * NS
        cmd = supervise_phase(self.flight, self.supervisor, t_s, state,
                              swing if fresh else None,
                              None if self._cable_rx is None else self._cable_rx[0], armed)
        self._publish_phase()
        return cmd, armed and not cmd.cut_thrust

    def _read_imu(self) -> None:
        """Hand the IMU samples that came to the supervisor, each at its stamp.

        Not later than now, on the node clock.
        """
        now = now_ns(self)
        for stamp, omega, quat in self._imu_sub.take_all():
            self.supervisor.on_imu(min(stamp, now) * 1e-9, omega, quat)

    def _on_odom(self, odom: tuple[int, StateFloats]) -> None:
        t_rx_ns = now_ns(self)
        t_rx = t_rx_ns * 1e-9
        stamp, state = odom
        self.trace.mark('odom_rx', stamp)
        sup = self.supervisor
        dt = sup.last_dt_s(stamp)
        consumers = self._count_cmd_consumers() > 0
        offboard = self.offboard_active or not self.require_offboard
        flight = None
        if self.flight is not None:
            flight, offboard = self._flight_step(t_rx, stamp, state, consumers)
        out = sup.on_state(t_rx, stamp, state, consumers=consumers, offboard=offboard)
        if sup.last_state_stamp_ns == stamp:
            self._watchdog.restart()  # the state was taken
        if out is None:
            return
        if flight is not None and flight.cut_thrust:
            out = cut_thrust_step(state, flight)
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
        if self.flight is not None and self.flight.last is not None and \
                self.flight.last.cut_thrust:
            return  # on the ground with the thrust cut: no failsafe thrust
        self._read_imu()
        out = self.supervisor.on_tick(self._now_s())
        if out is not None:
            self._publish(now_ns(self), out)

    def _diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        sup = self.supervisor
        message = sup.mode.value
        if self.flight is not None and self.flight.phase is not Phase.MISSION:
            message = f'{self.flight.phase}: {self.flight.step}'  # e.g. idle: on the ground
        return sup.level(), message, {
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
            else phase * 1e-6,
            **({} if self.flight is None else
               {**self.flight.status(), 'goals_refused_phase': self.goals_refused_phase,
                'armed_offboard': self._armed_seen})}


def main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run fts_aerial controller``."""
    return run(ControllerNode, argv)


if __name__ == '__main__':
    raise SystemExit(main())
