"""What the benchmarks share: percentile lines, the two configurations, rounds of them."""

from __future__ import annotations

import argparse
import os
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
    """``--only`` and ``--rounds``.

    ``--only realtime|no-realtime``: one configuration (default: both, in one run, no real time
    first); ``--rounds N``: each configuration N times, interleaved.
    """
    parser.add_argument('--only', choices=['realtime', 'no-realtime'],
                        help='one of the two configurations only')
    parser.add_argument('--rounds', type=int, default=1,
                        help='measure each configuration this many times, interleaved, and '
                        'summarise (the host\'s load moves single runs by 20 %% and more)')


def probe_as_under_realtime(on: bool, priority: int | None = None) -> Callable[[], None]:
    """Set this process up as ``fts-bringup --realtime`` sets its nodes, if ``on``.

    Before the probe's rclpy context is made: with ``priority``, SCHED_FIFO (left out where it
    is refused). Returns the function that undoes it.
    """
    if on and priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except OSError:
            pass

    def undo() -> None:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return undo


def run_both(args: argparse.Namespace,
             measure: Callable[[argparse.Namespace, bool], dict[str, float]]) -> None:
    """``measure(args, realtime)`` for the configurations ``args.only`` leaves.

    ``args.rounds`` times each, the configurations interleaved so that the host's load of the
    moment falls on both; with more than one round, each headline figure ``measure`` returns
    is summarised as the median and the range over the rounds.
    """
    configs = [rt for rt in (False, True)
               if args.only != ('no-realtime' if rt else 'realtime')]
    rounds = max(1, int(getattr(args, 'rounds', 1)))
    results: dict[bool, list[dict[str, float]]] = {rt: [] for rt in configs}
    for k in range(rounds):
        for rt in configs:
            if rounds > 1:
                print(f'\nround {k + 1} of {rounds}')
            results[rt].append(measure(args, rt))
    if rounds == 1:
        return
    print(f'\nover {rounds} rounds (median, min-max):')
    for rt in configs:
        print(f'  {"--realtime (default)" if rt else "--no-realtime"}')
        for key in results[rt][0]:
            values = np.array([r[key] for r in results[rt] if key in r], dtype=float)
            print(f'    {key:<46} {np.median(values):7.2f}  ({values.min():.2f}-'
                  f'{values.max():.2f}) ms')
