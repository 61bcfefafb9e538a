"""Benchmark: what this machine allows before any of fts_aerial's work, at 100 Hz.

The live graph's latency and period targets (issues #3 and #4) are spent on wake-ups, DDS hops
and publish calls as much as on the nodes' own work. This measures those parts bare, each in
its own processes, in one run, as ``fts-bringup --realtime`` runs the nodes (SCHED_FIFO 50 when
the machine grants it, :class:`~fts_aerial.nodes.executor.LeanExecutor`):

1. ``sleep``: a process sleeps to each instant of a 10 ms grid; how late it wakes;
2. ``udp``: a process on the grid sends a datagram on loopback to one blocked in ``recv``;
   send -> received (the kernel's and the virtual machine's wake-up of a sleeping process);
3. ``dds``: the same as a 100 Hz raw-CDR PoseStamped over rclpy and Fast DDS; publish call ->
   taken in the subscriber's callback, and the publish call itself; and which transport Fast
   DDS used (shared-memory ports mapped, UDP datagrams per message);
4. ``dds+udp``: as 3, and the subscriber sends a 60-byte datagram on loopback as soon as it
   has the message: publish call -> datagram handed to the socket. The bridge's path with
   none of its work (decode, frame change, MAVLink packing): the floor under issue #4's
   "p99 < 1 ms";
5. ``chain``: publisher -> relay -> subscriber, two DDS hops with a republish between, as the
   frame goes plant -> estimator -> controller: stamp -> taken at the end, and the period
   error of the end's takes (each interval minus 10 ms). With none of the nodes' work and no
   third hop to the plant, the floor under issue #3's "p99 < 3 ms" and "p99 period error
   < 1 ms".

    python bench/bench_floor.py [--duration S] [--rounds N]

All clocks are CLOCK_MONOTONIC, which every process on the machine shares.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from fts_aerial.realtime import scheduling

from benchlib import percentiles, probe_as_under_realtime

ROOT = Path(__file__).resolve().parents[1]
PERIOD_NS = 10_000_000  # 100 Hz, the control loop's rate
PRIORITY = 50  # the controller's under fts-bringup --realtime


def _sleep_until(due_ns: int) -> None:
    """Sleep to the monotonic instant ``due_ns``, as a 100 Hz loop does between its frames."""
    left = due_ns - time.monotonic_ns()
    if left > 0:
        time.sleep(left * 1e-9)


def _grid(count: int, start_ns: int):
    """The instants of a 10 ms grid from ``start_ns``, slept to one after the other."""
    for k in range(count):
        due = start_ns + k * PERIOD_NS
        _sleep_until(due)
        yield due


def _emit(samples: dict[str, list[int]]) -> None:
    print(json.dumps(samples), flush=True)


# --- roles, each its own process --------------------------------------------------------------

def role_sleep(count: int) -> None:
    """Sleep to each instant of the grid; record how late each wake-up is [ns]."""
    late = [time.monotonic_ns() - due for due in _grid(count, time.monotonic_ns() + PERIOD_NS)]
    _emit({'late': late})


def role_udp_rx(port_file: str, count: int) -> None:
    """Receive ``count`` datagrams; record (sent, received) [ns]."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(('127.0.0.1', 0))
    sock.settimeout(5.0)
    Path(port_file).write_text(str(sock.getsockname()[1]))
    pairs = []
    try:
        while len(pairs) < count:
            data = sock.recv(64)
            pairs.append((int.from_bytes(data[:8], 'little'), time.monotonic_ns()))
    except socket.timeout:
        pass
    _emit({'sent': [p[0] for p in pairs], 'received': [p[1] for p in pairs]})


def role_udp_tx(port: int, count: int) -> None:
    """Send a datagram carrying its send instant at each grid instant."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for _ in _grid(count, time.monotonic_ns() + 200 * 1_000_000):
        sock.sendto(time.monotonic_ns().to_bytes(8, 'little') + bytes(52), ('127.0.0.1', port))
    _emit({})


def _rclpy_node(name: str):
    """A node of its own and the nodes' executor, as the live graph's nodes have."""
    import rclpy

    from fts_aerial.nodes.executor import make_executor
    rclpy.init()
    node = rclpy.create_node(name)
    executor = make_executor()
    executor.add_node(node)
    return node, executor


def _qos():
    from fts_aerial.nodes.qos import topic_qos
    return topic_qos('/fts/state/odom')  # reliable, volatile: as the control path


def role_dds_pub(count: int, topic: str, waits_for: int) -> None:
    """Publish a raw-CDR PoseStamped stamped with the call's instant at each grid instant."""
    from geometry_msgs.msg import PoseStamped

    from msg_adapters import cdr
    node, executor = _rclpy_node('floor_pub')
    pub = node.create_publisher(PoseStamped, topic, _qos())
    deadline = time.monotonic() + 30
    while pub.get_subscription_count() < waits_for and time.monotonic() < deadline:
        executor.spin_once(0.05)
    time.sleep(1.0)  # let the subscribers' own matching settle
    called, returned = [], []
    for _ in _grid(count, time.monotonic_ns() + PERIOD_NS):
        t = time.monotonic_ns()
        pub.publish(cdr.pose_cdr(t, (0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0), 'world'))
        called.append(t)
        returned.append(time.monotonic_ns())
    time.sleep(0.5)
    _emit({'called': called, 'returned': returned})


def role_dds_sub(count: int, topic: str, relay_to: str, udp_port: int) -> None:
    """Take ``count`` messages; record (stamp, taken[, datagram sent]); relay them if asked.

    Also reports how many Fast DDS shared-memory ports the process has mapped.
    """
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import ExternalShutdownException

    from msg_adapters import cdr
    node, executor = _rclpy_node('floor_sub' if not relay_to else 'floor_relay')
    stamps, taken, sent = [], [], []
    relay = node.create_publisher(PoseStamped, relay_to, _qos()) if relay_to else None
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM) if udp_port else None
    datagram = bytes(60)

    def on_payload(data: bytes) -> None:
        t = time.monotonic_ns()
        stamp = cdr.pose_from_cdr(data)[0]
        if relay is not None:
            relay.publish(data)
        if sock is not None:
            sock.sendto(datagram, ('127.0.0.1', udp_port))
            sent.append(time.monotonic_ns())
        stamps.append(stamp)
        taken.append(t)

    node.create_subscription(PoseStamped, topic, on_payload, _qos(), raw=True)
    if relay is not None:
        deadline = time.monotonic() + 30
        while relay.get_subscription_count() == 0 and time.monotonic() < deadline:
            executor.spin_once(0.05)
    end = time.monotonic() + 60 + count * PERIOD_NS * 1e-9
    try:
        while len(taken) < count and time.monotonic() < end:
            executor.spin_once(0.5)
    except ExternalShutdownException:  # stopped early: report what came
        pass
    shm = {line.split()[-1] for line in Path('/proc/self/maps').read_text().splitlines()
           if '/dev/shm/fastrtps_port' in line}
    _emit({'stamp': stamps, 'taken': taken, 'sent': sent, 'shm_ports': [len(shm)]})


ROLES = {'sleep': role_sleep, 'udp_rx': role_udp_rx, 'udp_tx': role_udp_tx,
         'dds_pub': role_dds_pub, 'dds_sub': role_dds_sub}


# --- the orchestration -----------------------------------------------------------------------

def _spawn(env: dict[str, str], role: str, *args: object) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, __file__, '--role', role, *map(str, args)],
                            env=env, cwd=ROOT, stdout=subprocess.PIPE, text=True)


def _collect(proc: subprocess.Popen, timeout: float) -> dict[str, list[int]]:
    out, _ = proc.communicate(timeout=timeout)
    lines = [ln for ln in out.splitlines() if ln.startswith('{')]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f'a benchmark process failed (exit {proc.returncode})')
    return json.loads(lines[-1])


def _udp_out_datagrams() -> int:
    """UDP datagrams this machine has sent so far (/proc/net/snmp, all processes)."""
    lines = [ln.split() for ln in Path('/proc/net/snmp').read_text().splitlines()
             if ln.startswith('Udp:')]
    return int(lines[1][lines[0].index('OutDatagrams')])


def _ms(values) -> np.ndarray:
    return np.asarray(values, dtype=float) * 1e-6


def measure(count: int, domain: int) -> dict[str, float]:
    """The five layers once; prints each and returns the headline p99s [ms]."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(domain),
               OPENBLAS_NUM_THREADS='1')
    timeout = 120 + count * PERIOD_NS * 1e-9
    head: dict[str, float] = {}

    late = _ms(_collect(_spawn(env, 'sleep', count), timeout)['late'])
    print(f'  1 sleep to a 10 ms instant: woken late   {percentiles(late, 3)}')
    head['sleep: woken late, p99'] = float(np.percentile(late, 99))

    port_file = Path(f'/tmp/fts_bench_floor_{os.getpid()}.port')
    port_file.unlink(missing_ok=True)
    rx = _spawn(env, 'udp_rx', port_file, count)
    end = time.monotonic() + 10
    while not port_file.exists() and time.monotonic() < end:
        time.sleep(0.01)
    tx = _spawn(env, 'udp_tx', int(port_file.read_text()), count)
    _collect(tx, timeout)
    udp = _collect(rx, timeout)
    port_file.unlink(missing_ok=True)
    hop = _ms(np.subtract(udp['received'], udp['sent']))
    print(f'  2 loopback UDP, sent -> received         {percentiles(hop, 3)}')
    head['udp: sent -> received, p99'] = float(np.percentile(hop, 99))

    sub = _spawn(env, 'dds_sub', count, '/floor/a', '', 0)
    pub = _spawn(env, 'dds_pub', count, '/floor/a', 1)
    datagrams = _udp_out_datagrams()
    sent = _collect(pub, timeout)
    datagrams = _udp_out_datagrams() - datagrams
    got = _collect(sub, timeout)
    call = _ms(np.subtract(sent['returned'], sent['called']))
    hop = _ms(np.subtract(got['taken'], got['stamp']))
    print(f'  3 DDS hop, publish call -> taken         {percentiles(hop, 3)}')
    print(f'    the publish call itself                {percentiles(call, 3)}')
    print(f'    which transport: {got["shm_ports"][0]} shared-memory ports mapped by the '
          f'subscriber, {datagrams / count:.2f} UDP datagrams sent on the machine per message')
    head['dds: publish -> taken, p99'] = float(np.percentile(hop, 99))

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(('127.0.0.1', 0))
    sub = _spawn(env, 'dds_sub', count, '/floor/b', '', sock.getsockname()[1])
    pub = _spawn(env, 'dds_pub', count, '/floor/b', 1)
    _collect(pub, timeout)
    got = _collect(sub, timeout)
    sock.close()
    out = _ms(np.subtract(got['sent'], got['stamp']))
    print(f'  4 DDS hop + UDP out, publish -> datagram {percentiles(out, 3)}')
    head['dds+udp: publish -> datagram leaves, p99'] = float(np.percentile(out, 99))

    end_node = _spawn(env, 'dds_sub', count, '/floor/d', '', 0)
    relay = _spawn(env, 'dds_sub', count, '/floor/c', '/floor/d', 0)
    pub = _spawn(env, 'dds_pub', count, '/floor/c', 1)
    _collect(pub, timeout)
    _collect(relay, timeout)
    got = _collect(end_node, timeout)
    lat = _ms(np.subtract(got['taken'], got['stamp']))
    period = np.abs(np.diff(_ms(got['taken'])) - PERIOD_NS * 1e-6)
    print(f'  5 two DDS hops, stamp -> taken at end    {percentiles(lat, 3)}')
    print(f'    period error of the takes at the end   {percentiles(period, 3)}')
    head['chain: stamp -> taken, p99'] = float(np.percentile(lat, 99))
    head['chain: period error, p99'] = float(np.percentile(period, 99))
    return head


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--duration', type=float, default=20.0, help='seconds per layer')
    p.add_argument('--rounds', type=int, default=1)
    p.add_argument('--role', choices=sorted(ROLES), help=argparse.SUPPRESS)
    args, rest = p.parse_known_args()
    if args.role:
        probe_as_under_realtime(True, PRIORITY)
        ROLES[args.role](*[int(a) if a.lstrip('-').isdigit() else a for a in rest])
        return
    count = int(args.duration * 1e9 / PERIOD_NS)
    probe_as_under_realtime(True, PRIORITY)  # the children inherit it
    print(f'bare floor at 100 Hz, {count} samples a layer, {os.cpu_count()} cores, '
          f'children under {scheduling()}')
    rounds = []
    for k in range(max(1, args.rounds)):
        print(f'\nround {k + 1} of {args.rounds}')
        rounds.append(measure(count, 215 + (os.getpid() + k) % 18))
    if len(rounds) > 1:
        print(f'\nover {len(rounds)} rounds (median, min-max):')
        for key in rounds[0]:
            v = np.array([r[key] for r in rounds])
            print(f'  {key:<44} {np.median(v):6.2f}  ({v.min():.2f}-{v.max():.2f}) ms')


if __name__ == '__main__':
    main()
