"""``fts-preflight``: watch the live graph for a few seconds and print a go/no-go table.

Also ``python -m fts_aerial.preflight``. It takes the profile and the parameter files of
``fts-bringup`` (``--scenario``, ``--params-file``, ``--mavlink-url``), reads them with the
nodes' own strict loaders, then listens to /mocap/quad/pose, /mocap/payload/pose and
/diagnostics for ``--duration`` seconds (default 3) once every stream it expects has been seen
(or ``--discovery-timeout`` has passed) and prints one row per check
(:mod:`fts_aerial.core.preflight`): the mocap streams' rate, latency and stamps, the frames
(unit quaternion, vehicle above the floor, payload at the cable length or resting on the floor),
the estimator's and the controller's health, and with the MAVLink bridge (``sitl``, or
``--mavlink-url``) the link (HEARTBEAT, ids, armed state and mode, battery) as the bridge reports
it on /diagnostics, and the thrust model. Every failed row says what to fix.

Exit code 0 on go (warnings allowed), 1 on no-go, 2 on bad usage or parameters (one line naming
the file and the key). ``--json`` prints the rows as JSON instead of the table.

Thresholds: a ``/fts/preflight`` section (``preflight.*``, see
:class:`fts_aerial.core.preflight.PreflightParams`) in a ``--params-file``; the expected mocap
rate defaults to the scenario's ``mocap.rate_hz``, the cable length to ``vehicle.cable_length_m``,
the quaternion tolerance to the estimator's.

DDS: in ``sim`` and ``sitl`` loopback discovery (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``)
and ``--domain-id N``, else ``ROS_DOMAIN_ID``, as ``fts-bringup``; ``field`` keeps the
environment's. ``fts-bringup --profile field|sitl`` runs the same check on its own node before
it arms (:func:`run_check`).
"""

from __future__ import annotations

import argparse
import bisect
import math
import os
import sys
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from fts_aerial.core.preflight import (LinkSettings, NodeReport, PoseSample, PreflightParams,
                                       Row, ThrustInputs, Verdict, controller_row,
                                       estimator_row, frame_rows, link_rows, noise_row,
                                       overall, preflight_params_from_mapping, report_json,
                                       stream_rows, table, thrust_row)

__all__ = ['PreflightPlan', 'Watch', 'main', 'plan_check', 'run_check']

QUAD_TOPIC, PAYLOAD_TOPIC = '/mocap/quad/pose', '/mocap/payload/pose'
#: the bridge loader's range of ``hover_throttle``: outside it the thrust row reports the value
BRIDGE_HOVER_RANGE = (0.05, 0.95)


@dataclass(frozen=True)
class PreflightPlan:
    """What to watch and how to judge it, from the profile's parameter files.

    ``nodes``: the /diagnostics names expected (estimator, controller, bridge); ``link`` and
    ``thrust`` are None without a MAVLink bridge in the graph.
    """

    profile: str
    params: PreflightParams
    nodes: tuple[str, ...]
    link: LinkSettings | None
    thrust: ThrustInputs | None


def _bridge_thrust(spec: Any, profile: str, emulator: tuple[str, float] | None
                   ) -> tuple[ThrustInputs, LinkSettings]:
    """The bridge's thrust model and link settings, read strictly as the bridge reads them.

    A hover throttle outside the loader's range is the thrust row's to report, not a parameter
    error: the rest is then checked without it.
    """
    from fts_aerial.core.node_params import NodeParameters
    from fts_aerial.core.params import ParamsError
    from fts_aerial.nodes.mavlink_bridge import bridge_config
    params = NodeParameters.from_files('/fts/mavlink_bridge', spec.params_files, spec.overrides)
    given = params.values.get('hover_throttle') if params.has('hover_throttle') else None
    if given is not None and (isinstance(given, bool) or not isinstance(given, (int, float))):
        raise ParamsError(params.source, 'hover_throttle', f'expected a number, got {given!r}')
    if given is not None and not BRIDGE_HOVER_RANGE[0] <= given <= BRIDGE_HOVER_RANGE[1]:
        del params.values['hover_throttle']  # the rest is checked as the bridge would
    cfg = bridge_config(params)
    thrust = ThrustInputs(
        kind=str(cfg.thrust.kind),
        hover_throttle=None if given is None else float(given),
        default_hover_throttle=cfg.thrust.hover_throttle,
        weight_n=cfg.vehicle.hover_thrust_n, max_thrust_n=cfg.vehicle.max_thrust_n,
        thrust_clamp_n=cfg.thrust_max_n, emulator=emulator, warn_missing=profile == 'field')
    link = LinkSettings(cfg.url, cfg.target_system, cfg.target_component,
                        battery_required=profile == 'field')
    return thrust, link


def plan_check(profile: str, scenario: Any, specs: Sequence[Any],
               extra_params: Sequence[Path]) -> PreflightPlan:
    """The check's plan from the nodes ``fts-bringup`` plans (``specs``) and ``extra_params``.

    Each node's parameters are read by its own strict loader, the ``/fts/preflight`` section
    of ``extra_params`` by :func:`preflight_params_from_mapping`; ParamsError names a bad file
    and key.
    """
    from fts_aerial.core.node_params import NodeParameters
    from fts_aerial.nodes.estimator import estimator_config
    from fts_aerial.nodes.plant import plant_config
    by_name = {s.name: s for s in specs}
    est = by_name['estimator']
    est_params = estimator_config(NodeParameters.from_files('/fts/estimator', est.params_files,
                                                            est.overrides))
    own = NodeParameters.from_files('/fts/preflight', [*extra_params])
    mapping = own.section('preflight') if own.has('preflight') else {}
    params = preflight_params_from_mapping(
        mapping, own.source, mocap_rate_hz=scenario.mocap.rate_hz,
        cable_length_m=est_params.cable_length_m,
        quaternion_tolerance=est_params.quaternion_tolerance)
    own.finish()
    emulator = None
    if 'plant' in by_name and profile == 'sitl':
        plant = by_name['plant']
        m = plant_config(NodeParameters.from_files('/fts/plant', plant.params_files,
                                                   plant.overrides)).mavlink
        emulator = (m.thrust_model, m.hover_throttle)
    nodes = ['/fts/estimator', '/fts/controller']
    thrust = link = None
    if 'mavlink_bridge' in by_name:
        thrust, link = _bridge_thrust(by_name['mavlink_bridge'], profile, emulator)
        nodes.append('/fts/mavlink_bridge')
    return PreflightPlan(profile, params, tuple(nodes), link, thrust)


#: the check's readers keep this many frames (0.2 s at 100 Hz) [messages]
READER_DEPTH = 20


class Watch:
    """The samples of one check, collected on ``node`` (an rclpy node; no graph of its own).

    Construct, spin the node (:meth:`collect` does), then :meth:`rows`; :meth:`close` removes
    the subscriptions.
    """

    def __init__(self, node: Any, plan: PreflightPlan) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from rosgraph_msgs.msg import Clock

        from fts_aerial.nodes.qos import topic_qos
        self.node, self.plan = node, plan
        self.quad: list[PoseSample] = []
        self.payload: list[PoseSample] = []
        self.reports: dict[str, list[NodeReport]] = {n: [] for n in plan.nodes}
        self.window_start_ns: int | None = None
        self.window_s = 0.0
        # the contract's QoS with a deep history: a busy ground station that takes the frames
        # late must not lose them to its own reader (and judge the mocap by that)
        sim = node.has_parameter('use_sim_time') and bool(
            node.get_parameter('use_sim_time').value)
        self._clock_map: deque[tuple[int, int]] | None = deque(maxlen=4096) if sim else None
        self._subs = [] if not sim else [
            node.create_subscription(Clock, '/clock', self._on_clock,
                                     topic_qos('/clock', READER_DEPTH * 5), raw=True)]
        self._subs += [
            node.create_subscription(PoseStamped, QUAD_TOPIC, self._on_pose(self.quad),
                                     topic_qos(QUAD_TOPIC, READER_DEPTH), raw=True),
            node.create_subscription(PoseStamped, PAYLOAD_TOPIC, self._on_pose(self.payload),
                                     topic_qos(PAYLOAD_TOPIC, READER_DEPTH), raw=True),
            node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics,
                                     topic_qos('/diagnostics'))]

    def _now_ns(self) -> int:
        return int(self.node.get_clock().now().nanoseconds)

    def _on_clock(self, data: bytes, info: Any) -> None:
        from msg_adapters import cdr, ros
        received = info.get('received_timestamp') if isinstance(info, dict) else None
        if not received or self._clock_map is None:
            return
        try:
            self._clock_map.append((int(received), cdr.clock_from_cdr(data)))
        except ros.AdapterError:
            pass

    def _arrival_ns(self, info: Any) -> int:
        """When a message arrived, on the node's clock: the middleware's receive time.

        Not when this node got to it (a busy ground station takes its frames late). On the
        wall clock that is the receive timestamp itself; on simulated time the ``/clock``
        that had arrived by then (as the recorder gives a bag its log times).
        """
        received = info.get('received_timestamp') if isinstance(info, dict) else None
        if not received:
            return self._now_ns()
        if self._clock_map is None:
            return int(received)
        i = bisect.bisect_right(self._clock_map, (int(received), 2 ** 63)) - 1
        return self._clock_map[i][1] if i >= 0 else self._now_ns()

    def _on_pose(self, into: list[PoseSample]) -> Callable[[bytes], None]:
        from msg_adapters import cdr, ros

        def take(data: bytes, info: Any) -> None:
            t = self._arrival_ns(info)
            try:
                stamp, position, quat = cdr.pose_from_cdr(data)
            except ros.AdapterError:
                return
            into.append(PoseSample(t, stamp, position, quat))
        return take

    def _on_diagnostics(self, msg: Any) -> None:
        t = self._now_ns()
        for st in msg.status:
            if st.name in self.reports:
                level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
                self.reports[st.name].append(NodeReport(
                    t, int(level), st.message, {kv.key: kv.value for kv in st.values}))

    def ready(self) -> bool:
        """Every stream and node expected has been heard at least once."""
        return bool(self.quad and self.payload and all(self.reports.values()))

    def collect(self, spin: Callable[[float], None], duration_s: float,
                discovery_timeout_s: float) -> None:
        """Spin until everything is heard (at most ``discovery_timeout_s``), then watch.

        The window is ``duration_s`` of the node's clock (simulated time under ``--clock
        sim``), at most that plus ``discovery_timeout_s`` of the wall clock.
        """
        deadline = time.monotonic() + discovery_timeout_s
        while not self.ready() and time.monotonic() < deadline:
            spin(0.05)
        # the window: samples from now on; the last report before it too (counters' deltas)
        self.window_start_ns = self._now_ns()
        self.quad.clear()
        self.payload.clear()
        for name, reports in self.reports.items():
            self.reports[name] = reports[-1:]
        # on the node's clock: simulated time where the graph runs on it (a lockstep rest goes
        # no faster than the graph answers); the wall clock bounds a clock that stops
        end_ns = self.window_start_ns + int(duration_s * 1e9)
        wall_end = time.monotonic() + duration_s + discovery_timeout_s
        while self._now_ns() < end_ns and time.monotonic() < wall_end:
            spin(min(0.05, max(0.0, (end_ns - self._now_ns()) * 1e-9)))
        self.window_s = max(min(self._now_ns(), end_ns) - self.window_start_ns, 1) * 1e-9

    def rows(self) -> list[Row]:
        """The table's rows from what was collected."""
        p, plan, w = self.plan.params, self.plan, self.window_s
        rows = stream_rows('quad pose', QUAD_TOPIC, self.quad, w, p)
        rows += stream_rows('payload pose', PAYLOAD_TOPIC, self.payload, w, p)
        rows += frame_rows(self.quad, self.payload, p)
        rows.append(noise_row(self.quad, self.reports['/fts/estimator']))
        rows.append(estimator_row(self.reports['/fts/estimator'], w))
        rows.append(controller_row(self.reports['/fts/controller'], w,
                                   p.max_failsafe_commands))
        if plan.link is not None and plan.thrust is not None:
            bridge = self.reports['/fts/mavlink_bridge']
            rows += link_rows(bridge, plan.link, w, p)
            running = None
            if bridge:
                v = bridge[-1].values
                try:
                    running = (v['thrust_model'], float(v['hover_throttle']))
                except (KeyError, ValueError):
                    running = None
            thrust = plan.thrust
            if running is not None:
                thrust = ThrustInputs(**{**thrust.__dict__, 'running': running})
            rows.append(thrust_row(thrust))
        return rows

    def close(self) -> None:
        """Remove the subscriptions from the node."""
        for sub in self._subs:
            self.node.destroy_subscription(sub)
        self._subs = []


def run_check(node: Any, spin: Callable[[float], None], plan: PreflightPlan,
              duration_s: float, discovery_timeout_s: float) -> list[Row]:
    """Collect on ``node`` (spun through ``spin(seconds)``) and judge: the rows."""
    watch = Watch(node, plan)
    try:
        watch.collect(spin, duration_s, discovery_timeout_s)
        return watch.rows()
    finally:
        watch.close()


def publish_report(node: Any, rows: Sequence[Row], **meta: Any) -> Any:
    """Publish the table on ``/fts/preflight/report`` (latched JSON, as ``--json`` prints it).

    The ground station shows it; returns the publisher (the report lives as long as it).
    """
    from std_msgs.msg import String

    from fts_aerial.nodes.qos import topic_qos
    pub = node.create_publisher(String, '/fts/preflight/report',
                                topic_qos('/fts/preflight/report'))
    pub.publish(String(data=report_json(rows, **meta)))
    return pub


def title(plan: PreflightPlan, duration_s: float) -> str:
    """The table's first line."""
    return (f'pre-flight check, profile {plan.profile}: {duration_s:.1f} s of /mocap and '
            f'/diagnostics (mocap {plan.params.mocap_rate_hz:g} Hz, cable '
            f'{plan.params.cable_length_m:g} m)')


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fts-preflight``."""
    from fts_aerial.graph import PROFILES, mavlink_urls, plan_nodes
    p = argparse.ArgumentParser(prog='fts-preflight', description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog='\n'.join(__doc__.splitlines()[2:]))
    p.add_argument('--profile', choices=sorted(PROFILES), default='sim',
                   help='the graph to check, as fts-bringup runs it (default sim)')
    p.add_argument('--scenario', default='hover_blade_damage', metavar='NAME',
                   help="the scenario fts-bringup flies (its vehicle, gains and mocap rate; "
                   'default hover_blade_damage)')
    p.add_argument('--params-file', '--params', dest='params', type=Path, nargs='+',
                   default=[], metavar='FILE', action='extend',
                   help="fts-bringup's further parameter files (and a /fts/preflight section)")
    p.add_argument('--mavlink-url', metavar='URL',
                   help="fts-bringup's --mavlink-url (a MAVLink bridge in the graph)")
    p.add_argument('--domain-id', type=int, metavar='N',
                   help='ROS_DOMAIN_ID in the sim and sitl profiles (default: the environment)')
    p.add_argument('--duration', type=float, default=3.0, metavar='S',
                   help='how long to watch once everything is heard (default 3 s)')
    p.add_argument('--discovery-timeout', type=float, default=10.0, metavar='S',
                   help='longest wait for the streams and nodes to be heard first (default 10 s)')
    p.add_argument('--clock', choices=('sim', 'wall'),
                   help='the graph\'s clock, as fts-bringup --clock: sim (the default for sim '
                   'and sitl) watches --duration of the plant\'s /clock, wall (field) of the '
                   'wall clock')
    p.add_argument('--json', action='store_true', help='the rows as JSON')
    args = p.parse_args(argv)
    if not (math.isfinite(args.duration) and args.duration > 0.5):
        print('fts-preflight: --duration must be above 0.5 s', file=sys.stderr)
        return 2
    if not (math.isfinite(args.discovery_timeout) and args.discovery_timeout >= 0):
        print('fts-preflight: --discovery-timeout must be >= 0', file=sys.stderr)
        return 2
    if args.profile in ('sim', 'sitl'):
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        if args.domain_id is not None:
            os.environ['ROS_DOMAIN_ID'] = str(args.domain_id)
        elif 'ROS_DOMAIN_ID' not in os.environ:
            print('fts-preflight: give --domain-id N (or ROS_DOMAIN_ID): the graph fts-bringup '
                  'started', file=sys.stderr)
            return 2
    from fts_aerial.core.params import ParamsError
    from fts_aerial.core.scenario import load_scenario
    try:
        scenario = load_scenario(args.scenario)
        for f in args.params:
            if not f.is_file():
                raise ParamsError(str(f), '<file>', 'no such parameter file')
        mavlink_url, plant_url = mavlink_urls(args.profile, args.mavlink_url)
        specs = plan_nodes(args.profile, scenario, 'proposed', None, args.params, None, {},
                           mavlink_url, plant_url)
        plan = plan_check(args.profile, scenario, specs, args.params)
    except ParamsError as exc:
        print(f'fts-preflight: {exc}', file=sys.stderr)
        return 2
    import rclpy
    from rclpy.executors import ExternalShutdownException
    rclpy.init()
    from rclpy.parameter import Parameter

    from fts_aerial.graph import DEFAULT_CLOCK
    sim = (args.clock or DEFAULT_CLOCK[args.profile]) == 'sim'
    node = rclpy.create_node('preflight', namespace='/fts', start_parameter_services=False,
                             parameter_overrides=[Parameter('use_sim_time', value=True)]
                             if sim else [])
    try:
        rows = run_check(node, lambda s: rclpy.spin_once(node, timeout_sec=s), plan,
                         args.duration, args.discovery_timeout)
        publish_report(node, rows, profile=args.profile, duration_s=args.duration)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    if args.json:
        print(report_json(rows, profile=args.profile, duration_s=args.duration))
    else:
        print(table(rows, title(plan, args.duration)))
    return 0 if overall(rows) is Verdict.GO else 1


if __name__ == '__main__':
    sys.exit(main())
