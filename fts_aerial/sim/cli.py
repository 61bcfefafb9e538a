"""``fts-sim``: fly a scenario offline with one or all controllers, report like Table II.

Usage: fts-sim SCENARIO [--controller proposed|pd_ftdo|ec|all] [--duration S] [--json FILE]
[--plot FILE.png] [--mcap FILE.mcap] [--params FILE ...] [--quiet]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Sequence

from fts_aerial.core.controllers import CONTROLLERS
from fts_aerial.core.metrics import DamageMark, compute_metrics
from fts_aerial.core.params import ParamsError

__all__ = ['main', 'simulate']


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='fts-sim', description='Offline closed-loop simulation of a blade-damage scenario '
        '(plant at 1 kHz, controller at its rate with zero-order hold).')
    p.add_argument('scenario', help='scenario name (e.g. hover_blade_damage) or YAML path')
    p.add_argument('--controller', default='proposed', choices=[*CONTROLLERS, 'all'])
    p.add_argument('--duration', type=float, metavar='S', help='override the duration (s)')
    p.add_argument('--json', metavar='FILE', help='write the metrics as JSON')
    p.add_argument('--plot', metavar='FILE.png', help='write a Fig. 4/5-style figure')
    p.add_argument('--mcap', metavar='FILE.mcap', help='record the run as a ROS 2 MCAP bag '
                   '(with --controller all: one bag per controller, FILE.<controller>.mcap)')
    p.add_argument('--params', nargs='+', default=[], metavar='FILE',
                   help='parameter files over the scenario, vehicle, gains and estimator '
                   'settings (as fts-bringup --params)')
    p.add_argument('--quiet', action='store_true', help='print nothing but errors')
    return p


def bag_path(base: str, controller: str, several: bool) -> Path:
    """Where the bag of ``controller`` goes."""
    path = Path(base)
    if not several:
        return path
    return path.with_name(f'{path.stem}.{controller}{path.suffix or ".mcap"}')


def simulate(scenario_name: str, controllers: Sequence[str], *, duration: float | None = None,
             mcap: str | None = None, progress: bool = False, overlays: Sequence[str] = ()
             ) -> tuple[list[dict[str, Any]], list[Any]]:
    """Run ``controllers`` on a scenario; returns (metrics records, run series)."""
    from fts_aerial.analysis.series import series_from_log
    from fts_aerial.sim.runner import run_closed_loop
    from fts_aerial.core.scenario import load_scenario

    scenario = load_scenario(scenario_name, overlays)
    if duration is not None:
        if not duration > 0:
            raise ParamsError('--duration', 'duration', f'must be > 0, got {duration}')
        scenario = scenario.with_duration(duration)
    records, runs = [], []
    from fts_aerial.core.estimator import noise_advice
    advice = None if scenario.estimator.kind == 'fusing' else \
        noise_advice(scenario.mocap.position_noise_std_m, scenario.estimator)
    if progress and advice is not None:
        print(f'fts-sim: warning: {advice}', file=sys.stderr)
    if progress:
        print(f'  {scenario.effects.describe()}', file=sys.stderr)
        mc = scenario.mocap
        imu = f'{scenario.imu_rate_hz:g} Hz' if scenario.imu_rate_hz else 'with each frame'
        print(f'  estimator: {scenario.estimator.kind}; mocap {mc.rate_hz:g} Hz, '
              f'{mc.latency_s * 1e3:g} ms late; IMU {imu}', file=sys.stderr)
    live = progress and sys.stderr.isatty()
    for name in controllers:
        def report(frac: float, name: str = name) -> None:
            print(f'\r  {name:<9} {frac * 100:5.1f}% of {scenario.duration_s:.0f} s simulated',
                  end='', file=sys.stderr, flush=True)
        if progress and not live:
            print(f'  {name:<9} flying {scenario.duration_s:.0f} s ...', file=sys.stderr)
        log = run_closed_loop(scenario, name, keep_mocap=mcap is not None,
                              progress=report if live else None)
        if progress:
            print(f'{chr(13) if live else ""}  {name:<9} done in {log.wall_time_s:.1f} s wall '
                  f'({scenario.duration_s / log.wall_time_s:.0f}x real time)      ',
                  file=sys.stderr)
        if progress and log.diverged:
            c = log.crash
            end = log.stamp_ns[-1] * 1e-9 if log.stamp_ns else 0.0
            why = f'left the {scenario.stop_box_m:g} m stop box at {end:.1f} s' if c is None \
                else f'crashed into the floor at {c.time_s:.3f} s, {c.speed_m_s:.2f} m/s ' \
                f'({c.vertical_speed_m_s:.2f} m/s down)'
            print(f'  {name:<9} diverged: {why}; the run ends there', file=sys.stderr)
        marks = [DamageMark(d.time_s, d.rotor, d.fraction) for d in scenario.damage]
        series = series_from_log(log, marks)
        record = compute_metrics(series.flight(), scenario=scenario.name, controller=name,
                                 wall_time_s=log.wall_time_s)
        if scenario.sortie is not None:  # a whole sortie from the floor: its own figures
            from fts_aerial.analysis.sortie import sortie_from_log
            record['sortie'] = {**sortie_from_log(log, scenario), 'failed': log.sortie_failed}
        records.append(record)
        runs.append(series)
        if mcap is not None:
            from fts_aerial.sim.bag import write_sim_bag
            path = bag_path(mcap, name, len(controllers) > 1)
            write_sim_bag(path, log, scenario)
            if progress:
                print(f'  {name:<9} bag written to {path}', file=sys.stderr)
    return records, runs


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fts-sim``."""
    args = _parser().parse_args(argv)
    names = list(CONTROLLERS) if args.controller == 'all' else [args.controller]
    try:
        records, runs = simulate(args.scenario, names, duration=args.duration, mcap=args.mcap,
                                 progress=not args.quiet, overlays=args.params)
    except ParamsError as exc:
        print(f'fts-sim: {exc}', file=sys.stderr)
        return 2
    except FloatingPointError as exc:
        print(f'fts-sim: the simulation diverged: {exc}', file=sys.stderr)
        return 1
    from fts_aerial.analysis.report import print_report, write_json
    sorties = [r for r in records if 'sortie' in r]
    if not args.quiet and not sorties:
        print_report(records, f'\n{records[0]["scenario"]} ({records[0]["duration_s"]:.1f} s)')
    if sorties and not args.quiet:
        from fts_aerial.analysis.sortie import sortie_table
        for r in sorties:
            print(f'\n{r["scenario"]}, {r["controller"]}: a sortie from the floor\n'
                  + sortie_table(r['sortie']))
    if args.json:
        path = write_json(records, args.json)
        if not args.quiet:
            print(f'\nmetrics written to {path}')
    if args.plot:
        from fts_aerial.analysis.plots import plot_runs
        plot_runs(runs, args.plot)
        if not args.quiet:
            print(f'figure written to {args.plot}')
    failed = [r for r in sorties if r['sortie']['failed'] is not None]
    for r in failed:
        print(f'fts-sim: {r["controller"]}: sortie failed: {r["sortie"]["failed"]}',
              file=sys.stderr)
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
