"""Benchmark: the live graph in lockstep against real time, and the same lockstep flight twice.

Prints, all in this one run (ratios hold however fast the shared machine is today):

1. the real-time factor of ``make demo``'s live flight (``fts-bringup --scenario
   hover_blade_damage``, 30 s of flight) with ``--clock sim`` (as fast as the graph answers),
   ``--clock sim --pace 1`` and ``--clock wall``, interleaved ``--rounds`` times: simulated
   seconds of flight over the wall seconds from take-off to the flight's end (the plant's
   log line), and bringup's whole wall time;
2. two ``--clock sim`` flights of ``--twice`` (default ``flight_blade_damage`` in the lab world,
   ``params/world_lab_f450.yaml``: noise, turbulence, motors) compared topic by topic: how many
   messages of the control topics (/fts/cmd, /fts/state/odom, /fts/state/swing,
   /fts/disturbance/*, /mocap/*) have the same payload, byte for byte, sample for sample.

    python bench/bench_lockstep.py [--rounds N] [--duration S] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONTROL_TOPICS = ('/fts/cmd', '/fts/state/odom', '/fts/state/swing', '/fts/disturbance/force',
                  '/fts/disturbance/torque', '/mocap/quad/pose', '/mocap/payload/pose')
_RTF = re.compile(r'flight over at ([\d.]+) s: .* in ([\d.]+) s \(real-time factor ([\d.]+)\)')


def _fly(folder: Path, domain: int, args: list[str], duration_s: float
         ) -> tuple[float, float, float]:
    """One bringup run: (simulated s, wall s from take-off to the end, bringup's wall s).

    In real time the flight is the ``duration_s`` bringup flies from take-off on.
    """
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, '-m', 'fts_aerial.bringup', '--record', str(folder),
                           '--domain-id', str(domain), '--quiet', *args], cwd=ROOT, env=env,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    total = time.monotonic() - t0
    if proc.returncode != 0:
        raise SystemExit(f'bringup {" ".join(args)} failed ({proc.returncode}):\n{proc.stdout}')
    plant = (folder / 'logs' / 'plant.log').read_text()
    m = _RTF.search(plant)
    if m is not None:
        return float(m.group(1)), float(m.group(2)), total
    return duration_s, duration_s, total


def _payloads(bag: Path) -> dict[str, list[bytes]]:
    from fts_aerial.bag.reader import BagReader
    out: dict[str, list[bytes]] = {t: [] for t in CONTROL_TOPICS}
    with BagReader(bag) as reader:
        for m in reader.messages(list(CONTROL_TOPICS), decode=False):
            out[m.topic].append(bytes(m.data))
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print its figures."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--rounds', type=int, default=2)
    p.add_argument('--duration', type=float, default=30.0)
    p.add_argument('--twice', default='flight_blade_damage')
    p.add_argument('--keep', type=Path)
    args = p.parse_args(argv)
    work = args.keep or Path(tempfile.mkdtemp(prefix='bench_lockstep_'))
    domain = 40 + os.getpid() % 40
    ways = {'sim': ['--clock', 'sim'], 'sim, pace 1': ['--clock', 'sim', '--pace', '1'],
            'wall': ['--clock', 'wall']}
    figures: dict[str, list[tuple[float, float, float]]] = {k: [] for k in ways}
    print(f'make demo\'s live flight (hover_blade_damage, {args.duration:g} s), '
          f'{args.rounds} rounds interleaved', flush=True)
    for r in range(args.rounds):
        for name, extra in ways.items():
            folder = work / f'demo_{name.replace(", ", "_").replace(" ", "")}_{r}'
            got = _fly(folder, domain, ['--scenario', 'hover_blade_damage', '--duration',
                                        str(args.duration), *extra], args.duration)
            figures[name].append(got)
            print(f'  round {r + 1} {name:<12} {got[0]:6.2f} s flown in {got[1]:6.2f} s '
                  f'(real-time factor {got[0] / got[1]:5.2f}); bringup {got[2]:6.1f} s',
                  flush=True)
    print('median real-time factor (simulated s / wall s of the flight), bringup wall time:')
    base = statistics.median(f[0] / f[1] for f in figures['wall'])
    for name, runs in figures.items():
        rtf = statistics.median(f[0] / f[1] for f in runs)
        print(f'  {name:<12} {rtf:5.2f} x real time ({rtf / base:4.2f} x the wall clock\'s), '
              f'bringup {statistics.median(f[2] for f in runs):6.1f} s')
    lab = str(ROOT / 'params' / 'world_lab_f450.yaml')
    bags = []
    for k in range(2):
        folder = work / f'twice_{k}'
        _fly(folder, domain, ['--scenario', args.twice, '--duration', '10', '--params', lab],
             10.0)
        bags.append(_payloads(folder / 'run.mcap'))
    print(f'the same lockstep flight twice ({args.twice}, the lab world, 10 s):')
    for topic in CONTROL_TOPICS:
        a, b = bags[0][topic], bags[1][topic]
        same = sum(x == y for x, y in zip(a, b))
        print(f'  {topic:<24} {len(a):5d} / {len(b):5d} messages, {same:5d} identical '
              f'byte for byte')
    if args.keep is None:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
