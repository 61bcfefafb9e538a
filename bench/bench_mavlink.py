"""Benchmark: latency from /fts/cmd to the SET_ATTITUDE_TARGET datagram, and sustained rate.

Starts the ``mavlink_bridge`` node pointed at a UDP socket on 127.0.0.1, publishes /fts/cmd at
the given rate from a probe node, as the controller publishes it (its CDR payload built first,
msg_adapters.cdr), and measures from the moment the payload is handed to ``publish``:

- /fts/cmd published -> SET_ATTITUDE_TARGET handed to the socket by the bridge, from the
  bridge's stage trace (``FTS_TRACE_DIR``, fts_aerial/nodes/trace.py): the datagram leaving the
  bridge, exact per command;
- the same to the datagram's arrival at the listening socket (one loopback hop more);
- the probe's publish call itself, and from its return to the datagram leaving the bridge (the
  live graph's traces mark a command published when that call returns);
- the sustained rate.

Once as under ``fts-bringup --no-realtime``, once as under its default ``--realtime``
(SCHED_FIFO; the probe then runs at the controller's priority, 50), in one run:

    python bench/bench_mavlink.py [--rate HZ] [--duration S] [--only realtime|no-realtime]
                                [--rounds N]
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.context import Context
from sensor_msgs.msg import MultiDOFJointState

from fts_aerial.core.controllers import ControlOutput
from fts_aerial.nodes.qos import topic_qos
from fts_aerial.nodes.trace import load_trace
from fts_aerial.realtime import ENV_PRIORITY
from msg_adapters import cdr

from benchlib import add_realtime_choice, percentiles, probe_as_under_realtime, run_both

ROOT = Path(__file__).resolve().parents[1]


def measure(args: argparse.Namespace, realtime: bool) -> dict[str, float]:
    """One bridge, measured; prints the figures and returns the headline ones [ms]."""
    domain = 215 + (os.getpid() + int(realtime)) % 18  # 215-232: safe on Linux
    trace_dir = Path(tempfile.mkdtemp(prefix='fts_bench_mavlink_'))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(('127.0.0.1', 0))
    port = sock.getsockname()[1]
    sock.settimeout(0.1)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(domain),
               FTS_TRACE_DIR=str(trace_dir))
    if realtime:
        env[ENV_PRIORITY] = '50'
    undo = probe_as_under_realtime(realtime, priority=50)  # SCHED_FIFO as the controller
    bridge = subprocess.Popen(
        [sys.executable, '-m', 'fts_aerial.nodes.mavlink_bridge', '--ros-args', '--params-file',
         str(ROOT / 'params' / 'vehicle_f450.yaml'), '-p', f'url:=udpout:127.0.0.1:{port}'],
        cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    arrivals: list[tuple[int, int]] = []  # (wall ns, message id 82 = SET_ATTITUDE_TARGET)
    stop = threading.Event()

    def listen() -> None:
        while not stop.is_set():
            try:
                data, _ = sock.recvfrom(4096)
            except socket.timeout:
                continue
            t = time.time_ns()
            # MAVLink 2: magic 0xFD, message id in bytes 7..9 (little endian)
            if len(data) > 10 and data[0] == 0xFD:
                arrivals.append((t, data[7] | data[8] << 8 | data[9] << 16))
    thread = threading.Thread(target=listen, daemon=True)
    thread.start()
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('bench_mavlink', context=ctx)
    pub = node.create_publisher(MultiDOFJointState, '/fts/cmd', topic_qos('/fts/cmd'))
    deadline = time.monotonic() + 20
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    out = ControlOutput(16.0, np.zeros(3), np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3),
                        np.zeros(3), np.zeros(3))
    sent: list[int] = []
    handed: dict[int, int] = {}  # stamp -> wall clock when its payload went to publish [ns]
    returned: dict[int, int] = {}  # stamp -> wall clock when publish returned [ns]
    t0 = time.monotonic()
    k = 0
    while time.monotonic() - t0 < args.duration:
        due = t0 + k / args.rate
        while time.monotonic() < due:
            time.sleep(0.0001)
        stamp = time.time_ns()
        payload = cdr.cmd_cdr(stamp, out)
        handed[stamp] = time.time_ns()
        pub.publish(payload)
        returned[stamp] = time.time_ns()
        sent.append(stamp)
        k += 1
    time.sleep(0.3)
    stop.set()
    thread.join()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    bridge.send_signal(signal.SIGINT)
    bridge.wait(timeout=20)
    undo()
    setpoints = [t for t, mid in arrivals if mid == 82]
    # pair each command with the first setpoint that arrived after it
    rx_lat = []
    j = 0
    for t_pub in (handed[k] for k in sent):
        while j < len(setpoints) and setpoints[j] < t_pub:
            j += 1
        if j < len(setpoints):
            rx_lat.append((setpoints[j] - t_pub) * 1e-6)
            j += 1
    trace = load_trace(trace_dir / 'mavlink_bridge.npz')
    out_lat = [(t - handed[k]) * 1e-6 for k, t in trace.get('setpoint_sent', {}).items()
               if k in handed]
    in_lat = [(t - handed[k]) * 1e-6 for k, t in trace.get('cmd_rx', {}).items() if k in handed]
    after_lat = [(t - returned[k]) * 1e-6 for k, t in trace.get('setpoint_sent', {}).items()
                 if k in returned]
    pub_cost = [(returned[k] - handed[k]) * 1e-6 for k in sent]
    print(f'\n{"--realtime (default)" if realtime else "--no-realtime"}: mavlink bridge, '
          f'{args.rate:.0f} Hz for {args.duration:.0f} s on loopback UDP')
    print(f'  /fts/cmd published -> taken by the bridge      {percentiles(in_lat, 3)}')
    print(f'  /fts/cmd published -> datagram leaves bridge   {percentiles(out_lat, 3)}')
    print(f'  /fts/cmd published -> datagram received        {percentiles(rx_lat, 3)}')
    print(f'  the probe\'s publish call                      {percentiles(pub_cost, 3)}')
    print(f'  publish returned -> datagram leaves bridge     {percentiles(after_lat, 3)}')
    print(f'  sustained rate {len(setpoints) / args.duration:.1f} setpoints/s '
          f'({len(setpoints)} of {len(sent)} commands)')
    nan = float('nan')
    return {'/fts/cmd -> datagram leaves bridge, p50':
            float(np.percentile(out_lat, 50)) if out_lat else nan,
            '/fts/cmd -> datagram leaves bridge, p99':
            float(np.percentile(out_lat, 99)) if out_lat else nan}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--rate', type=float, default=100.0)
    p.add_argument('--duration', type=float, default=10.0)
    add_realtime_choice(p)
    run_both(p.parse_args(), measure)


if __name__ == '__main__':
    main()
