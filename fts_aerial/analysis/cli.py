"""``fts-analyze``: the metrics and the figure of ``fts-sim``, from bags alone.

Usage: fts-analyze BAG.mcap [BAG.mcap ...] [--json FILE] [--plot FILE.png]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Sequence

from fts_aerial.bag.errors import BagError

__all__ = ['main', 'analyze_bag']


def analyze_bag(path: str | Path) -> tuple[dict[str, Any], Any]:
    """(metrics record, run series) of one bag."""
    from fts_aerial.analysis.series import series_from_bag
    from fts_aerial.core.metrics import compute_metrics
    series = series_from_bag(path)
    record = compute_metrics(series.flight(), scenario=series.scenario,
                             controller=series.controller, wall_time_s=series.wall_time_s)
    return record, series


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fts-analyze``."""
    p = argparse.ArgumentParser(prog='fts-analyze', description='Metrics (Table II style) '
                                'and a Fig. 4/5-style figure from recorded bags.')
    p.add_argument('bags', nargs='+', metavar='BAG.mcap')
    p.add_argument('--json', metavar='FILE', help='write the metrics as JSON')
    p.add_argument('--plot', metavar='FILE.png', help='write the figure')
    p.add_argument('--quiet', action='store_true')
    args = p.parse_args(argv)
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
