"""Benchmark: latency and jitter of the live graph, and CPU per node, all nodes running.

Starts ``fts-bringup --profile sim`` (plant, estimator, controller, recorder) on a domain of its
own, once with ``--no-realtime`` and once as by default (``--realtime``: SCHED_FIFO for the
control path, see fts_aerial/realtime.py), in one run so that the two can be
compared on this shared machine; with ``--executors lean,single`` each of those once per
executor of the graph's nodes (``FTS_EXECUTOR``, fts_aerial/nodes/executor.py), interleaved
the same way. A probe node subscribes as the plant does and measures:

- latency from a mocap frame's stamp to the /fts/cmd computed from it, as a subscriber of
  /fts/cmd receives it (p50 / p99 / max);
- every stage of the path, exact, from the nodes' stage traces (``FTS_TRACE_DIR``, see
  fts_aerial/nodes/trace.py): frame released by the plant, IMU / payload / quad pose taken by
  the estimator, state published, swing and odometry taken by the controller, /fts/cmd
  published, taken by the plant, taken by the probe; and the controller's compute time (from its
  /diagnostics, medians of the 1 s windows). The probe subscribes to nothing but /fts/cmd and
  /diagnostics: each extra subscriber of a control-path topic would slow its publisher;
- controller period error: interval between consecutive commands minus the interval between
  their stamps (the control period), by their stamps, at their publication (from the
  controller's trace) and at their arrival at the subscriber (p50 / p99 / max of the
  magnitude);
- CPU per node over the run (user + system time from /proc).

    python bench/bench_live_latency.py [--duration S] [--scenario NAME]
                                       [--only realtime|no-realtime] [--rounds N]
                                       [--executors lean,single] [--domain-id N]

The probe runs under rclpy with fts_aerial's executor (``make_executor`` of this process's
environment, the same in every configuration), in its own thread-free loop, at the
controller's priority in the real-time run (as the plant or the MAVLink bridge would).
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Sequence

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.context import Context  # noqa: E402
from sensor_msgs.msg import MultiDOFJointState  # noqa: E402

from fts_aerial.nodes.qos import topic_qos  # noqa: E402
from fts_aerial.nodes.executor import make_executor  # noqa: E402
from fts_aerial.nodes.trace import load_trace  # noqa: E402
from msg_adapters.ros import time_to_ns  # noqa: E402

from benchlib import (Config, add_executor_choice, add_realtime_choice,  # noqa: E402
                      percentiles, probe_as_under_realtime, run_configs)


def _cpu_seconds(pid: int) -> float:
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return float('nan')
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _windows(d: dict[str, list[float]], prefix: str) -> str:
    p50, p99, mx = (d.get(f'{prefix}_{k}', []) for k in ('p50', 'p99', 'max'))
    if not p50:
        return 'no samples'
    return (f'p50 {np.median(p50):6.2f}  p99 {np.median(p99):6.2f}  max {max(mx):6.2f} ms  '
            f'(medians of {len(p50)} 1 s windows)')


def _p(values: Sequence[float] | np.ndarray, q: float) -> float:
    return float(np.percentile(values, q)) if len(values) else float('nan')


def measure(args: argparse.Namespace, config: Config) -> dict[str, float]:
    """One bringup, measured for ``args.duration`` seconds; prints the figures.

    Returns the headline figures (ms unless the key names its unit) for a summary over rounds.
    """
    realtime = config.realtime
    domain = args.domain_id if args.domain_id is not None else \
        215 + (os.getpid() + int(realtime)) % 18  # 215-232: safe on Linux
    run_dir = Path(tempfile.mkdtemp(prefix='fts_bench_'))
    env = config.env(dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                          ROS_DOMAIN_ID=str(domain), FTS_TRACE_DIR=str(run_dir / 'trace')))
    cmd = [sys.executable, '-m', 'fts_aerial.bringup', '--scenario', args.scenario,
           '--duration', '0', '--quiet', '--domain-id', str(domain)]
    cmd.append('--realtime' if realtime else '--no-realtime')
    if not args.no_record:
        cmd += ['--record', str(run_dir)]
    if args.params:
        cmd += ['--params', *[str(Path(f).resolve()) for f in args.params]]
    out_path = run_dir / 'bringup.out'
    out = open(out_path, 'wb')
    bringup = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 60
    while 'goal' not in out_path.read_text():
        if time.monotonic() > deadline or bringup.poll() is not None:
            sys.exit('bringup did not come up:\n' + out_path.read_text())
        time.sleep(0.1)
    text = out_path.read_text()
    pids = {m.group(1): int(m.group(2)) for m in re.finditer(r'(\w+)\s+up \(pid (\d+)\)', text)}
    rt_line = next((line.strip() for line in text.splitlines() if 'real-time' in line), '')

    undo = probe_as_under_realtime(realtime, priority=50)  # as the plant or bridge would
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('bench_probe', context=ctx)
    cmd_rx: list[tuple[int, int]] = []
    diag: dict[str, list[float]] = {}
    sched: dict[str, str] = {}

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            values = {kv.key: kv.value for kv in st.values}
            sched[st.name.rsplit('/', 1)[-1]] = values.get('scheduling', '?')
            if st.name not in ('/fts/controller', '/fts/estimator', '/fts/plant'):
                continue
            for key, value in values.items():
                if key.startswith(('latency_ms_', 'compute_ms_', 'period_error_ms_',
                                   'frame_release_late_ms_')):
                    key = st.name.rsplit('/', 1)[-1] + '.' + key
                    try:
                        v = float(value)
                    except ValueError:
                        continue
                    if np.isfinite(v):
                        diag.setdefault(key, []).append(v)

    def stamp_rx(store: list[tuple[int, int]]):
        return lambda msg: store.append((time.time_ns(), time_to_ns(msg.header.stamp)))

    node.create_subscription(MultiDOFJointState, '/fts/cmd', stamp_rx(cmd_rx),
                             topic_qos('/fts/cmd'))
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag,
                             topic_qos('/diagnostics'))
    executor = make_executor(context=ctx)
    executor.add_node(node)

    def spin_for(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(max(0.0, end - time.monotonic()))

    # until the probe is matched and commands flow (Fast DDS discovery takes a second or two),
    # then a little more, past take-off
    deadline = time.monotonic() + 30
    while not cmd_rx and time.monotonic() < deadline:
        spin_for(0.1)
    spin_for(1.0)
    for store in (cmd_rx,):
        store.clear()
    diag.clear()
    cpu0 = {n: _cpu_seconds(pid) for n, pid in pids.items()}
    t0 = time.monotonic()
    wall0 = time.time_ns()
    spin_for(args.duration)
    wall1 = time.time_ns()
    wall = time.monotonic() - t0
    cpu1 = {n: _cpu_seconds(pid) for n, pid in pids.items()}
    executor.shutdown(timeout_sec=1.0)
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    undo()
    bringup.send_signal(signal.SIGINT)
    bringup.wait(timeout=60)
    out.close()

    def lat(store: list[tuple[int, int]]) -> np.ndarray:
        return np.array([(rx - stamp) * 1e-6 for rx, stamp in store])

    # the stages of every measured frame, from the nodes' traces
    window = {stamp for _, stamp in cmd_rx}
    marks: dict[str, dict[int, int]] = {}
    published = 0
    for f in sorted((run_dir / 'trace').glob('*.npz')):
        for stage, values in load_trace(f).items():
            marks[f'{f.stem}.{stage}'] = {k: v for k, v in values.items() if k in window}
            if f'{f.stem}.{stage}' == 'controller.cmd_published':
                published = sum(wall0 <= v < wall1 for v in values.values())
    marks['probe.cmd_rx'] = {stamp: rx for rx, stamp in cmd_rx}
    chain = ['plant.frame_released', 'estimator.imu_rx', 'estimator.payload_rx',
             'estimator.quad_rx', 'estimator.state_published', 'controller.swing_rx',
             'controller.odom_rx', 'controller.cmd_published', 'plant.cmd_rx', 'probe.cmd_rx']

    stamps = np.array([s for _, s in cmd_rx], dtype=np.int64)
    arrivals = np.array([rx for rx, _ in cmd_rx], dtype=np.int64)
    print(f'\n{config.label}: live graph, {args.scenario}, '
          f'{wall:.0f} s measured, recorder {"off" if args.no_record else "on"}, '
          f'on {os.cpu_count()} cores')
    if rt_line:
        print(f'  {rt_line}')
    for line in out_path.read_text().splitlines():
        if 'differs from what LeanExecutor was written against' in line:
            print(f'  {line.strip()}')  # a node fell back to rclpy's executor
    print('  scheduling: ' + ', '.join(f'{k} {v}' for k, v in sorted(sched.items())))
    print(f'  mocap stamp -> /fts/cmd at a subscriber    {percentiles(lat(cmd_rx))}')
    print('  stage by stage, stamp -> (exact, from the nodes\' traces):')
    for stage in chain:
        got = marks.get(stage, {})
        print(f'    {stage:<27} {percentiles([(t - k) * 1e-6 for k, t in got.items()])}')
    print(f'    controller compute per state  {_windows(diag, "controller.compute_ms")}')
    print(f'  command period error, stamps               '
          f'{percentiles(np.abs(np.diff(stamps) * 1e-6 - 10.0))}')
    arrival_err = np.abs(np.diff(arrivals) * 1e-6 - 10.0)
    print(f'  command period error, arrival              {percentiles(arrival_err)}')
    pub = marks.get('controller.cmd_published', {})
    keys = sorted(pub)
    pub_err = [abs((pub[b] - pub[a]) - (b - a)) * 1e-6 for a, b in zip(keys, keys[1:])
               if b - a < 15_000_000]  # consecutive frames
    print(f'  command period error, publication          {percentiles(pub_err)}')
    print(f'  commands per second                        {published / wall:6.1f} published, '
          f'{len(cmd_rx) / wall:6.1f} received')
    for name in pids:
        print(f'  CPU {name:<11} {100 * (cpu1[name] - cpu0[name]) / wall:5.1f} % of one core')
    sent = [(t - k) * 1e-6 for k, t in pub.items()]
    return {'stamp -> /fts/cmd at a subscriber, p50': _p(lat(cmd_rx), 50),
            'stamp -> /fts/cmd at a subscriber, p99': _p(lat(cmd_rx), 99),
            'stamp -> /fts/cmd leaving the controller, p50': _p(sent, 50),
            'stamp -> /fts/cmd leaving the controller, p99': _p(sent, 99),
            'command period error at publication, p50': _p(pub_err, 50),
            'command period error at publication, p99': _p(pub_err, 99),
            'command period error at arrival, p50': _p(arrival_err, 50),
            'command period error at arrival, p99': _p(arrival_err, 99),
            **{f'CPU {name} [% of one core]': 100 * (cpu1[name] - cpu0[name]) / wall
               for name in pids}}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--duration', type=float, default=20.0)
    p.add_argument('--scenario', default='flight_blade_damage')
    p.add_argument('--no-record', action='store_true', help='without the recorder')
    p.add_argument('--params', nargs='+', metavar='FILE',
                   help='parameter files passed on to fts-bringup (e.g. to compare settings)')
    p.add_argument('--domain-id', type=int, metavar='N',
                   help='ROS_DOMAIN_ID of every run (default: one of 215-232 from the pid)')
    add_realtime_choice(p)
    add_executor_choice(p)
    run_configs(p.parse_args(), measure)


if __name__ == '__main__':
    main()
