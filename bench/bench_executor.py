"""Benchmark: one DDS hop under rclpy's SingleThreadedExecutor and under LeanExecutor.

Two processes play ping-pong over real DDS (a PoseStamped out, the same back), with a node as
loaded with publishers and timers as the live graph's nodes are, once with each executor, in one
run, so that the ratio does not depend on this shared machine's speed of the moment:

    python bench/bench_executor.py [--count N]

Prints the round-trip time (two hops, two callbacks) p50 / p99 / max for each executor and the
ratio of their medians. The executors are chosen as the nodes choose theirs
(``make_executor``, ``FTS_EXECUTOR``=single or lean); should lean's check of rclpy's internals
fail, the run says so, since both would then be rclpy's executor.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _node(role: str, executor: str, count: int) -> None:
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from std_msgs.msg import Float64MultiArray

    from fts_aerial.nodes.executor import make_executor
    from fts_aerial.topics import QosSpec
    from fts_aerial.nodes.qos import qos_profile

    os.environ['FTS_EXECUTOR'] = executor
    rclpy.init()
    node = rclpy.create_node(f'bench_{role}')
    qos = qos_profile(QosSpec('reliable', 'volatile', 10))
    # a node like the plant: many publishers (each with its QoS-event waitables) and timers
    for i in range(8):
        node.create_publisher(Float64MultiArray, f'/bench/extra_{i}', qos)
    node.create_timer(1.0, lambda: None)
    rtt: list[float] = []
    out = node.create_publisher(PoseStamped, f'/bench/{role}_out', qos)
    peer = 'pong' if role == 'ping' else 'ping'
    sent = {}

    def on_msg(msg: PoseStamped) -> None:
        if role == 'pong':
            out.publish(msg)
            return
        t = time.perf_counter_ns()
        rtt.append((t - sent.pop(msg.header.frame_id, t)) * 1e-6)

    node.create_subscription(PoseStamped, f'/bench/{peer}_out', on_msg, qos)
    ex = make_executor()
    ex.add_node(node)
    if role == 'pong':
        try:
            ex.spin()
        except Exception:  # shutdown by signal
            pass
        return
    deadline = time.monotonic() + 20
    while out.get_subscription_count() == 0 or node.count_publishers(
            f'/bench/{peer}_out') == 0:
        ex.spin_once(0.05)
        if time.monotonic() > deadline:
            sys.exit('pong did not match')
    time.sleep(0.5)
    for i in range(count):
        msg = PoseStamped()
        msg.header.frame_id = str(i)
        t_sent = sent[msg.header.frame_id] = time.perf_counter_ns()
        out.publish(msg)
        t_end = time.monotonic() + 0.2
        while msg.header.frame_id in sent and time.monotonic() < t_end:
            ex.spin_once(0.2)
        # 100 Hz, as the control loop
        time.sleep(max(0.0, 0.01 - (time.perf_counter_ns() - t_sent) * 1e-9))
    a = np.asarray(rtt[10:])
    print(f'{executor} {np.percentile(a, 50):.3f} {np.percentile(a, 99):.3f} {a.max():.3f} '
          f'{a.size} {type(ex).__name__}', flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--count', type=int, default=500)
    p.add_argument('--role', choices=['ping', 'pong'], help=argparse.SUPPRESS)
    p.add_argument('--executor', help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.role:
        _node(args.role, args.executor, args.count)
        return
    results = {}
    for i, executor in enumerate(['single', 'lean', 'single', 'lean']):
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                   ROS_DOMAIN_ID=str(215 + (os.getpid() + i) % 8))
        base = [sys.executable, __file__, '--executor', executor, '--count', str(args.count)]
        pong = subprocess.Popen(base + ['--role', 'pong'], env=env, cwd=ROOT)
        try:
            line = subprocess.run(base + ['--role', 'ping'], env=env, cwd=ROOT, check=True,
                                  capture_output=True, text=True, timeout=120).stdout.split()
        finally:
            pong.terminate()
            pong.wait(timeout=10)
        results.setdefault(executor, []).append([float(v) for v in line[1:4]])
        if executor == 'lean' and line[5] != 'LeanExecutor':
            print(f'lean: the check of rclpy\'s internals failed, {line[5]} ran instead')
    print(f'DDS ping-pong round trip (2 hops, 2 callbacks), {args.count} per run, '
          f'2 runs each, on {os.cpu_count()} cores')
    for executor, runs in results.items():
        r = np.array(runs)
        print(f'  {executor:<7} p50 {r[:, 0].mean():6.3f}  p99 {r[:, 1].mean():6.3f}  '
              f'max {r[:, 2].max():6.3f} ms')
    ratio = np.mean([r[0] for r in results['single']]) / np.mean([r[0] for r in results['lean']])
    print(f'  median round trip single / lean: {ratio:.2f}x')


if __name__ == '__main__':
    main()
