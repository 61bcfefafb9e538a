"""``fts-analyze``: the metrics and the figure of ``fts-sim``, from bags alone.

Usage: fts-analyze BAG.mcap [BAG.mcap ...] [--json FILE] [--plot FILE.png]
       fts-analyze BAG.mcap --calibrate-thrust [--out FILE.yaml] [--vehicle FILE.yaml]
       fts-analyze LOG --identify [--out FILE.yaml] [--vehicle FILE.yaml] [--json FILE]

``--identify`` fits the world's parameters to one log, an MCAP bag or a PX4 ``.ulg``
(:mod:`fts_aerial.analysis.identify`, docs/identification.md): each with a 95 % interval and
its fit's figure, or why the log cannot give it; ``--out`` writes them as a parameter overlay
for fts-sim, fts-campaign and fts-bringup.

``--calibrate-thrust`` fits the MAVLink bridge's thrust model to the bag
(:mod:`fts_aerial.analysis.calibration`, docs/calibration.md), prints the old and the new hover
throttle with a 95 % interval and writes the bridge's parameter overlay to ``--out``. The
vehicle ((M + m) g) is that of the bag's scenario, looked up by name as fts-bringup does, unless
``--vehicle`` names its file.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Sequence

from fts_aerial.bag.errors import BagError
from fts_aerial.core.params import ParamsError

__all__ = ['main', 'analyze_bag', 'calibrate_thrust', 'identify_log']


def analyze_bag(path: str | Path) -> tuple[dict[str, Any], Any]:
    """(metrics record, run series) of one bag."""
    from fts_aerial.analysis.series import series_from_bag
    from fts_aerial.core.metrics import compute_metrics
    series = series_from_bag(path)
    record = compute_metrics(series.flight(), scenario=series.scenario,
                             controller=series.controller, wall_time_s=series.wall_time_s)
    return record, series


def _vehicle(bag: str, vehicle_file: str | None) -> Any:
    """The vehicle of ``--vehicle``, else of the bag's scenario (ParamsError or BagError)."""
    from fts_aerial.bag.reader import BagReader
    from fts_aerial.core.params import load_ros_parameters, vehicle_from_mapping
    from fts_aerial.core.scenario import load_scenario
    if vehicle_file:
        return vehicle_from_mapping(load_ros_parameters(vehicle_file).get('vehicle', {}),
                                    vehicle_file)
    with BagReader(bag) as reader:
        name = (reader.metadata('fts_aerial') or {}).get('scenario')
    if not isinstance(name, str) or not name:
        raise BagError(bag, 'bag names no scenario: give the vehicle with --vehicle FILE')
    try:
        return load_scenario(name).vehicle
    except (ParamsError, FileNotFoundError, OSError) as exc:
        raise BagError(bag, f'scenario {name!r} of the bag not found ({exc}): give the '
                       'vehicle with --vehicle FILE') from None


def calibrate_thrust(bag: str, out: str | None, vehicle_file: str | None,
                     quiet: bool = False) -> int:
    """``--calibrate-thrust``: fit, print, write the overlay; the exit code."""
    from fts_aerial.analysis.calibration import (CalibrationError, calibrate, overlay_yaml,
                                                 thrust_log_from_bag)
    try:
        if not Path(bag).exists():
            raise BagError(bag, 'no such bag')
        fit = calibrate(thrust_log_from_bag(bag, _vehicle(bag, vehicle_file)))
    except (BagError, ParamsError) as exc:
        print(f'fts-analyze: {exc}', file=sys.stderr)
        return 2
    except CalibrationError as exc:
        print(f'fts-analyze: {bag}: {exc}', file=sys.stderr)
        return 2
    lo, hi = fit.interval_95
    if not quiet:
        print(f'thrust calibration from {bag}\n'
              f'  samples in hover and slow climbs: {fit.samples} '
              f'({fit.effective_samples:.0f} independent)\n'
              f'  FTDO thrust disturbance before: {100.0 * fit.disturbance_before:+.2f} % '
              f'of the weight\n'
              f'  model {fit.old_model}: hover_throttle {fit.old_hover_throttle:.4f} -> '
              f'{fit.hover_throttle:.4f} (se {fit.standard_error:.2g}, 95 %: {lo:.4f} .. '
              f'{hi:.4f}), residual rms {fit.residual_rms_n:.3g} N\n'
              f'  cross-checks: from the vertical acceleration {fit.hover_throttle_acc:.4f}; '
              f'quadratic model F = {fit.max_thrust_n:.2f} N, residual rms '
              f'{fit.residual_rms_quadratic_n:.3g} N')
    if out:
        try:
            Path(out).write_text(overlay_yaml(fit))
        except OSError as exc:
            print(f'fts-analyze: {out}: cannot write: {exc.strerror}', file=sys.stderr)
            return 2
        if not quiet:
            print(f'  overlay for the bridge: {out}')
    return 0


def identify_log(log: str, out: str | None, vehicle_file: str | None, json_out: str | None,
                 quiet: bool = False) -> int:
    """``--identify``: fit, print, write the overlay (and the JSON); the exit code."""
    import json
    from dataclasses import asdict
    from fts_aerial.analysis.identify import IdentifyError, identify, overlay_yaml, read_log
    try:
        vehicle = None
        if not log.lower().endswith('.ulg'):
            try:
                vehicle = _vehicle(log, vehicle_file)
            except BagError:
                if vehicle_file:
                    raise
        estimates = identify(read_log(log, vehicle))
    except (IdentifyError, BagError, ParamsError) as exc:
        print(f'fts-analyze: {exc}', file=sys.stderr)
        return 2
    if not quiet:
        print(f'world identified from {log}')
        print(f'  {"parameter":34s} {"value":>11s} {"95 % interval":>25s}  fit')
        for e in estimates:
            if e.identified:
                print(f'  {e.key:34s} {e.value:11.4g} {e.low:11.4g} .. {e.high:11.4g}  '
                      f'{e.quality}')
            else:
                print(f'  {e.key:34s} {"-":>11s} {"":>25s}  not identified: {e.why_not}')
    try:
        if out:
            Path(out).write_text(overlay_yaml(estimates, log))
            if not quiet:
                print(f'  overlay: {out} (give it with --params)')
        if json_out:
            Path(json_out).write_text(json.dumps([asdict(e) for e in estimates], indent=1))
    except OSError as exc:
        print(f'fts-analyze: cannot write: {exc}', file=sys.stderr)
        return 2
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fts-analyze``."""
    p = argparse.ArgumentParser(prog='fts-analyze', description='Metrics (Table II style) '
                                'and a Fig. 4/5-style figure from recorded bags.')
    p.add_argument('bags', nargs='+', metavar='BAG.mcap')
    p.add_argument('--identify', action='store_true', help='fit the world\'s parameters to '
                   'one log (an MCAP bag or a PX4 .ulg)')
    p.add_argument('--json', metavar='FILE', help='write the metrics as JSON')
    p.add_argument('--plot', metavar='FILE.png', help='write the figure')
    p.add_argument('--quiet', action='store_true')
    p.add_argument('--calibrate-thrust', action='store_true',
                   help='fit the MAVLink bridge\'s thrust model to one bag')
    p.add_argument('--out', metavar='FILE.yaml',
                   help='with --calibrate-thrust or --identify: write the parameter overlay')
    p.add_argument('--vehicle', metavar='FILE.yaml', help='with --calibrate-thrust: the '
                   'vehicle file (default: that of the bag\'s scenario)')
    args = p.parse_args(argv)
    if args.identify:
        if len(args.bags) != 1 or args.calibrate_thrust or args.plot:
            print('fts-analyze: --identify takes one log (and --out, --vehicle, --json)',
                  file=sys.stderr)
            return 2
        return identify_log(args.bags[0], args.out, args.vehicle, args.json, args.quiet)
    if args.calibrate_thrust:
        if len(args.bags) != 1:
            print('fts-analyze: --calibrate-thrust takes one bag', file=sys.stderr)
            return 2
        return calibrate_thrust(args.bags[0], args.out, args.vehicle, args.quiet)
    if args.out or args.vehicle:
        print('fts-analyze: --out and --vehicle go with --calibrate-thrust or --identify',
              file=sys.stderr)
        return 2
    records, runs = [], []
    for bag in args.bags:
        try:
            record, series = analyze_bag(bag)
        except BagError as exc:
            print(f'fts-analyze: {exc}', file=sys.stderr)
            return 2
        records.append(record)
        runs.append(series)
    from fts_aerial.analysis.report import print_report, write_json
    if not args.quiet:
        print_report(records)
    if args.json:
        write_json(records, args.json)
    if args.plot:
        from fts_aerial.analysis.plots import plot_runs
        plot_runs(runs, args.plot)
    return 0


if __name__ == '__main__':
    sys.exit(main())
