"""Benchmark: latency from /fts/cmd to the SET_ATTITUDE_TARGET datagram, and sustained rate.

Starts the ``mavlink_bridge`` node pointed at a UDP socket on 127.0.0.1, publishes /fts/cmd at
the given rate from a probe node, and timestamps (wall clock) each publish and each datagram
that arrives; the setpoint carries the command's stamp in ``time_boot_ms`` order, so datagram k
answers command k.

    python bench/bench_mavlink.py [--rate HZ] [--duration S]
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.context import Context
from sensor_msgs.msg import MultiDOFJointState

from fts_aerial.core.controllers import ControlOutput
from fts_aerial.nodes.common import topic_qos
from msg_adapters import ros

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--rate', type=float, default=100.0)
    p.add_argument('--duration', type=float, default=10.0)
    args = p.parse_args()
    domain = 215 + os.getpid() % 8  # 215-232: safe on Linux
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(('127.0.0.1', 0))
    port = sock.getsockname()[1]
    sock.settimeout(0.1)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(domain))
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
    t0 = time.monotonic()
    k = 0
    while time.monotonic() - t0 < args.duration:
        due = t0 + k / args.rate
        while time.monotonic() < due:
            time.sleep(0.0001)
        msg = ros.cmd_msg(time.time_ns(), out)
        sent.append(time.time_ns())
        pub.publish(msg)
        k += 1
    time.sleep(0.3)
    stop.set()
    thread.join()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    bridge.send_signal(signal.SIGINT)
    bridge.wait(timeout=20)
    setpoints = [t for t, mid in arrivals if mid == 82]
    # pair each command with the first setpoint that arrived after it
    lat = []
    j = 0
    for t_pub in sent:
        while j < len(setpoints) and setpoints[j] < t_pub:
            j += 1
        if j < len(setpoints):
            lat.append((setpoints[j] - t_pub) * 1e-6)
            j += 1
    a = np.array(lat)
    print(f'mavlink bridge, {args.rate:.0f} Hz for {args.duration:.0f} s on loopback UDP')
    print(f'  /fts/cmd publish -> datagram received   p50 {np.percentile(a, 50):.3f}  '
          f'p99 {np.percentile(a, 99):.3f}  max {a.max():.3f} ms  (n={a.size})')
    print(f'  sustained rate {len(setpoints) / args.duration:.1f} setpoints/s '
          f'({len(setpoints)} of {len(sent)} commands)')


if __name__ == '__main__':
    main()
