"""What the benchmarks share: percentile lines and the two runs (no real time, real time)."""

from __future__ import annotations

import argparse
from typing import Callable, Sequence

import numpy as np


def percentiles(values: Sequence[float] | np.ndarray, digits: int = 2) -> str:
    """'p50 .. p99 .. max .. ms (n=..)' of ``values`` [ms], or 'no samples'."""
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return 'no samples'
    w = digits + 4
    return (f'p50 {np.percentile(a, 50):{w}.{digits}f}  p99 {np.percentile(a, 99):{w}.{digits}f}'
            f'  max {a.max():{w}.{digits}f} ms  (n={a.size})')


def add_realtime_choice(parser: argparse.ArgumentParser) -> None:
    """``--only realtime|no-realtime`` (default: both, in one run, no real time first)."""
    parser.add_argument('--only', choices=['realtime', 'no-realtime'],
                        help='one of the two configurations only')


def run_both(args: argparse.Namespace, measure: Callable[[argparse.Namespace, bool], None]
             ) -> None:
    """``measure(args, realtime)`` for the configurations ``args.only`` leaves."""
    if args.only != 'realtime':
        measure(args, False)
    if args.only != 'no-realtime':
        measure(args, True)
