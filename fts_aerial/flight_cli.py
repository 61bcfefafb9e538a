"""``fts-flight``: the ground station's flight commands (docs/flight.md).

``fts-flight takeoff [--height H]``, ``fts-flight land``, ``fts-flight abort`` call the
controller's std_srvs/Trigger services /fts/flight/takeoff, /fts/flight/land,
/fts/flight/abort; ``--height`` first sets the controller's parameter
``flight.takeoff_height_m`` (rcl_interfaces SetParameters on /fts/controller/set_parameters).
``fts-flight goto X Y Z`` reads the phase from /fts/flight/phase and, in mission, publishes the
goal on /fts/goal (frame world, the topic's latched QoS) and waits until the controller
acknowledged it. ``fts-flight status`` prints one table: the phase, the vehicle position and the
cable status (from the controller's and the estimator's /diagnostics; it waits for the
controller up to ``--timeout``, for the estimator at most :data:`OTHER_REPORT_WAIT_S`, and
shows ``-`` for a node that did not report).

Exit codes: 0 done, 1 refused (the reason printed), 2 bad usage or nothing answering within
``--timeout``. Discovery stays on this machine unless ``ROS_AUTOMATIC_DISCOVERY_RANGE`` says
otherwise; ``--domain-id`` sets the ROS domain.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from typing import Any, Sequence

from fts_aerial.nodes.goal import finite_number

__all__ = ['main']

PROG = 'fts-flight'
SERVICES = {'takeoff': '/fts/flight/takeoff', 'land': '/fts/flight/land',
            'abort': '/fts/flight/abort'}
PARAMETER_SERVICE = '/fts/controller/set_parameters'
#: the nodes report on /diagnostics once a second: a node silent this long is not running [s]
OTHER_REPORT_WAIT_S = 2.5
HEIGHT_PARAMETER = 'flight.takeoff_height_m'


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description='Flight commands for the fts_aerial '
                                'controller (exit 0 done, 1 refused, 2 bad usage or no answer).')
    p.add_argument('--timeout', type=float, default=10.0, metavar='S',
                   help='seconds to wait for the controller (default 10)')
    p.add_argument('--domain-id', type=int, default=None, metavar='N',
                   help='ROS_DOMAIN_ID of the graph (default: the environment\'s)')
    sub = p.add_subparsers(dest='command', required=True, metavar='COMMAND')
    take = sub.add_parser('takeoff', help='take off (from idle, armed and in offboard)')
    take.add_argument('--height', type=finite_number, default=None, metavar='H',
                      help='height above the floor [m] (default: flight.takeoff_height_m)')
    goto = sub.add_parser('goto', help='fly to a goal (world, m; in mission only)')
    for axis in 'xyz':
        goto.add_argument(axis, type=finite_number)
    sub.add_parser('land', help='land beside the payload (in mission or takeoff)')
    sub.add_parser('abort', help='descend where the vehicle is and land (in flight)')
    sub.add_parser('status', help='phase, vehicle position, cable status')
    return p


class _Graph:
    """One node of this command, and what it waits for."""

    def __init__(self, timeout_s: float) -> None:
        import rclpy
        self.rclpy = rclpy
        rclpy.init()
        self.node = rclpy.create_node('fts_flight', namespace='/fts')
        self.deadline = time.monotonic() + timeout_s
        self.timeout_s = timeout_s

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown()

    def left_s(self) -> float:
        return max(0.0, self.deadline - time.monotonic())

    def call(self, srv_type: Any, name: str, request: Any) -> Any | None:
        """The service's answer, or None if it did not answer in time."""
        client = self.node.create_client(srv_type, name)
        if not client.wait_for_service(timeout_sec=self.left_s()):
            return None
        future = client.call_async(request)
        self.rclpy.spin_until_future_complete(self.node, future, timeout_sec=self.left_s())
        return future.result() if future.done() else None

    def phase(self) -> str | None:
        """The latched phase on /fts/flight/phase, None if none came in time."""
        from std_msgs.msg import String

        from fts_aerial.nodes.qos import topic_qos
        got: list[str] = []
        sub = self.node.create_subscription(String, '/fts/flight/phase',
                                            lambda m: got.append(m.data),
                                            topic_qos('/fts/flight/phase'))
        while not got and self.left_s() > 0:
            self.rclpy.spin_once(self.node, timeout_sec=0.05)
        self.node.destroy_subscription(sub)
        return got[-1] if got else None

    def no_answer(self, what: str) -> int:
        print(f'{PROG}: {what} did not answer within {self.timeout_s:g} s (is the controller '
              'running with flight.enabled, on this ROS domain?)', file=sys.stderr)
        return 2


def _set_height(g: _Graph, height: float) -> int | None:
    """Set flight.takeoff_height_m: None on success, else the exit code."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    request = SetParameters.Request()
    request.parameters = [Parameter(name=HEIGHT_PARAMETER, value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=float(height)))]
    answer = g.call(SetParameters, PARAMETER_SERVICE, request)
    if answer is None:
        return g.no_answer(PARAMETER_SERVICE)
    result = answer.results[0]
    if not result.successful:
        print(f'takeoff refused: {result.reason}')
        return 1
    return None


def _trigger(g: _Graph, command: str) -> int:
    from std_srvs.srv import Trigger
    name = SERVICES[command]
    answer = g.call(Trigger, name, Trigger.Request())
    if answer is None:
        return g.no_answer(name)
    print(answer.message)
    return 0 if answer.success else 1


def _goto(g: _Graph, goal: tuple[float, float, float]) -> int:
    from geometry_msgs.msg import PointStamped
    from rclpy.duration import Duration

    from fts_aerial.nodes.clock import now_ns
    from fts_aerial.nodes.qos import topic_qos
    from msg_adapters.ros import WORLD_FRAME, goal_msg
    phase = g.phase()
    if phase is None:
        return g.no_answer('/fts/flight/phase')
    if phase != 'mission':
        print(f'goal refused: phase is {phase} (goals only in mission)')
        return 1
    pub = g.node.create_publisher(PointStamped, '/fts/goal', topic_qos('/fts/goal'))
    while not any(i.node_name == 'controller' for i in
                  g.node.get_subscriptions_info_by_topic('/fts/goal')):
        if g.left_s() <= 0:
            return g.no_answer('the controller\'s /fts/goal subscription')
        g.rclpy.spin_once(g.node, timeout_sec=0.05)
    pub.publish(goal_msg(now_ns(g.node), goal, WORLD_FRAME))
    if not pub.wait_for_all_acked(Duration(seconds=max(0.1, g.left_s()))):
        return g.no_answer('the goal\'s acknowledgement')
    print(f'goal ({goal[0]:g}, {goal[1]:g}, {goal[2]:g}) m sent in mission')
    return 0


def _diagnostics(g: _Graph, names: Sequence[str], required: str) -> dict[str, dict[str, str]]:
    """The first /diagnostics report of each node in ``names`` that comes in time.

    ``required`` within the timeout, the others within :data:`OTHER_REPORT_WAIT_S` of the start.
    """
    from diagnostic_msgs.msg import DiagnosticArray

    from fts_aerial.nodes.qos import topic_qos
    got: dict[str, dict[str, str]] = {}

    def take(msg: Any) -> None:
        for st in msg.status:
            if st.name in names and st.name not in got:
                got[st.name] = {'message': st.message, **{kv.key: kv.value for kv in st.values}}

    sub = g.node.create_subscription(DiagnosticArray, '/diagnostics', take,
                                     topic_qos('/diagnostics'))
    # the nodes report once a second: wait for the required one up to the timeout, for the
    # others as long as a running node takes to report
    others_until = time.monotonic() + OTHER_REPORT_WAIT_S
    while len(got) < len(names) and g.left_s() > 0:
        if required in got and time.monotonic() > others_until:
            break
        g.rclpy.spin_once(g.node, timeout_sec=0.05)
    g.node.destroy_subscription(sub)
    return got


def _status(g: _Graph) -> int:
    phase = g.phase()
    reports = _diagnostics(g, ['/fts/controller', '/fts/estimator'], '/fts/controller')
    ctrl = reports.get('/fts/controller', {})
    est = reports.get('/fts/estimator', {})
    if phase is None and not ctrl:
        return g.no_answer('the controller (/fts/flight/phase, /diagnostics)')
    rows = [('phase', phase or ctrl.get('phase', '-')),
            ('step', ctrl.get('flight_step', '-')),
            ('armed and offboard', ctrl.get('armed_offboard', '-')),
            ('setpoint [m]', ctrl.get('flight_setpoint_m', '-')),
            ('controller mode', ctrl.get('message', '-')),
            ('vehicle position [m]', est.get('position_m', '-')),
            ('cable length [m]', est.get('cable_length_m', '-')),
            ('slack cable', est.get('slack_cable', '-')),
            ('payload position [m]', est.get('payload_position_m', '-')),
            ('refusals', ctrl.get('flight_refusals', '-')),
            ('goals refused (phase)', ctrl.get('goals_refused_phase', '-'))]
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f'{key:<{width}}  {value}')
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fts-flight``."""
    args = _parser().parse_args(argv)
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        print(f'{PROG}: --timeout must be a positive number of seconds', file=sys.stderr)
        return 2
    if args.domain_id is not None:
        if not 0 <= args.domain_id <= 232:
            print(f'{PROG}: --domain-id must lie in 0..232', file=sys.stderr)
            return 2
        os.environ['ROS_DOMAIN_ID'] = str(args.domain_id)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    g = _Graph(args.timeout)
    try:
        if args.command == 'takeoff' and args.height is not None:
            code = _set_height(g, args.height)
            if code is not None:
                return code
        if args.command in SERVICES:
            return _trigger(g, args.command)
        if args.command == 'goto':
            return _goto(g, (args.x, args.y, args.z))
        return _status(g)
    except KeyboardInterrupt:
        return 2
    finally:
        g.close()


if __name__ == '__main__':
    sys.exit(main())
