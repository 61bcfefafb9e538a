"""Benchmark: campaign throughput against one scalar fts-sim run, measured in one run.

Prints, all in this one run so that the ratio holds however fast the shared machine is today:

1. the real-time factor of one scalar fts-sim run: the README's main job
   (``fts-sim hover_blade_damage``, proposed, 30 s), flown by fts-sim's runner in this process
   three times before and three times after the campaigns (median); also that of a run of the
   first campaign (the middle ``proposed`` run of its first case);
2. the compiled kernel on that same run, in this process (no pool, no files);
3. for each campaign (default: both built-in ones), ``fts-campaign`` as a user runs it, with
   all cores (``--workers`` = the core count): runs, scenario-seconds, wall time, throughput
   [scenario-s/s] and its ratio to (1), and the peak resident memory of the campaign's
   processes together (driver and workers, sampled from /proc every 50 ms);
4. the campaign with one worker, for the scaling over cores.

The kernel is compiled (or loaded from numba's cache) before anything is timed.

    python bench/bench_campaign.py [--campaign NAME ...] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _group_rss_mb(pgid: int) -> float:
    """Resident memory of every process in the group [MB]."""
    total = 0
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            if os.getpgid(int(entry)) != pgid:
                continue
            with open(f'/proc/{entry}/status') as f:
                for line in f:
                    if line.startswith('VmRSS:'):
                        total += int(line.split()[1])
                        break
        except (OSError, ProcessLookupError):
            continue
    return total / 1024.0


def _campaign(name: str, out: Path, workers: int, limit: int | None = None
              ) -> tuple[dict, float]:
    """fts-campaign NAME with ``workers``: (summary.json, peak memory of its processes [MB])."""
    shutil.rmtree(out, ignore_errors=True)
    extra = [] if limit is None else ['--limit', str(limit)]
    proc = subprocess.Popen([sys.executable, '-m', 'fts_aerial.campaign.cli', name, '--out',
                             str(out), '--workers', str(workers), '--quiet', *extra], cwd=ROOT,
                            start_new_session=True, stderr=subprocess.PIPE, text=True)
    peak = [0.0]

    def sample() -> None:
        while proc.poll() is None:
            peak[0] = max(peak[0], _group_rss_mb(proc.pid))
            time.sleep(0.05)

    watcher = threading.Thread(target=sample, daemon=True)
    watcher.start()
    _, err = proc.communicate()
    watcher.join()
    if proc.returncode != 0:
        raise SystemExit(f'fts-campaign {name} failed: {err}')
    return json.loads((out / 'summary.json').read_text()), peak[0]


def _scalar_rt(scenario, controller: str) -> float:
    """Simulated seconds flown per wall second by fts-sim's runner."""
    from fts_aerial.sim.runner import run_closed_loop
    log = run_closed_loop(replace(scenario, stop_box_m=scenario.stop_box_m or 50.0), controller)
    return log.stamp_ns[-1] * 1e-9 / log.wall_time_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--campaign', action='append',
                        help='campaign name or file (default: damage_envelope and '
                        'paper_experiment)')
    parser.add_argument('--keep', metavar='DIR', help='keep the campaigns\' outputs in DIR')
    parser.add_argument('--limit', type=int, help='fly only the first N runs of each campaign')
    args = parser.parse_args()
    names = args.campaign or ['damage_envelope', 'paper_experiment']
    cores = os.cpu_count() or 1

    from fts_aerial.campaign.batch import fly_scenario_compiled, warm_up
    from fts_aerial.campaign.spec import load_campaign
    took = warm_up()
    print(f'kernel ready in {took:.1f} s (compile or cache load); {cores} cores')

    base = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix='bench_campaign_'))
    campaigns = {name: load_campaign(name) for name in names}
    first = campaigns[names[0]]
    proposed = [r for r in first.runs if r.controller == 'proposed' and
                r.case == first.runs[0].case]
    run = proposed[len(proposed) // 2]
    scenario = first.scenario(run)
    from fts_aerial.core.scenario import load_scenario
    main_job = load_scenario('hover_blade_damage')
    scalar = [_scalar_rt(main_job, 'proposed') for _ in range(3)]
    run_rt = [_scalar_rt(scenario, run.controller)]
    compiled = []
    for _ in range(5):
        flight = fly_scenario_compiled(scenario, run.controller)
        compiled.append(scenario.duration_s / flight.wall_s)

    results = []
    for name in names:
        summary, peak = _campaign(name, base / name, cores, args.limit)
        one, one_peak = _campaign(name, base / f'{name}_1worker', 1, args.limit)
        results.append((name, summary, peak, one, one_peak))
    scalar += [_scalar_rt(main_job, 'proposed') for _ in range(3)]
    run_rt.append(_scalar_rt(scenario, run.controller))
    rt = statistics.median(scalar)

    print(f'\none scalar fts-sim run (hover_blade_damage, proposed, 30 s): {rt:.1f}x real time '
          f'(median of {len(scalar)}: {min(scalar):.1f} .. {max(scalar):.1f}, before and after '
          'the campaigns)')
    run_scalar = statistics.mean(run_rt)
    print(f'{first.name} {run.run_id}: scalar {run_scalar:.1f}x real time, '
          f'compiled kernel in process {statistics.median(compiled):.0f}x '
          f'({statistics.median(compiled) / run_scalar:.0f}x the scalar run)')
    print(f'\n{"campaign":18s} {"workers":>7s} {"runs":>6s} {"scen-s":>8s} {"wall s":>7s} '
          f'{"scen-s/s":>9s} {"x scalar":>8s} {"peak MB":>8s}')
    for name, summary, peak, one, one_peak in results:
        for s, mem in ((summary, peak), (one, one_peak)):
            tp = s['throughput_scenario_s_per_s']
            print(f'{name:18s} {s["workers"]:7d} {s["runs"]:6d} {s["scenario_seconds"]:8.0f} '
                  f'{s["wall_s"]:7.1f} {tp:9.0f} {tp / rt:8.0f} {mem:8.0f}')
        scaling = summary['throughput_scenario_s_per_s'] / one['throughput_scenario_s_per_s']
        print(f'{"":18s} scaling over {summary["workers"]} workers: {scaling:.2f}x')
        if name == first.name:
            print(f'{"":18s} throughput / one scalar fts-sim run of its own scenario '
                  f'({run.run_id}): {summary["throughput_scenario_s_per_s"] / run_scalar:.0f}x')
    if not args.keep:
        shutil.rmtree(base, ignore_errors=True)


if __name__ == '__main__':
    main()
