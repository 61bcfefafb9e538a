"""``fts-bringup``: start the graph as child processes, watch it, stop it, summarise the run.

Also ``python -m fts_aerial.bringup``. ``fts-bringup --help`` prints the usage and the options,
then this text from "Profiles" on.

Profiles (``--profile``, default ``sim``):

- ``sim``: recorder, plant (the simulated vehicle), estimator, controller, all on this machine.
- ``sitl``: the field chain on this machine: recorder, the plant in MAVLink mode (an emulated
  PX4 on ``udpin:127.0.0.1:PORT``, PORT = 15000 + 2 (ROS_DOMAIN_ID mod 200)), estimator,
  controller and the MAVLink bridge sending to it.
- ``field``: estimator, controller, recorder on the ground station, for a vehicle whose mocap
  driver (e.g. vrpn_mocap) publishes /mocap/quad/pose and /mocap/payload/pose. Discovery then
  follows the environment: set ``ROS_DOMAIN_ID`` to the lab's domain and
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` (or ``ROS_STATIC_PEERS`` with the onboard computer's
  address) on both the ground station and the onboard computer; bringup does not change them.

In ``sim`` and ``sitl`` DDS is kept on loopback (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``)
and on the domain ``--domain-id N``, else ``ROS_DOMAIN_ID`` from the environment, else one
derived from the process id; ``field`` ignores ``--domain-id``.

With the MAVLink bridge in the graph (``sitl``, or ``--mavlink-url`` in any profile) the
controller waits until /fts/vehicle/offboard_active says armed and in OFFBOARD, and bringup arms
and switches to OFFBOARD through the bridge's services once the goal is out.

Pre-flight check (``field`` and ``sitl``): once the nodes are up and the goal is out, before
arming, bringup runs the check of ``fts-preflight`` on its own node for
``--preflight-duration`` seconds (default 3) and prints its go/no-go table (docs/preflight.md).
On no-go it arms nothing, stops the nodes and exits 1; ``--skip-preflight`` flies without it,
with a warning. Its thresholds come from a ``/fts/preflight`` section in a ``--params`` file.

Sortie (a scenario with ``sortie``, e.g. ``ground_sortie``; docs/flight.md): the controller
runs the flight phases; after the check and arming, bringup calls /fts/flight/takeoff, sends
the goal once the phase is ``mission``, cuts the blades ``damage_after_s`` into it through the
plant's ``rotor_damage``, calls /fts/flight/land after ``mission_s`` and, landed, disarms (sitl).
It prints the phases and the sortie's figures (``DIR/sortie.json``, ``DIR/sortie.png``) and
exits 1 on a sortie that was refused, aborted or not landed within the scenario's duration.

Real time (see :mod:`fts_aerial.realtime`; ``--no-realtime`` turns it off): the nodes of the
control path (plant, estimator, controller, MAVLink bridge) run under SCHED_FIFO, the recorder
under the normal scheduler. So the recorder, the status line or anything else on the machine
cannot delay a frame: with it, four live flights here all ended within 0.08 deg of the offline
run's max swing; without it, a busy start-up moved it by up to 1.2 deg. Without the privileges
for SCHED_FIFO a node says so in its log and runs on under the normal scheduler, and bringup
prints ``real-time refused for ...``.

The recorder starts first (so the bag holds everything); once it is up the plant, estimator,
controller and MAVLink bridge start together, each to be up within 60 s. They stop on Ctrl-C or
when ``--duration`` is over in the order plant, estimator, controller, bridge, recorder: the data
sources first, so that the bag ends with the flight, the recorder last. The status line (command
rate, position error, swing, damage) comes from the nodes' /diagnostics: in place on a terminal,
else every 5 s. A node that dies or does not come up is reported with its exit code and last log
lines, and bringup then stops the rest and exits 1 (as when the vehicle refuses arming or
OFFBOARD). A bad scenario or parameter file (one line naming the file and the key) or a
non-finite goal: exit code 2. At the end it prints the run's metrics from the bag (the same as
``fts-analyze``) and writes ``DIR/metrics.json`` and ``DIR/run.png``. A Ctrl-C pressed again
while the nodes stop does not cut their stop short; once they are stopped, one cuts the summary
short (exit 130, the bag complete).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Sequence

from fts_aerial import realtime
from fts_aerial.graph import (DEFAULT_CLOCK, PROFILES, NodeSpec, check_node_parameters,
                              mavlink_urls, plan_nodes, station_spec)

#: the plant's exit code when a node stopped answering in lockstep (nodes.plant.EXIT_NO_ANSWER)
EXIT_NO_ANSWER = 3

__all__ = ['main', 'StatusBoard', 'GraphRun', 'RunPlan', 'plan_run']

# SCHED_FIFO priorities under --realtime: the simulated vehicle (mocap hardware) first
RT_PRIORITY = {'plant': 60, 'estimator': 50, 'controller': 50, 'mavlink_bridge': 50}
# the sources stop first, so the bag ends with the flight; the recorder stops last
STOP_ORDER = ['plant', 'replay', 'estimator', 'controller', 'mavlink_bridge', 'viz', 'station',
              'recorder']
#: the profiles whose flight starts with the pre-flight check (fts-preflight), before arming
PREFLIGHT_PROFILES = ('field', 'sitl')
#: the check waits at most this long for every stream and node to be heard first [s]
PREFLIGHT_DISCOVERY_S = 20.0
#: a node that has not reported on /diagnostics this long after its start is taken as failed [s]
#: (a loaded machine can take tens of seconds to start a Python node and discover it)
NODE_UP_TIMEOUT_S = 60.0


@dataclass
class Child:
    """A running node."""

    spec: NodeSpec
    proc: subprocess.Popen[bytes]
    log_path: Path
    log: IO[bytes]

    def tail(self, n: int = 12) -> str:
        """The last ``n`` lines of its log."""
        if not self.log.closed:
            self.log.flush()
        try:
            lines = self.log_path.read_text(errors='replace').splitlines()
        except OSError:
            return ''
        return '\n'.join('    ' + line for line in lines[-n:])


class StatusBoard:
    """What the status line shows, from the nodes' /diagnostics reports (no graph of its own).

    The estimator reports the largest swing between two reports, so the maximum is exact.
    """

    def __init__(self, goal: Sequence[float]) -> None:
        self.goal = list(goal)
        self.position: list[float] | None = None
        self.swing_deg = [float('nan')] * 2
        self.max_swing_deg = 0.0
        self.damage: list[float] = [0.0] * 4
        self.cmd_rate = float('nan')
        self.controller_mode = ''
        self.truth = False
        self.phase = ''  # the controller's flight phase, with flight phases on
        self.scheduling: dict[str, str] = {}  # node -> its scheduling policy, as it reports
        #: the recorder's last report: publishers matched per topic, and how many reports came
        self.recorder_matched: dict[str, int] = {}
        self.recorder_reports = 0
        #: the plant's word that the flight is over (its duration flown, a crash), '' until then
        self.flight_over = ''
        self.realtime_factor = float('nan')  # the plant's simulated time over the wall's

    @staticmethod
    def _floats(text: str | None) -> list[float] | None:
        try:
            values = json.loads(text) if text else None
            return [float(v) for v in values] if isinstance(values, list) else None
        except (ValueError, TypeError):
            return None

    def update(self, msg: Any) -> None:
        """Take one DiagnosticArray."""
        for st in msg.status:
            values = {kv.key: kv.value for kv in st.values}
            if 'scheduling' in values:
                self.scheduling[st.name.rsplit('/', 1)[-1]] = values['scheduling']
            if st.name == '/fts/controller':
                try:
                    self.cmd_rate = float(values.get('cmd_rate_hz', 'nan'))
                except ValueError:
                    pass
                self.controller_mode = st.message
                self.phase = values.get('phase', self.phase)
            elif st.name == '/fts/plant':
                position = self._floats(values.get('position_m'))
                if position is not None and values.get('sim_time_s', '0') != '0':
                    self.truth = True
                    self.position = position
                damage = self._floats(values.get('rotor_damage'))
                if damage is not None and len(damage) == 4:
                    self.damage = damage
                self.flight_over = values.get('flight_over', '') or self.flight_over
                try:
                    self.realtime_factor = float(values.get('realtime_factor', 'nan'))
                except ValueError:
                    pass
            elif st.name == '/fts/recorder' and 'matched_publishers' in values:
                try:
                    matched = json.loads(values['matched_publishers'])
                except ValueError:
                    matched = None
                if isinstance(matched, dict):
                    self.recorder_matched = {str(k): int(v) for k, v in matched.items()
                                             if isinstance(v, int)}
                    self.recorder_reports += 1
            elif st.name == '/fts/estimator':
                position = self._floats(values.get('position_m'))
                if position is not None and not self.truth:
                    self.position = position
                swing = self._floats(values.get('swing_deg'))
                if swing is not None and len(swing) == 2:
                    self.swing_deg = swing
                top = self._floats(values.get('swing_max_deg'))
                if top is not None and len(top) == 2 and all(map(math.isfinite, top)):
                    self.max_swing_deg = max(self.max_swing_deg, *top)

    def line(self, elapsed: float) -> str:
        """One status line."""
        err = float('nan')
        if self.position is not None:
            err = math.dist(self.position, self.goal)
        damaged = ', '.join(f'r{i + 1} {d * 100:.0f}%' for i, d in enumerate(self.damage)
                            if d > 1e-6) or 'none'
        phase = f'{self.phase} | ' if self.phase else ''
        return (f't {elapsed:6.1f} s | {phase}cmd {self.cmd_rate:5.1f} Hz | error {err:6.3f} m | '
                f'swing {self.swing_deg[0]:5.1f} {self.swing_deg[1]:5.1f} deg '
                f'(max {self.max_swing_deg:4.1f}) | damage {damaged}')


class Status:
    """The bringup's own node: the status board fed from /diagnostics, discovery, goal, services.

    It subscribes to nothing else: every subscriber of a 100 Hz control-path topic costs that
    topic's publisher time on each message, so the status line takes what the nodes report once
    a second.
    """

    def __init__(self, goal: Sequence[float], *, sim_time: bool = False) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.parameter import Parameter

        from fts_aerial.nodes.qos import topic_qos
        self.rclpy = rclpy
        rclpy.init()
        # on the simulated clock bringup's own time (the sortie's, the status line's) is the
        # plant's /clock, as every node's
        self.node = rclpy.create_node(
            'bringup', namespace='/fts',
            parameter_overrides=[Parameter('use_sim_time', value=True)] if sim_time else [])
        self.board = StatusBoard(goal)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self.board.update,
                                      topic_qos('/diagnostics'))
        self.phase = ''
        self.phases: list[tuple[float, str]] = []
        self.preflight_pub: Any = None  # the pre-flight report, latched while bringup runs

    def now_s(self) -> float:
        """The node clock's time [s]: simulated time on the simulated clock (0 before any)."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    def spin(self, seconds: float) -> None:
        """Process callbacks for about ``seconds`` of the wall clock."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.rclpy.spin_once(self.node, timeout_sec=max(0.0, end - time.monotonic()))

    def node_up(self, name: str) -> bool:
        """Whether /fts/<name> is in the graph."""
        return ('/fts', name) in [(ns, n) for n, ns in
                                  self.node.get_node_names_and_namespaces()]

    def call(self, service: str, value: bool | None, timeout: float = 5.0) -> tuple[bool, str]:
        """Call a std_srvs/SetBool service (``value`` None: a std_srvs/Trigger one).

        Returns (success, message).
        """
        from std_srvs.srv import SetBool, Trigger
        kind: Any = Trigger if value is None else SetBool
        client = self.node.create_client(kind, service)
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                return False, f'{service} not available'
            future = client.call_async(Trigger.Request() if value is None
                                       else SetBool.Request(data=value))
            end = time.monotonic() + timeout
            while not future.done() and time.monotonic() < end:
                self.spin(0.05)
            if not future.done():
                return False, f'{service}: no answer'
            res = future.result()
            return bool(res.success), str(res.message)
        finally:
            self.node.destroy_client(client)

    def arm_and_offboard(self, give_up: Any, timeout: float = 60.0) -> bool:
        """Arm, then switch to OFFBOARD through the bridge's services.

        It retries while the bridge refuses (the setpoint stream must run for a second first).
        """
        end = time.monotonic() + timeout
        for service in ('/fts/mavlink/arm', '/fts/mavlink/offboard'):
            while True:
                ok, text = self.call(service, True)
                print(f'  {service}: {text}', flush=True)
                if ok:
                    break
                if give_up() or time.monotonic() > end:
                    return False
                self.spin(0.5)
        return True

    def wait_settled(self, nodes: Sequence[str], give_up: Any, timeout: float = 60.0) -> bool:
        """Wait until discovery has settled.

        Every subscriber the started nodes need on the main topics must be known to the graph:
        a flight that starts while endpoints are still being matched can lose its first
        commands or bag them late. With a recorder, discovery between two other nodes is not
        seen from here: the recorder reports, per topic, the publishers matched to its
        subscription, and the flight waits until a report made after the graph settled shows
        every publisher of the started nodes matched (a busy machine matched the controller's
        /fts/disturbance/force to the recorder 0.2 s into a flight: the bag lost the estimate's
        first samples).
        """
        need = {'/fts/state/odom': int('controller' in nodes) + int('recorder' in nodes),
                '/mocap/quad/pose': int('estimator' in nodes) + int('recorder' in nodes),
                '/fts/cmd': int('plant' in nodes or 'mavlink_bridge' in nodes)
                + int('recorder' in nodes),
                '/fts/goal': int('controller' in nodes) + int('recorder' in nodes)}
        end = time.monotonic() + timeout
        while time.monotonic() < end and not give_up():
            if all(len(self.node.get_subscriptions_info_by_topic(t)) >= n
                   for t, n in need.items()):
                break
            self.spin(0.1)
        else:
            return False
        if 'recorder' not in nodes:
            self.spin(0.5)  # a little more for the matching itself
            return True
        reports = self.board.recorder_reports
        while time.monotonic() < end and not give_up():
            self.spin(0.1)
            if self.board.recorder_reports <= reports:
                continue
            missing = self.unmatched_by_recorder()
            if not missing:
                return True
            reports = self.board.recorder_reports
        print(f'fts-bringup: warning: the recorder has not matched {self.unmatched_by_recorder()}'
              ': the bag may lack their first messages', file=sys.stderr, flush=True)
        return False

    def unmatched_by_recorder(self) -> list[str]:
        """Recorded topics with publishers (not this node) the recorder's last report lacks."""
        own = self.node.get_name()
        missing = []
        for topic, matched in sorted(self.board.recorder_matched.items()):
            publishers = [i for i in self.node.get_publishers_info_by_topic(topic)
                          if i.node_name != own]
            if matched < len(publishers):
                missing.append(topic)
        return missing

    def set_rotor_damage(self, fractions: Sequence[float], timeout: float = 5.0
                         ) -> tuple[bool, str]:
        """Set the simulated plant's ``rotor_damage`` parameter; (success, message)."""
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters
        service = '/fts/plant/set_parameters'
        client = self.node.create_client(SetParameters, service)
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                return False, f'{service} not available'
            value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                                   double_array_value=[float(v) for v in fractions])
            future = client.call_async(SetParameters.Request(
                parameters=[Parameter(name='rotor_damage', value=value)]))
            end = time.monotonic() + timeout
            while not future.done() and time.monotonic() < end:
                self.spin(0.05)
            if not future.done():
                return False, f'{service}: no answer'
            result = future.result().results[0]
            return bool(result.successful), str(result.reason)
        finally:
            self.node.destroy_client(client)

    def watch_phase(self) -> None:
        """Follow /fts/flight/phase (latched) into ``phase`` and ``phases`` (time, phase)."""
        from std_msgs.msg import String

        from fts_aerial.nodes.qos import topic_qos

        def on_phase(msg: Any) -> None:
            self.phase = str(msg.data)
            self.phases.append((self.now_s(), self.phase))
        self.node.create_subscription(String, '/fts/flight/phase', on_phase,
                                      topic_qos('/fts/flight/phase'))

    def publish_goal(self, goal: Sequence[float]) -> Any:
        """Latch a goal on /fts/goal (kept alive by this process)."""
        from geometry_msgs.msg import PointStamped

        from fts_aerial.nodes.clock import now_ns
        from fts_aerial.nodes.qos import topic_qos
        from msg_adapters.ros import goal_msg
        pub = self.node.create_publisher(PointStamped, '/fts/goal', topic_qos('/fts/goal'))
        pub.publish(goal_msg(now_ns(self.node), goal))
        self.board.goal = list(goal)
        return pub

    def close(self) -> None:
        """Leave the graph."""
        self.node.destroy_node()
        self.rclpy.try_shutdown()


class SortieDriver:
    """Flies a scenario's sortie through the flight services, one :meth:`step` at a time.

    :class:`~fts_aerial.core.flight.SortieSequencer` says what is due; this does it over DDS:
    the Trigger services, the goal on /fts/goal, the damage through the plant's
    ``rotor_damage`` (``damage``), the disarm through the bridge (``disarm``). ``failed`` says
    why a sortie did not end landed; ``done`` that it ended.
    """

    def __init__(self, status: 'Status', sortie: Any, goal: Sequence[float], *,
                 disarm: bool, damage: bool) -> None:
        from fts_aerial.core.flight import SortieSequencer
        self.status, self.sortie, self.goal = status, sortie, list(goal)
        self.seq = SortieSequencer(sortie, damage=damage, disarm=disarm)
        self.goal_pub: Any = None
        self._t0 = status.now_s()  # the node clock: simulated time on the simulated clock
        self._seen = 0  # phases printed
        status.watch_phase()

    @property
    def failed(self) -> str | None:
        """Why the sortie did not end as planned, or None."""
        return self.seq.failed

    @failed.setter
    def failed(self, why: str) -> None:
        self.seq.failed = why

    @property
    def done(self) -> bool:
        """Whether the sortie is over (landed and disarmed, or given up)."""
        return self.seq.finished

    def _print_phases(self) -> None:
        for t, phase in self.status.phases[self._seen:]:
            print(f'\n  phase {phase} at {t - self._t0:5.1f} s', flush=True)
        self._seen = len(self.status.phases)

    def step(self) -> None:
        """Do what the sortie has due now."""
        from fts_aerial.core.flight import SortieAction as A
        st = self.status
        self._print_phases()
        now = st.now_s()
        action = self.seq.next(now, st.phase)
        if action is None:
            return
        ok, text = True, ''
        if action is A.TAKEOFF:
            ok, text = st.call('/fts/flight/takeoff', None)
            if ok:
                print(f'\n  /fts/flight/takeoff: {text}', flush=True)
        elif action is A.GOAL:
            self.goal_pub = st.publish_goal(self.goal)
            print(f'\n  goal {self.goal} m published on /fts/goal', flush=True)
        elif action is A.DAMAGE:
            ok, text = st.set_rotor_damage(self.sortie.rotor_damage)
            print(f'\n  rotor damage {list(self.sortie.rotor_damage)} set'
                  + ('' if ok else f': refused ({text})'), flush=True)
        elif action is A.LAND:
            ok, text = st.call('/fts/flight/land', None)
            print(f'\n  /fts/flight/land: {text}', flush=True)
        elif action is A.DISARM:
            ok, text = st.call('/fts/mavlink/arm', False)
            print(f'\n  /fts/mavlink/arm false: {text}', flush=True)
        self.seq.result(st.now_s(), action, ok, text)
        if self.seq.finished and self.seq.failed is not None:
            print(f'\nfts-bringup: sortie: {self.seq.failed}', file=sys.stderr, flush=True)


def _set_stop_signals(handler: Any) -> None:
    """Ctrl-C (SIGINT) and SIGTERM to ``handler``.

    fts-bringup's signals go through three stages. While the nodes run, a signal asks for a stop.
    The nodes run in their own sessions, so a Ctrl-C reaches only bringup. Bringup then stops
    them, and a further Ctrl-C must not end bringup before them, or they would fly on without
    it. Once they are stopped and the bag is closed, the first signal cuts the summary short
    and later ones are ignored until the process exits.
    """
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


class _SummaryInterrupted(BaseException):
    """A signal during the summary.

    It is not a KeyboardInterrupt: with one raised in the summary and caught, the interpreter
    still ended the process now and then by SIGINT at exit (exit -2, not main's 130).
    """


def _interrupt_once(_signum: int, _frame: Any) -> None:
    """The first signal during the summary interrupts it; the ones after it are ignored."""
    _set_stop_signals(signal.SIG_IGN)
    raise _SummaryInterrupted


def _stop(children: list[Child], timeout_s: float = 8.0) -> None:
    order = sorted(children, key=lambda c: STOP_ORDER.index(c.spec.name)
                   if c.spec.name in STOP_ORDER else 0)
    for child in order:
        if child.proc.poll() is None:
            child.proc.send_signal(signal.SIGINT)
            try:
                child.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                child.proc.terminate()
                try:
                    child.proc.wait(timeout=3.0)
                except subprocess.TimeoutExpired:
                    child.proc.kill()
                    child.proc.wait()
        child.log.close()


def _dead(children: list[Child]) -> Child | None:
    for c in children:
        if c.proc.poll() is not None:
            return c
    return None


def _parser() -> argparse.ArgumentParser:
    """fts-bringup's options."""
    from fts_aerial.core.controllers import CONTROLLERS
    p = argparse.ArgumentParser(prog='fts-bringup', description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog='\n'.join(__doc__.splitlines()[4:]))
    p.add_argument('--profile', choices=sorted(PROFILES), default='sim',
                   help='which nodes run where (below; default sim)')
    p.add_argument('--scenario', default='hover_blade_damage', metavar='NAME',
                   help='scenario file, or a name looked up in $FTS_PARAMS_PATH, params/ and '
                   'share/fts_aerial/params (default hover_blade_damage): vehicle and gains '
                   'files, start, goal, damage events, mocap model')
    p.add_argument('--controller', choices=sorted(CONTROLLERS), default='proposed',
                   help='control law (default proposed)')
    p.add_argument('--duration', type=float, metavar='S',
                   help='flight time, then stop (default: the scenario duration; 0 = until '
                   'Ctrl-C)')
    p.add_argument('--record', metavar='DIR', help='record every topic to DIR/run.mcap, the '
                   'logs to DIR/logs/, the summary to DIR/metrics.json and DIR/run.png '
                   '(without: no recorder, logs in a temporary directory)')
    p.add_argument('--goal', type=float, nargs=3, metavar=('X', 'Y', 'Z'),
                   help='goal (world, m); default: the scenario goal')
    p.add_argument('--params', type=Path, nargs='+', default=[], metavar='FILE',
                   help='further ROS 2 parameter files, given to every node after its own')
    p.add_argument('--only', metavar='NODE,...',
                   help='start only these nodes of the profile (comma-separated)')
    p.add_argument('--domain-id', type=int, metavar='N',
                   help='ROS_DOMAIN_ID in the sim and sitl profiles (default: the '
                   "environment's, else one derived from the process id)")
    p.add_argument('--mavlink-url', metavar='URL',
                   help='add the MAVLink bridge to the profile, talking to URL (udpout:HOST:PORT, '
                   'udpin:HOST:PORT, tcp:HOST:PORT or a serial device; e.g. '
                   'udpin:127.0.0.1:14540 for PX4 SITL, which sends to 14540); in sitl, '
                   'instead of the emulated PX4')
    p.add_argument('--clock', choices=('sim', 'wall'),
                   help='whose time the flight runs on: sim (the default with a simulated '
                   'plant, sim and sitl: the plant drives simulated time in lockstep with the '
                   'nodes, as fast as they answer) or wall (real time; field has only this)')
    p.add_argument('--pace', type=float, default=None, metavar='R',
                   help='--clock sim: at most R times real time (default: as fast as the '
                   'graph answers; 1 with --station: an operator watches)')
    p.add_argument('--realtime', action=argparse.BooleanOptionalAction, default=True,
                   help='SCHED_FIFO for the control path (default; needs root, '
                   'CAP_SYS_NICE or an rtprio limit, else the nodes run on without)')
    p.add_argument('--skip-preflight', action='store_true',
                   help='field and sitl: arm without the pre-flight check (warned)')
    p.add_argument('--preflight-duration', type=float, default=3.0, metavar='S',
                   help='how long the pre-flight check watches the graph (default 3 s)')
    p.add_argument('--viz', action=argparse.BooleanOptionalAction, default=True,
                   help='start the viz node: /tf, /fts/viz/markers and the tracks for RViz 2, '
                   'Foxglove or Lichtblick (default: on)')
    p.add_argument('--station', action='store_true',
                   help='start fts-station, the web ground station (docs/station.md); a '
                   'sortie is then flown from its page, not by bringup')
    p.add_argument('--station-port', type=int, default=8080, metavar='PORT',
                   help='the station page\'s port (default 8080; its WebSocket the next one)')
    p.add_argument('--station-host', default='127.0.0.1', metavar='HOST',
                   help='the address the station binds (default 127.0.0.1)')
    p.add_argument('--station-token', default=None, metavar='TOKEN',
                   help='the token the station\'s commands must carry')
    p.add_argument('--quiet', action='store_true', help='no live status line')
    return p


@dataclass
class RunPlan:
    """What one run of the graph is: the checked options, the scenario, the nodes."""

    args: argparse.Namespace
    scenario: Any
    goal: list[float]
    duration_s: float
    clock: str  # 'sim' or 'wall'
    pace: float  # simulated time at most this many times real time (0: as fast as it goes)
    run_dir: Path
    bag: Path | None
    specs: list[NodeSpec]
    preflight: Any  # the pre-flight check's plan, or None


def plan_run(argv: Sequence[str] | None) -> RunPlan | int:
    """Read the options, the scenario and the parameters; the run's plan or an exit code (2).

    Every node's configuration is built here by the nodes' own loaders, before anything starts.
    """
    args = _parser().parse_args(argv)
    from fts_aerial.core.params import ParamsError
    from fts_aerial.core.scenario import load_scenario
    try:
        for f in args.params:
            if not f.is_file():
                raise ParamsError(str(f), '<file>', 'no such parameter file')
        # with the --params files over it, as the nodes read it (goal, duration, sortie)
        scenario = load_scenario(args.scenario, args.params)
    except ParamsError as exc:
        print(f'fts-bringup: {exc}', file=sys.stderr)
        return 2
    if not (math.isfinite(args.preflight_duration) and args.preflight_duration > 0.5):
        print('fts-bringup: --preflight-duration must be above 0.5 s', file=sys.stderr)
        return 2
    if args.goal is not None and not all(math.isfinite(v) for v in args.goal):
        print('fts-bringup: --goal needs three finite coordinates', file=sys.stderr)
        return 2
    clock = args.clock or DEFAULT_CLOCK[args.profile]
    only = [n.strip() for n in args.only.split(',')] if args.only else None
    if clock == 'sim' and only is not None and 'plant' not in only:
        clock = 'wall' if args.clock is None else clock  # no plant started: no one drives it
    if clock == 'sim' and args.profile == 'field':
        print('fts-bringup: --clock sim needs a simulated plant, which the field profile has '
              'not (its time is the vehicle\'s: --clock wall)', file=sys.stderr)
        return 2
    if clock == 'sim' and args.mavlink_url and args.profile != 'sitl':
        print('fts-bringup: --clock sim with --mavlink-url: a flight controller outside the '
              'graph runs on the wall clock (use --clock wall)', file=sys.stderr)
        return 2
    if args.pace is not None and (clock != 'sim' or not math.isfinite(args.pace) or
                                  args.pace < 0.0):
        print('fts-bringup: --pace R needs --clock sim and R >= 0 (0: as fast as the graph '
              'answers)', file=sys.stderr)
        return 2
    pace = args.pace if args.pace is not None else (1.0 if args.station else 0.0)
    goal = list(args.goal) if args.goal is not None else list(scenario.goal_m)
    duration = scenario.duration_s if args.duration is None else args.duration
    if args.profile in ('sim', 'sitl'):
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        if args.domain_id is not None:
            os.environ['ROS_DOMAIN_ID'] = str(args.domain_id)
        else:
            os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
    run_dir = Path(args.record) if args.record else Path(tempfile.mkdtemp(prefix='fts_run_'))
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / 'logs').mkdir(exist_ok=True)
    bag = run_dir / 'run.mcap' if args.record else None
    meta = {'scenario': scenario.name, 'controller': args.controller, 'profile': args.profile,
            'goal_m': goal, 'source': 'fts-bringup', 'clock': clock}
    mavlink_url, plant_url = mavlink_urls(args.profile, args.mavlink_url)
    # a sortie ends when it has landed; a flight after its duration (the plant says so)
    flight_s = duration if scenario.sortie is None else 0.0
    specs = plan_nodes(args.profile, scenario, args.controller, bag, args.params, only, meta,
                       mavlink_url, plant_url, clock=clock, pace=pace,
                       flight_duration_s=max(flight_s, 0.0))
    if not args.viz:
        specs = [s for s in specs if s.name != 'viz']
    if args.station:
        host = args.station_host
        if host not in ('127.0.0.1', 'localhost', '::1') and not args.station_token:
            print(f'fts-bringup: --station-host {host} needs --station-token (commands '
                  'would be open to the network)', file=sys.stderr)
            return 2
        specs.append(station_spec(scenario, host, args.station_port, args.station_token,
                                  sim_time=clock == 'sim'))
    preflight_plan = None
    try:
        check_node_parameters(specs)
        if args.profile in PREFLIGHT_PROFILES and not args.skip_preflight:
            from fts_aerial.preflight import plan_check
            if {'estimator', 'controller'} <= {s.name for s in specs}:
                preflight_plan = plan_check(args.profile, scenario, specs, args.params)
    except ParamsError as exc:
        print(f'fts-bringup: {exc}', file=sys.stderr)
        return 2
    return RunPlan(args, scenario, goal, duration, clock, pace, run_dir, bag, specs,
                   preflight_plan)


class GraphRun:
    """One run of the graph, step by step: :meth:`run` calls them in order.

    :meth:`start_nodes` (the recorder, then the rest; a node that dies or does not come up
    ends the run), :meth:`settle` (discovery, the goal), :meth:`check` (the pre-flight check),
    :meth:`arm`, :meth:`fly` (the status line, the sortie, the end of the flight), then
    :meth:`stop_nodes` (always) and :meth:`report` (a failed node, the summary). With
    ``--clock sim`` the plant starts the simulated clock (``/clock``) as it comes up and ends
    the flight after its duration (``flight_over`` in its /diagnostics); every other node,
    bringup's own included, follows it.
    """

    def __init__(self, plan: RunPlan) -> None:
        self.plan = plan
        self.args = plan.args
        self.names = {s.name for s in plan.specs}
        self.children: list[Child] = []
        self.failed: Child | None = None
        self.interrupted = False
        self.status: Status | None = None
        self.goal_pub: Any = None
        self.driver: SortieDriver | None = None
        self.flight_over = ''  # the plant's word on why the flight ended (sim clock)

    # the steps ----------------------------------------------------------------------------------
    def run(self) -> int:
        """Every step in order; the exit code."""
        plan = self.plan
        self._announce()
        self.status = Status(plan.goal, sim_time=plan.clock == 'sim')
        _set_stop_signals(self._on_signal)
        try:
            steps = (self.start_nodes, self.settle, self.check, self.arm)
            for step in steps:
                code = step()
                if code is not None:
                    return code
                if not self.going:
                    break
            if self.going:
                self.fly()
        finally:
            self.stop_nodes()
        return self.report()

    @property
    def going(self) -> bool:
        """Whether the run goes on (no node failed, no stop asked)."""
        return self.failed is None and not self.interrupted

    def _announce(self) -> None:
        plan, args = self.plan, self.args
        clock = 'simulated (lockstep' + (f', at most {plan.pace:g} x real time)' if plan.pace
                                         else ', as fast as the graph answers)') \
            if plan.clock == 'sim' else 'wall'
        print(f'fts-bringup: profile {args.profile}, scenario {plan.scenario.name}, controller '
              f'{args.controller}, clock {clock}, '
              f'ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID", "0")}, '
              f'logs in {plan.run_dir / "logs"}', flush=True)
        if args.realtime:
            print(f'  real-time: SCHED_FIFO for '
                  f'{", ".join(s.name for s in plan.specs if s.name in RT_PRIORITY)}', flush=True)
        if 'plant' in self.names:  # the simulated mocap's noise is the scenario's
            from fts_aerial.core.estimator import noise_advice
            advice = noise_advice(plan.scenario.mocap.position_noise_std_m,
                                  plan.scenario.estimator)
            if advice is not None:
                print(f'  warning: {advice}', flush=True)

    def _on_signal(self, _signum: int, _frame: Any) -> None:
        self.interrupted = True

    def _spawn(self, spec: NodeSpec) -> Child:
        log_path = self.plan.run_dir / 'logs' / f'{spec.name}.log'
        log = open(log_path, 'wb')
        env = dict(os.environ)
        env.pop(realtime.ENV_PRIORITY, None)
        if self.args.realtime and spec.name in RT_PRIORITY:
            env[realtime.ENV_PRIORITY] = str(RT_PRIORITY[spec.name])
        proc = subprocess.Popen(spec.command(), stdout=log, stderr=subprocess.STDOUT,
                                env=env, start_new_session=True)
        return Child(spec, proc, log_path, log)

    def start_nodes(self) -> int | None:
        """The recorder first (so the bag holds everything), then the others together.

        Each must be in the graph within :data:`NODE_UP_TIMEOUT_S`; one that dies first or
        does not come up is the run's failure. On the simulated clock the plant publishes
        ``/clock`` from its start: the others' timers run on it.
        """
        status = self.status
        assert status is not None
        specs = self.plan.specs
        waves = [[s for s in specs if s.name == 'recorder'],
                 [s for s in specs if s.name != 'recorder']]
        for wave in (w for w in waves if w):
            started = [self._spawn(spec) for spec in wave]
            self.children.extend(started)
            deadline = time.monotonic() + NODE_UP_TIMEOUT_S
            pending = list(started)
            while pending:
                for child in [c for c in pending if status.node_up(c.spec.name)]:
                    print(f'  {child.spec.name:<11} up (pid {child.proc.pid})', flush=True)
                    pending.remove(child)
                if not pending:
                    break
                dead = next((c for c in pending if c.proc.poll() is not None), None)
                if dead is not None or time.monotonic() > deadline or self.interrupted:
                    if not self.interrupted:
                        self.failed = dead or pending[0]
                    return None
                status.spin(0.05)
            if wave[0].name == 'recorder':
                status.spin(0.3)  # let it discover the first topics
        print(f'  graph up: {", ".join(s.name for s in specs)}', flush=True)
        return None

    def settle(self) -> int | None:
        """Wait until discovery has settled, then latch the goal (a sortie's comes later)."""
        status = self.status
        assert status is not None
        if 'controller' not in self.names:
            return None
        status.wait_settled(sorted(self.names), lambda: self.interrupted)
        if self.plan.scenario.sortie is None and self.going:
            self.goal_pub = status.publish_goal(self.plan.goal)  # latched
            print(f'  goal {self.plan.goal} m published on /fts/goal', flush=True)
        return None

    def check(self) -> int | None:
        """The pre-flight check (field, sitl): on no-go nothing is armed and the run ends (1)."""
        args, plan = self.args, self.plan
        if args.skip_preflight and args.profile in PREFLIGHT_PROFILES:
            print('fts-bringup: warning: pre-flight check skipped (--skip-preflight)',
                  file=sys.stderr, flush=True)
        if plan.preflight is None:
            return None
        assert self.status is not None
        if not _preflight(self.status, plan.preflight, args.preflight_duration):
            print('fts-bringup: pre-flight check no-go: not arming (fix the rows above, '
                  'or --skip-preflight to fly anyway)', file=sys.stderr, flush=True)
            return 1  # the nodes are stopped by run()
        return None

    def arm(self) -> int | None:
        """Arm and switch to OFFBOARD through the bridge (with one); the sortie's driver."""
        status = self.status
        assert status is not None
        if 'mavlink_bridge' in self.names:
            if not status.arm_and_offboard(lambda: self.interrupted or
                                           _dead(self.children) is not None):
                self.failed = _dead(self.children)
                if self.going:
                    print('fts-bringup: the vehicle did not accept arming and OFFBOARD',
                          file=sys.stderr)
                    return 1
                return None
        if self.plan.scenario.sortie is not None and 'controller' in self.names and \
                'station' not in self.names:
            self.driver = SortieDriver(status, self.plan.scenario.sortie, self.plan.goal,
                                       disarm='mavlink_bridge' in self.names,
                                       damage='plant' in self.names)
        return None

    def fly(self) -> None:
        """Watch the flight until it ends: its duration, the sortie's end, the plant's word.

        The time is the graph's: simulated time from the plant's ``/clock`` on the simulated
        clock (the plant itself ends the flight there), else the wall clock.
        """
        status, args, plan = self.status, self.args, self.plan
        assert status is not None
        t0 = status.now_s()
        last_line = -math.inf
        rt_checked = not args.realtime
        tty = sys.stdout.isatty() and not args.quiet
        wall0 = time.monotonic()  # the processes' start-up (scheduling), not the flight's time
        while not self.interrupted:
            status.spin(0.1)
            elapsed = status.now_s() - t0
            dead = _dead(self.children)
            if dead is not None:
                self.failed = dead
                break
            if not args.quiet and (tty or elapsed - last_line >= 5.0):
                line = status.board.line(elapsed)
                print(('\r' + line + '   ') if tty else line, end='' if tty else '\n',
                      flush=True)
                last_line = elapsed
            rt_nodes = [s.name for s in plan.specs if s.name in RT_PRIORITY]
            heard = all(n in status.board.scheduling for n in rt_nodes)
            if not rt_checked and (heard or status.board.flight_over) and \
                    time.monotonic() - wall0 >= 2.5:
                rt_checked = True
                normal = [s.name for s in plan.specs if s.name in RT_PRIORITY and
                          status.board.scheduling.get(s.name, 'SCHED_FIFO').startswith(
                              'SCHED_OTHER')]
                if normal:
                    print(f'{chr(10) if tty else ""}  real-time refused for '
                          f'{", ".join(normal)} (no root, CAP_SYS_NICE or rtprio limit; '
                          'see its log): normal scheduling', flush=True)
            if status.board.flight_over.startswith('lockstep:'):
                # a node stopped answering: the plant says whom and exits (EXIT_NO_ANSWER)
                plant = next(c for c in self.children if c.spec.name == 'plant')
                try:
                    plant.proc.wait(timeout=10.0)
                except subprocess.TimeoutExpired:
                    pass
                self.failed = plant
                break
            if status.board.flight_over:
                self.flight_over = status.board.flight_over
                print(f'{chr(10) if tty else ""}  flight over: {self.flight_over}', flush=True)
                if self.driver is not None and not self.driver.done:
                    self.driver.failed = f'the flight ended: {self.flight_over}'
                break
            if self.driver is not None:
                self.driver.step()
                if self.driver.done:
                    break
            if plan.duration_s > 0 and elapsed >= plan.duration_s and \
                    (plan.clock == 'wall' or self.driver is not None):
                if self.driver is not None:
                    self.driver.failed = ('not landed within the time limit '
                                          f'({plan.duration_s:g} s)')
                    print(f'\nfts-bringup: sortie: {self.driver.failed}', file=sys.stderr)
                break
        if tty:
            print()

    def stop_nodes(self) -> None:
        """Stop every node (sources first, recorder last) and leave the graph.

        The nodes run in their own sessions (a Ctrl-C reaches only bringup): a second Ctrl-C
        while they stop must not end bringup before them, or they fly on without it.
        """
        status = self.status
        if status is not None:
            for pub in (self.goal_pub, self.driver.goal_pub if self.driver else None):
                if pub is not None:
                    status.node.destroy_publisher(pub)
        _stop(self.children)
        if status is not None:
            status.close()
        _set_stop_signals(signal.SIG_IGN)  # the nodes are stopped and the bag closed

    def report(self) -> int:
        """A failed node with its log's last lines (1), else the run's summary from the bag."""
        if self.failed is not None:
            code = self.failed.proc.returncode
            why = 'did not come up' if code is None else f'exited with code {code}'
            if code == EXIT_NO_ANSWER and self.failed.spec.name == 'plant':
                why += ' (a node stopped answering in lockstep: see below)'
            print(f'fts-bringup: node {self.failed.spec.name} {why}; last lines of '
                  f'{self.failed.log_path}:\n{self.failed.tail()}', file=sys.stderr)
            return 1
        print('fts-bringup: stopped' + (' on request' if self.interrupted else ''), flush=True)
        for c in self.children:
            if c.spec.name == 'plant' and self.plan.clock == 'sim':
                line = next((ln.strip() for ln in reversed(c.tail(80).splitlines())
                             if 'real-time factor' in ln), None)
                if line is not None:
                    print('  ' + line[line.index('flight over'):] if 'flight over' in line
                          else line, flush=True)
            if c.spec.name == 'recorder':
                lines = c.tail(60).splitlines()
                start = next((i for i, line in enumerate(lines) if '[recorder]' in line), None)
                if start is not None:
                    print('\n'.join(line.strip() for line in lines[start:start + 1]))
        code = 0
        bag, scenario = self.plan.bag, self.plan.scenario
        if bag is not None and bag.is_file():
            _set_stop_signals(_interrupt_once)
            try:
                code = _summarise(bag, self.plan.run_dir, report=scenario.sortie is None)
                if scenario.sortie is not None and code == 0:
                    code = _summarise_sortie(bag, self.plan.run_dir, scenario)
            except _SummaryInterrupted:
                print(f'\nfts-bringup: summary interrupted; the bag is complete: {bag} '
                      f'(fts-analyze {bag} summarises it)', file=sys.stderr, flush=True)
                return 130
            finally:
                _set_stop_signals(signal.SIG_IGN)
        if self.driver is not None and self.driver.failed is not None:
            return 1
        return code


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fts-bringup``: plan the run, then run it step by step (GraphRun)."""
    plan = plan_run(argv)
    if isinstance(plan, int):
        return plan
    return GraphRun(plan).run()


def _preflight(status: Status, plan: Any, duration_s: float) -> bool:
    """Run the pre-flight check on bringup's own node, print its table; whether it is go."""
    from fts_aerial.core.preflight import Verdict, overall, table
    from fts_aerial.preflight import publish_report, run_check, title
    rows = run_check(status.node, status.spin, plan, duration_s, PREFLIGHT_DISCOVERY_S)
    print(table(rows, title(plan, duration_s)), flush=True)
    status.preflight_pub = publish_report(status.node, rows, duration_s=duration_s)
    return overall(rows) is Verdict.GO


def _summarise(bag: Path, run_dir: Path, *, report: bool = True) -> int:
    """The run's metrics (printed with ``report``; a sortie prints its own), JSON and figure."""
    from fts_aerial.analysis.cli import analyze_bag
    from fts_aerial.analysis.plots import plot_runs
    from fts_aerial.analysis.report import print_report, write_json
    from fts_aerial.bag.errors import BagError
    try:
        record, series = analyze_bag(bag)
    except BagError as exc:
        print(f'fts-bringup: cannot summarise {bag}: {exc}', file=sys.stderr)
        return 1
    if report:
        print_report([record], f'\n{record["scenario"]} through the live graph '
                     f'({record["duration_s"]:.1f} s recorded in {bag})')
    write_json([record], run_dir / 'metrics.json')
    plot_runs([series], run_dir / 'run.png')
    print(f'\nmetrics: {run_dir / "metrics.json"}  figure: {run_dir / "run.png"}')
    return 0


def _summarise_sortie(bag: Path, run_dir: Path, scenario: Any) -> int:
    """Print the sortie's figures from the bag and write DIR/sortie.json."""
    from fts_aerial.analysis.sortie import sortie_from_bag, sortie_table
    from fts_aerial.bag.errors import BagError
    try:
        figures = sortie_from_bag(bag, scenario.vehicle, scenario.ground,
                                  plot_to=run_dir / 'sortie.png')
    except BagError as exc:
        print(f'fts-bringup: cannot read the sortie from {bag}: {exc}', file=sys.stderr)
        return 1
    print('\n' + sortie_table(figures))
    (run_dir / 'sortie.json').write_text(json.dumps(figures, indent=2) + '\n')
    print(f'sortie: {run_dir / "sortie.json"}  figure: {run_dir / "sortie.png"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
