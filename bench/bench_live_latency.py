"""Benchmark: latency and jitter of the live graph, and CPU per node, all nodes running.

Starts ``fts-bringup --profile sim`` (plant, estimator, controller, recorder) on a domain of its
own and listens with a probe node:

- latency from a mocap frame's stamp to the /fts/cmd computed from it, as a subscriber of
  /fts/cmd sees it (p50 / p99 / max);
- controller period error: interval between consecutive commands minus the control period
  (p50 / p99 / max of its absolute value);
- where the time goes: stamp -> /fts/state/odom at a subscriber, and the controller's compute
  time (from its /diagnostics);
- CPU per node over the run (user + system time from /proc).

    python bench/bench_live_latency.py [--duration S] [--scenario NAME]
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import MultiDOFJointState

from fts_aerial.nodes.common import topic_qos
from msg_adapters.ros import time_to_ns

ROOT = Path(__file__).resolve().parents[1]


def _cpu_seconds(pid: int) -> float:
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return float('nan')
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _pct(values: list[float]) -> str:
    a = np.asarray(values)
    return (f'p50 {np.percentile(a, 50):6.2f}  p99 {np.percentile(a, 99):6.2f}  '
            f'max {a.max():6.2f} ms  (n={a.size})')


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--duration', type=float, default=20.0)
    p.add_argument('--scenario', default='flight_blade_damage')
    p.add_argument('--no-record', action='store_true', help='without the recorder')
    args = p.parse_args()
    domain = 223 + os.getpid() % 8  # 215-232: safe on Linux
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_DOMAIN_ID=str(domain))
    run_dir = Path(tempfile.mkdtemp(prefix='fts_bench_'))
    cmd = [sys.executable, '-m', 'fts_aerial.bringup', '--scenario', args.scenario,
           '--duration', '0', '--quiet', '--domain-id', str(domain)]
    if not args.no_record:
        cmd += ['--record', str(run_dir)]
    out_path = run_dir / 'bringup.out'
    out = open(out_path, 'wb')
    bringup = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 60
    while 'controller  up' not in out_path.read_text():
        if time.monotonic() > deadline or bringup.poll() is not None:
            sys.exit('bringup did not come up:\n' + out_path.read_text())
        time.sleep(0.1)
    pids = {m.group(1): int(m.group(2)) for m in
            re.finditer(r'(\w+)\s+up \(pid (\d+)\)', out_path.read_text())}

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('bench_probe', context=ctx)
    cmd_rx: list[tuple[int, int]] = []
    state_rx: list[tuple[int, int]] = []
    compute_ms: list[float] = []

    def on_cmd(msg: MultiDOFJointState) -> None:
        cmd_rx.append((time.time_ns(), time_to_ns(msg.header.stamp)))

    def on_state(msg: Odometry) -> None:
        state_rx.append((time.time_ns(), time_to_ns(msg.header.stamp)))

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == '/fts/controller':
                for kv in st.values:
                    if kv.key == 'compute_ms':
                        try:
                            compute_ms.append(float(kv.value))
                        except ValueError:
                            pass

    node.create_subscription(MultiDOFJointState, '/fts/cmd', on_cmd, topic_qos('/fts/cmd'))
    node.create_subscription(Odometry, '/fts/state/odom', on_state,
                             topic_qos('/fts/state/odom'))
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag,
                             topic_qos('/diagnostics'))
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    time.sleep(2.0)  # past start-up
    cmd_rx.clear()
    state_rx.clear()
    cpu0 = {n: _cpu_seconds(pid) for n, pid in pids.items()}
    t0 = time.monotonic()
    time.sleep(args.duration)
    wall = time.monotonic() - t0
    cpu1 = {n: _cpu_seconds(pid) for n, pid in pids.items()}
    cmds, states = list(cmd_rx), list(state_rx)
    executor.shutdown(timeout_sec=1.0)
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    bringup.send_signal(signal.SIGINT)
    bringup.wait(timeout=60)
    out.close()

    lat = [(rx - stamp) * 1e-6 for rx, stamp in cmds]
    est_lat = [(rx - stamp) * 1e-6 for rx, stamp in states]
    stamps = np.array([s for _, s in cmds], dtype=np.int64)
    period_err = np.abs(np.diff(stamps) * 1e-6 - 10.0)
    rx_err = np.abs(np.diff([rx for rx, _ in cmds]) * 1e-6 - 10.0)
    print(f'live graph, {args.scenario}, {wall:.0f} s measured, recorder '
          f'{"off" if args.no_record else "on"}, on {os.cpu_count()} cores')
    print(f'  mocap stamp -> /fts/cmd at a subscriber   {_pct(lat)}')
    print(f'  mocap stamp -> /fts/state/odom            {_pct(est_lat)}')
    if compute_ms:
        print(f'  controller compute (from diagnostics)     {_pct(compute_ms)}')
    print(f'  command period error (stamps)             {_pct(list(period_err))}')
    print(f'  command period error (arrival times)      {_pct(list(rx_err))}')
    print(f'  commands per second                       {len(cmds) / wall:6.1f}')
    for name in pids:
        print(f'  CPU {name:<11} {100 * (cpu1[name] - cpu0[name]) / wall:5.1f} % of one core')


if __name__ == '__main__':
    main()
