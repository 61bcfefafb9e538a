"""What the benchmarks share: percentile lines, the configurations, rounds of them."""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import numpy as np


def percentiles(values: Sequence[float] | np.ndarray, digits: int = 2) -> str:
    """'p50 .. p99 .. max .. ms (n=..)' of ``values`` [ms], or 'no samples'."""
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return 'no samples'
    w = digits + 4
    return (f'p50 {np.percentile(a, 50):{w}.{digits}f}  p99 {np.percentile(a, 99):{w}.{digits}f}'
            f'  max {a.max():{w}.{digits}f} ms  (n={a.size})')


@dataclass(frozen=True)
class Config:
    """One configuration of a run: real time or not, and the nodes' executor."""

    realtime: bool
    #: ``FTS_EXECUTOR`` for the nodes under test (fts_aerial/nodes/executor.py); None: left as
    #: the environment has it
    executor: Optional[str] = None

    @property
    def label(self) -> str:
        """'--no-realtime', '--realtime (default)', each with ', FTS_EXECUTOR=..' if set."""
        rt = '--realtime (default)' if self.realtime else '--no-realtime'
        return rt if self.executor is None else f'{rt}, FTS_EXECUTOR={self.executor}'

    def env(self, base: dict[str, str]) -> dict[str, str]:
        """``base`` with this configuration's ``FTS_EXECUTOR``."""
        env = dict(base)
        if self.executor is not None:
            env['FTS_EXECUTOR'] = self.executor
        return env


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


def _executor_list(text: str) -> list[str]:
    from fts_aerial.nodes.executor import executor_kind
    try:
        kinds = [executor_kind(item).value for item in text.split(',') if item.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    if not kinds or len(set(kinds)) != len(kinds):
        raise argparse.ArgumentTypeError(f'{text!r}: executors, comma-separated, each once')
    return kinds


def add_executor_choice(parser: argparse.ArgumentParser) -> None:
    """``--executors lean,single``: each real-time configuration once per executor, in a round.

    The executors are set as ``FTS_EXECUTOR`` for the nodes under test; without the option the
    environment's (default: lean) serves them all.
    """
    parser.add_argument('--executors', type=_executor_list, metavar='LIST',
                        help="FTS_EXECUTOR values to compare, e.g. lean,single (the nodes' "
                        'executor), interleaved with the other configurations')


def configurations(args: argparse.Namespace) -> list[Config]:
    """The configurations ``args`` asks for, in the order of a round."""
    executors: list[Optional[str]] = list(getattr(args, 'executors', None) or [None])
    return [Config(rt, ex) for rt in (False, True)
            if getattr(args, 'only', None) != ('no-realtime' if rt else 'realtime')
            for ex in executors]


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


def _name_and_unit(key: str) -> tuple[str, str]:
    """A headline key without its trailing '[unit]', and that unit (none: ms)."""
    if key.endswith(']') and '[' in key:
        return key[:key.rindex('[')].rstrip(), key[key.rindex('[') + 1:-1]
    return key, 'ms'


def run_configs(args: argparse.Namespace,
                measure: Callable[[argparse.Namespace, Config], dict[str, float]]) -> None:
    """``measure(args, config)`` for every configuration of :func:`configurations`.

    ``args.rounds`` times each, the configurations interleaved so that the host's load of the
    moment falls on all of them; with more than one round or configuration, each headline
    figure ``measure`` returns (in ms, or in the unit its key ends with, '... [%]') is
    summarised as the median and the range over the rounds, and as the ratio of its median to
    that of the configuration it is compared with: with several executors, the first
    executor's at the same real-time setting; otherwise the first configuration's.
    """
    configs = configurations(args)
    rounds = max(1, int(getattr(args, 'rounds', 1)))
    results: dict[Config, list[dict[str, float]]] = {c: [] for c in configs}
    for k in range(rounds):
        for config in configs:
            if rounds > 1:
                print(f'\nround {k + 1} of {rounds}: {config.label}')
            results[config].append(measure(args, config))
    if rounds == 1 and len(configs) == 1:
        return
    by_executor = len({c.executor for c in configs}) > 1

    def reference(config: Config) -> Config:
        return next(c for c in configs if c.realtime == config.realtime) if by_executor \
            else configs[0]
    medians: dict[Config, dict[str, float]] = {}
    compared = (', x the first executor\'s at the same real-time setting' if by_executor
                else ', x the first configuration' if len(configs) > 1 else '')
    print(f'\nover {rounds} round{"s" if rounds > 1 else ""} (median, min-max{compared}):')
    for config in configs:
        print(f'  {config.label}')
        medians[config] = {}
        for key in results[config][0]:
            values = np.array([r[key] for r in results[config] if key in r], dtype=float)
            med = medians[config][key] = float(np.median(values))
            ratio = ''
            if config != reference(config):
                ref = medians[reference(config)].get(key, float('nan'))
                ratio = f'  x{med / ref:.2f}' if ref else ''
            name, unit = _name_and_unit(key)
            print(f'    {name:<46} {med:7.2f}  ({values.min():.2f}-{values.max():.2f}) '
                  f'{unit}{ratio}')


def run_both(args: argparse.Namespace,
             measure: Callable[[argparse.Namespace, bool], dict[str, float]]) -> None:
    """``measure(args, realtime)`` for the real-time configurations ``args.only`` leaves.

    As :func:`run_configs`, for benchmarks whose configurations are real time or not only.
    """
    run_configs(args, lambda a, config: measure(a, config.realtime))
