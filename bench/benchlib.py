"""What the benchmarks share: percentile lines and the two runs (no real time, real time)."""

from __future__ import annotations

import argparse
import os
from typing import Callable, Sequence

import numpy as np

from fts_aerial import realtime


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


def probe_as_under_realtime(on: bool, priority: int | None = None) -> Callable[[], None]:
    """Set this process up as ``fts-bringup --realtime`` sets its nodes, if ``on``.

    Before the probe's rclpy context is made: DDS over UDP only, and with ``priority``
    SCHED_FIFO (left out where it is refused). Returns the function that undoes it.
    """
    before = os.environ.get(realtime.DDS_TRANSPORTS_ENV)
    if on:
        os.environ[realtime.DDS_TRANSPORTS_ENV] = realtime.DDS_TRANSPORTS
        if priority is not None:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            except OSError:
                pass

    def undo() -> None:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        if before is None:
            os.environ.pop(realtime.DDS_TRANSPORTS_ENV, None)
        else:
            os.environ[realtime.DDS_TRANSPORTS_ENV] = before
    return undo


def run_both(args: argparse.Namespace, measure: Callable[[argparse.Namespace, bool], None]
             ) -> None:
    """``measure(args, realtime)`` for the configurations ``args.only`` leaves."""
    if args.only != 'realtime':
        measure(args, False)
    if args.only != 'no-realtime':
        measure(args, True)
