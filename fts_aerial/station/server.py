"""``fts-station``: the web ground station, over the Foxglove WebSocket protocol.

One process: an rclpy node (``/fts/station``) that reads the flight's topics, a Foxglove
WebSocket server (``foxglove-sdk``, subprotocol ``foxglove.sdk.v1``) on ``--port`` + 1 that
carries them as JSON channels and offers the commands as services, and an HTTP server on
``--port`` that serves the page (``fts_aerial/station/web``: nothing is fetched from outside this
machine; three.js is vendored there with its licence). The same WebSocket server is a live
data source for Foxglove and Lichtblick (Open connection > Foxglove WebSocket,
``ws://HOST:PORT+1``).

Channels (JSON): ``/station/state`` at ``--rate`` (10 Hz): the vehicle's pose and the
payload's (the truth's when the plant is simulated, else the estimate's), the cable's length
and whether it is slack, the rotors' health, the goal, the fence, the flight phase, the swing,
the position error, the FTDO's force and torque estimates beside the truth, the controller's
mode, the MAVLink link, every node's last report (``/diagnostics``), the last pre-flight
check's rows (``/fts/preflight/report``), and the commands refused so far.

Services (JSON request, JSON response ``{"ok": bool, "message": str}``): ``/station/takeoff``,
``/station/land``, ``/station/abort`` call the controller's ``/fts/flight/*`` (std_srvs/Trigger)
and return its answer; ``/station/goal`` ``{"x", "y", "z"}`` publishes ``/fts/goal`` in mission
(refused outside the geofence or the mission phase, as ``fts-flight goto``). Every request
carries ``"token"``.

Security: it binds 127.0.0.1 unless ``--host`` says otherwise; bound to any other address it
refuses to start without ``--token``. A command whose token is wrong (or missing, when a token
is set) is refused and counted; viewing stays open to every client.
"""

from __future__ import annotations

import argparse
import functools
import http.server
import ipaddress
import json
import math
import sys
import threading
import time
from pathlib import Path
from typing import Any, Sequence

__all__ = ['main', 'StationNode', 'WEB_DIR', 'check_command']

#: the page and its vendored scripts
WEB_DIR = Path(__file__).with_name('web')
#: the controller's flight services, by command
FLIGHT_SERVICES = {'takeoff': '/fts/flight/takeoff', 'land': '/fts/flight/land',
                   'abort': '/fts/flight/abort'}
#: how long a command waits for the controller's answer [s]
ANSWER_TIMEOUT_S = 5.0


def _loopback(host: str) -> bool:
    if host == 'localhost':
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_command(request: dict[str, Any], token: str | None) -> str | None:
    """Why a command request is refused for its token (None: its token is right)."""
    if token is None:
        return None
    given = request.get('token')
    if not isinstance(given, str) or given != token:
        return 'wrong token: command refused'
    return None


class StationNode:
    """The station's node: the flight's topics in, the state snapshot and the commands out."""

    def __init__(self, fence: tuple[tuple[float, ...], tuple[float, ...]],
                 token: str | None) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped, Vector3Stamped
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray, String
        from std_srvs.srv import Trigger

        from fts_aerial.nodes.qos import topic_qos
        self.rclpy = rclpy
        self.node = rclpy.create_node('station', namespace='/fts')
        self.fence = fence
        self.token = token
        self.lock = threading.Lock()
        self.refused = 0
        self.state: dict[str, Any] = {'phase': None, 'goal_m': None, 'health': [1.0] * 4,
                                      'nodes': {}, 'estimate': None, 'truth': None}
        self.last_rx = 0.0
        # the 100 Hz streams polled at the snapshot's rate, raw (CDR), the newest message used:
        # taken one by one as rclpy messages they cost the station a third of a core
        from fts_aerial.nodes.inputs import CdrInputs
        from msg_adapters import cdr
        polled = CdrInputs(self.node).polled
        self._polled = [
            (polled(Odometry, '/fts/state/odom', cdr.odom_parts_from_cdr,
                    topic_qos('/fts/state/odom')), functools.partial(self._odom, 'estimate')),
            (polled(Odometry, '/sim/truth/odom', cdr.odom_parts_from_cdr,
                    topic_qos('/sim/truth/odom')), functools.partial(self._odom, 'truth')),
            (polled(JointState, '/fts/state/swing', cdr.swing_cable_from_cdr,
                    topic_qos('/fts/state/swing')), functools.partial(self._swing, 'estimate')),
            (polled(JointState, '/sim/truth/swing', cdr.swing_cable_from_cdr,
                    topic_qos('/sim/truth/swing')), functools.partial(self._swing, 'truth')),
            (polled(Float64MultiArray, '/sim/rotor_health', cdr.float_array_from_cdr,
                    topic_qos('/sim/rotor_health')), self._health)]
        for topic, key in (('/fts/disturbance/force', 'force_hat_n'),
                           ('/fts/disturbance/torque', 'torque_hat_nm'),
                           ('/sim/truth/disturbance/force', 'force_true_n'),
                           ('/sim/truth/disturbance/torque', 'torque_true_nm')):
            self._polled.append((polled(Vector3Stamped, topic, cdr.vector3_from_cdr,
                                        topic_qos(topic)), functools.partial(self._vector, key)))
        sub = self.node.create_subscription
        sub(String, '/fts/flight/phase', self._phase, topic_qos('/fts/flight/phase'))
        sub(PointStamped, '/fts/goal', self._goal, topic_qos('/fts/goal'))
        sub(DiagnosticArray, '/diagnostics', self._diagnostics, topic_qos('/diagnostics'))
        sub(String, '/fts/preflight/report', self._preflight, topic_qos('/fts/preflight/report'))
        self.goal_pub = self.node.create_publisher(PointStamped, '/fts/goal',
                                                   topic_qos('/fts/goal'))
        self.clients = {c: self.node.create_client(Trigger, s)
                        for c, s in FLIGHT_SERVICES.items()}

    # inputs ---------------------------------------------------------------------------------
    def poll(self) -> None:
        """Take the newest message of each polled stream."""
        for sub, take in self._polled:
            values = sub.take_all()
            if values:
                take(values[-1])

    def _odom(self, which: str, value: Any) -> None:
        from fts_aerial.core.vec3 import rot_to_quat
        stamp, state = value
        with self.lock:
            body = self.state.get(which) or {}
            body.update(position_m=list(state.position),
                        quaternion_wxyz=list(rot_to_quat(state.rotation)), stamp_ns=stamp)
            self.state[which] = body
            self.last_rx = time.monotonic()

    def _swing(self, which: str, value: Any) -> None:
        _, swing, _, cable = value
        with self.lock:
            body = self.state.get(which) or {}
            body['swing_rad'] = list(swing)
            if cable is not None:
                body['cable_m'] = cable[0]
            self.state[which] = body

    def _vector(self, key: str, value: Any) -> None:
        with self.lock:
            self.state[key] = [float(v) for v in value[1]]

    def _health(self, zeta: Any) -> None:
        if len(zeta) == 4:
            with self.lock:
                self.state['health'] = [float(v) for v in zeta]

    def _phase(self, msg: Any) -> None:
        with self.lock:
            self.state['phase'] = msg.data

    def _goal(self, msg: Any) -> None:
        g = msg.point
        if all(math.isfinite(v) for v in (g.x, g.y, g.z)):
            with self.lock:
                self.state['goal_m'] = [g.x, g.y, g.z]

    def _preflight(self, msg: Any) -> None:
        try:
            report = json.loads(msg.data)
        except ValueError:
            return
        if isinstance(report, dict) and isinstance(report.get('rows'), list):
            with self.lock:
                self.state['preflight'] = {'verdict': report.get('verdict'), 'rows': [
                    {k: str(r.get(k, '')) for k in ('check', 'verdict', 'seen', 'fix')}
                    for r in report['rows'] if isinstance(r, dict)]}

    def _diagnostics(self, msg: Any) -> None:
        with self.lock:
            for st in msg.status:
                self.state['nodes'][st.name] = {
                    'level': int(st.level[0]) if isinstance(st.level, (bytes, bytearray))
                    else int(st.level), 'message': st.message,
                    'values': {kv.key: kv.value for kv in st.values}}

    # the snapshot -----------------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """What the page shows now (JSON-ready), after taking the newest messages."""
        from fts_aerial.core.flight import payload_position
        self.poll()
        with self.lock:
            s = json.loads(json.dumps(self.state))
            age = time.monotonic() - self.last_rx if self.last_rx else None
            refused = self.refused
        shown = s['truth'] or s['estimate']
        out: dict[str, Any] = {'t_wall_s': time.time(), 'state_age_s': age,
                               'phase': s['phase'], 'goal_m': s['goal_m'],
                               'fence_min_m': list(self.fence[0]),
                               'fence_max_m': list(self.fence[1]), 'health': s['health'],
                               'commands_refused': refused, 'truth': s['truth'] is not None}
        for key in ('force_hat_n', 'torque_hat_nm', 'force_true_n', 'torque_true_nm'):
            out[key] = s.get(key)
        if shown and 'position_m' in shown:
            out['position_m'] = shown['position_m']
            out['quaternion_wxyz'] = shown['quaternion_wxyz']
            swing = shown.get('swing_rad')
            out['swing_deg'] = None if swing is None else [math.degrees(a) for a in swing]
            ctrl = s['nodes'].get('/fts/controller', {})
            length = shown.get('cable_m') or _float(ctrl.get('values', {}).get('cable_length_m'))
            if swing is not None:
                length = length or 0.6
                out['payload_m'] = list(payload_position(shown['position_m'], swing, length))
                out['cable_m'] = length
            if s['goal_m'] is not None:
                out['error_m'] = math.dist(shown['position_m'], s['goal_m'])
            out['recovery'] = _recovery(out.get('error_m'), out['swing_deg'], s['health'])
        ctrl = s['nodes'].get('/fts/controller')
        out['controller_mode'] = ctrl['message'] if ctrl else None
        bridge = s['nodes'].get('/fts/mavlink_bridge')
        out['link'] = bridge['message'] if bridge else None
        out['nodes'] = {name: {'level': v['level'], 'message': v['message']}
                        for name, v in sorted(s['nodes'].items())}
        out['preflight'] = s.get('preflight')
        return out

    # commands -------------------------------------------------------------------------------
    def command(self, name: str, request: dict[str, Any]) -> dict[str, Any]:
        """Carry out one command; its answer ``{"ok", "message"}``."""
        why = check_command(request, self.token)
        if why is not None:
            with self.lock:
                self.refused += 1
            return {'ok': False, 'message': why}
        if name == 'goal':
            return self._send_goal(request)
        from std_srvs.srv import Trigger
        client = self.clients[name]
        if not client.service_is_ready():
            return {'ok': False, 'message': f'{FLIGHT_SERVICES[name]} is not available (is '
                    'the controller running with flight phases?)'}
        done = threading.Event()
        future = client.call_async(Trigger.Request())
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(ANSWER_TIMEOUT_S):
            return {'ok': False, 'message': f'{FLIGHT_SERVICES[name]}: no answer'}
        answer = future.result()
        return {'ok': bool(answer.success), 'message': str(answer.message)}

    def _send_goal(self, request: dict[str, Any]) -> dict[str, Any]:
        from msg_adapters.ros import WORLD_FRAME, goal_msg
        try:
            goal = [float(request[k]) for k in ('x', 'y', 'z')]
        except (KeyError, TypeError, ValueError):
            return {'ok': False, 'message': 'a goal needs numbers x, y, z'}
        if not all(math.isfinite(v) for v in goal):
            return {'ok': False, 'message': 'goal refused: non-finite coordinate'}
        lo, hi = self.fence
        if any(v < a or v > b for v, a, b in zip(goal, lo, hi)):
            return {'ok': False, 'message': f'goal refused: outside the geofence {list(lo)} .. '
                    f'{list(hi)}'}
        with self.lock:
            phase = self.state['phase']
        if phase is not None and phase != 'mission':
            return {'ok': False, 'message': f'goal refused: phase is {phase} (goals only in '
                    'mission)'}
        self.goal_pub.publish(goal_msg(self.node.get_clock().now().nanoseconds, goal, WORLD_FRAME))
        return {'ok': True, 'message': f'goal ({goal[0]:g}, {goal[1]:g}, {goal[2]:g}) m sent'}


#: within these of the goal and of hanging still, the vehicle holds its goal [m], [deg]
HOLD_ERROR_M, HOLD_SWING_DEG = 0.1, 5.0


def _recovery(error_m: float | None, swing_deg: list[float] | None,
              health: list[float]) -> str:
    """The damage and whether the vehicle holds its goal, in words."""
    damaged = [i + 1 for i, h in enumerate(health) if h < 0.999]
    what = 'rotors whole' if not damaged else \
        'rotor ' + ', '.join(map(str, damaged)) + ' damaged'
    if error_m is None or swing_deg is None:
        return what
    holding = error_m < HOLD_ERROR_M and max(abs(a) for a in swing_deg) < HOLD_SWING_DEG
    return what + (': holding the goal' if holding else ': recovering')


def _float(text: Any) -> float | None:
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


class _Page(http.server.SimpleHTTPRequestHandler):
    """The page's files, and ``/config.json`` (the WebSocket port)."""

    ws_port = 0

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, directory=str(WEB_DIR), **kwargs)

    def do_GET(self) -> None:  # noqa: N802 - http.server's name
        if self.path.split('?')[0] == '/config.json':
            body = json.dumps({'ws_port': self.ws_port}).encode()
            self.send_response(200)
            self.send_header('Content-Type', 'application/json')
            self.send_header('Content-Length', str(len(body)))
            self.end_headers()
            self.wfile.write(body)
            return
        super().do_GET()

    def end_headers(self) -> None:
        self.send_header('Cache-Control', 'no-store')
        super().end_headers()

    def log_message(self, fmt: str, *args: Any) -> None:
        pass  # quiet: the page polls nothing over HTTP after it loaded


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='fts-station', description='The web ground station: the '
                                'flight live in 3D, its plots, and take-off, land, abort, goal.')
    p.add_argument('--host', default='127.0.0.1', help='address to bind (default 127.0.0.1; '
                   'any other needs --token)')
    p.add_argument('--port', type=int, default=8080, help='the page\'s HTTP port (default '
                   '8080); the WebSocket server takes the next one')
    p.add_argument('--token', default=None, help='the token every command must carry')
    p.add_argument('--rate', type=float, default=10.0, help='state updates per second (10)')
    p.add_argument('--fence-min', type=float, nargs=3, default=(-5.0, -5.0, 0.0),
                   metavar=('X', 'Y', 'Z'), help='the geofence goals must lie in (world, m)')
    p.add_argument('--fence-max', type=float, nargs=3, default=(5.0, 5.0, 4.0),
                   metavar=('X', 'Y', 'Z'))
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fts-station``."""
    args, ros_args = _parser().parse_known_args(argv)
    if not _loopback(args.host) and not args.token:
        print(f'fts-station: refusing to bind {args.host} without --token (commands would be '
              'open to the network)', file=sys.stderr)
        return 2
    if not 0 < args.port < 65535 or not math.isfinite(args.rate) or args.rate <= 0:
        print('fts-station: --port must be 1..65534 and --rate positive', file=sys.stderr)
        return 2
    import foxglove
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    rclpy.init(args=ros_args)
    station = StationNode((tuple(args.fence_min), tuple(args.fence_max)), args.token)
    state_channel = foxglove.Channel('/station/state', message_encoding='json')

    def handler(name: str) -> Any:
        def handle(request: Any) -> bytes:
            try:
                body = json.loads(bytes(request.payload) or b'{}')
            except ValueError:
                body = None
            if not isinstance(body, dict):
                return json.dumps({'ok': False, 'message': 'a JSON object is expected'}).encode()
            return json.dumps(station.command(name, body)).encode()
        return handle

    schema = foxglove.ServiceSchema(name='fts_station_command', request=foxglove.MessageSchema(
        encoding='json', schema=foxglove.Schema(name='command', encoding='jsonschema',
                                                data=b'{"type": "object"}')))
    services = [foxglove.Service(name=f'/station/{n}', schema=schema, handler=handler(n))
                for n in ('takeoff', 'land', 'abort', 'goal')]
    try:
        server = foxglove.start_server(name='fts-station', host=args.host, port=args.port + 1,
                                       capabilities=[foxglove.Capability.Services],
                                       supported_encodings=['json'], services=services)
    except Exception as exc:  # noqa: BLE001 - the SDK's own error says what (port in use)
        print(f'fts-station: the WebSocket server did not start: {exc}', file=sys.stderr)
        station.node.destroy_node()
        rclpy.try_shutdown()
        return 1

    _Page.ws_port = args.port + 1
    try:
        httpd = http.server.ThreadingHTTPServer((args.host, args.port), _Page)
    except OSError as exc:
        print(f'fts-station: cannot serve the page on {args.host}:{args.port}: {exc}',
              file=sys.stderr)
        server.stop()
        station.node.destroy_node()
        rclpy.try_shutdown()
        return 1
    threading.Thread(target=httpd.serve_forever, name='station-http', daemon=True).start()
    station.node.create_timer(1.0 / args.rate, lambda: state_channel.log(station.snapshot()))
    print(f'fts-station: http://{args.host}:{args.port}/ (WebSocket ws://{args.host}:'
          f'{args.port + 1}, {"token required" if args.token else "no token"})', flush=True)
    executor = SingleThreadedExecutor()
    executor.add_node(station.node)
    try:
        executor.spin()
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        httpd.shutdown()
        server.stop()
        station.node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
