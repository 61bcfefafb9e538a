"""``fts-campaign``: fly a damage campaign locally or on a Dask cluster.

Usage: fts-campaign SPEC [--out DIR] [--workers N] [--scheduler tcp://HOST:PORT] [--resume]
[--limit N] [--export-run RUN_ID FILE.yaml] [--scalar] [--quiet]

SPEC is a campaign file or the name of a built-in one (``params/campaigns/``). The results go
to DIR (default ``out/campaigns/<name>/``): ``chunks/`` as the runs finish, then
``runs.parquet``, ``summary.json`` and the figures. The compiled kernel flies the runs
(:mod:`fts_aerial.campaign.kernel`: the rows of ``fts-sim``'s runner, about 30 times faster);
``--scalar`` flies them with ``fts-sim``'s runner itself. Exit status: 0 done, 1 a chunk or the
cluster failed, 2 bad input (one line on stderr), 130 interrupted (the finished chunks are
kept: ``--resume`` continues).
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any, NoReturn, Sequence, TextIO

__all__ = ['main', 'Progress']

EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

#: runs a chunk (one task, one file of chunks/): about half a second of work either way
SCALAR_CHUNK_RUNS = 4
COMPILED_CHUNK_RUNS = 32


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        """Bad arguments: one line, exit 2."""
        self.exit(EXIT_USAGE, f'{self.prog}: {message} (see --help)\n')


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog='fts-campaign', description='Fly every run of a blade-damage campaign '
                '(locally on a process pool, or on a Dask cluster) and summarise them.')
    p.add_argument('spec', metavar='SPEC', help='campaign YAML file or built-in name '
                   '(paper_experiment, paper_experiment_ideal, damage_envelope, '
                   'damage_envelope_lab, feedback_envelope)')
    p.add_argument('--out', metavar='DIR', help='output folder (default '
                   'out/campaigns/<name>/)')
    p.add_argument('--workers', type=int, metavar='N',
                   help=f'local worker processes (default: all cores, {os.cpu_count()})')
    p.add_argument('--scheduler', metavar='ADDRESS',
                   help='fly on the Dask cluster of this scheduler, tcp://HOST:PORT')
    p.add_argument('--resume', action='store_true',
                   help='continue the campaign in DIR: fly only the runs missing')
    p.add_argument('--limit', type=int, metavar='N', help='fly only the first N runs')
    p.add_argument('--export-run', nargs=2, metavar=('RUN_ID', 'FILE.yaml'),
                   help='write one run as a scenario file (for fts-sim, fts-bringup) and stop')
    p.add_argument('--scalar', action='store_true',
                   help="fly with fts-sim's scalar runner instead of the compiled kernel (the "
                   'same rows, slower)')
    p.add_argument('--quiet', action='store_true', help='print nothing but errors')
    return p


class Progress:
    """Runs done: a bar with rate and ETA on a terminal, else a line every 10 %, or nothing.

    Args:
        total: runs of the campaign (as limited).
        initial: runs already done before this session.
        label: the campaign's name.
        quiet: print nothing.
        stream: where to print (stderr).
    """

    def __init__(self, total: int, initial: int, label: str, *, quiet: bool,
                 stream: TextIO | None = None) -> None:
        self.total = total
        self.done = initial
        self.initial = initial
        self.label = label
        self.quiet = quiet
        self.stream = stream if stream is not None else sys.stderr
        self._bar: Any = None
        self._started = 0.0
        self._next_tenth = 0

    def start(self) -> 'Progress':
        """Show the bar (terminal) or remember the start (lines)."""
        self._started = time.perf_counter()
        self._next_tenth = math.floor(10 * self.done / max(self.total, 1)) + 1
        if self.quiet:
            return self
        if self.stream.isatty():
            from tqdm import tqdm
            self._bar = tqdm(total=self.total, initial=self.initial, unit='run',
                             desc=self.label, file=self.stream, dynamic_ncols=True,
                             smoothing=0.05)
        return self

    def update(self, runs: int) -> None:
        """``runs`` more are done."""
        self.done += runs
        if self.quiet:
            return
        if self._bar is not None:
            self._bar.update(runs)
            return
        tenth = min(10, math.floor(10 * self.done / max(self.total, 1)))
        if tenth >= self._next_tenth:  # one line, however many tenths a chunk crossed
            elapsed = time.perf_counter() - self._started
            flown = self.done - self.initial
            rate = flown / elapsed if elapsed > 0 else 0.0
            eta = (self.total - self.done) / rate if rate > 0 else float('nan')
            print(f'{self.label}: {10 * tenth:3d} % ({self.done}/{self.total} runs), '
                  f'{rate:.2f} runs/s, ETA {eta:.0f} s', file=self.stream, flush=True)
            self._next_tenth = tenth + 1

    def close(self) -> None:
        """End the bar."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def _say(quiet: bool, text: str) -> None:
    if not quiet:
        print(text, file=sys.stderr, flush=True)


def _fail(code: int, text: str) -> int:
    """Report on one line (a YAML parser's message spans several) and return ``code``."""
    print(f'fts-campaign: {" ".join(text.split())}', file=sys.stderr, flush=True)
    return code


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fts-campaign``."""
    args = _parser().parse_args(argv)
    # Ctrl-C stops the campaign even when it was started with SIGINT ignored, as a shell
    # script's background job is (Python then leaves SIGINT ignored)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return _campaign(args)
    except KeyboardInterrupt:  # outside the flying (loading, the final files): nothing lost
        print('fts-campaign: interrupted; --resume continues', file=sys.stderr)
        return EXIT_INTERRUPTED


def _campaign(args: argparse.Namespace) -> int:
    from fts_aerial.core.params import ParamsError
    from fts_aerial.campaign.engine import DaskEngine, EngineError, LocalEngine, chunk_runs
    from fts_aerial.campaign.store import ResultStore, StoreError
    from fts_aerial.campaign.spec import export_run, load_campaign

    if args.workers is not None and args.workers < 1:
        return _fail(EXIT_USAGE, f'--workers must be >= 1, got {args.workers}')
    if args.limit is not None and args.limit < 1:
        return _fail(EXIT_USAGE, f'--limit must be >= 1, got {args.limit}')
    if args.scheduler is not None and args.workers is not None:
        return _fail(EXIT_USAGE, '--workers is for the local engine; the Dask cluster has its '
                     'own workers')
    try:
        campaign = load_campaign(args.spec)
    except ParamsError as exc:
        return _fail(EXIT_USAGE, str(exc))
    if args.export_run:
        run_id, target = args.export_run
        try:
            path = export_run(campaign, run_id, Path(target))
        except (ParamsError, KeyError, ValueError) as exc:
            return _fail(EXIT_USAGE, f'--export-run: {exc}')
        except OSError as exc:
            return _fail(EXIT_USAGE, f'--export-run: cannot write {target}: {exc.strerror}')
        _say(args.quiet, f'run {run_id} written to {path}')
        return 0

    preload: tuple[str, ...] = ()
    if args.scalar:
        from fts_aerial.campaign.rows import fly_chunk as task
        chunk_size, kernel = SCALAR_CHUNK_RUNS, 'scalar'
    else:
        from fts_aerial.campaign.batch import fly_chunk_compiled as task
        chunk_size, kernel, preload = COMPILED_CHUNK_RUNS, 'compiled', \
            ('fts_aerial.campaign.preload',)
    try:
        engine: Any = (DaskEngine(args.scheduler, task=task) if args.scheduler is not None
                       else LocalEngine(args.workers, task=task, preload=preload))
    except ValueError as exc:
        return _fail(EXIT_USAGE, str(exc))
    out = Path(args.out) if args.out else Path('out') / 'campaigns' / campaign.name
    runs = list(campaign.runs[:args.limit] if args.limit else campaign.runs)
    from fts_aerial.campaign.rows import ROW_KEYS
    store = ResultStore(out)
    try:
        store.open(campaign, columns=ROW_KEYS, resume=args.resume, chunk_runs=chunk_size)
    except StoreError as exc:
        return _fail(EXIT_USAGE, str(exc))
    except OSError as exc:
        return _fail(EXIT_USAGE, f'{out}: {exc.strerror}')
    for name in store.ignored:
        _say(args.quiet, f'{out}: ignored the unfinished file {name}; its runs fly again')
    done = store.completed()
    todo = [run for run in runs if run.run_id not in done]
    try:
        if isinstance(engine, DaskEngine):
            engine.open()
    except EngineError as exc:
        return _fail(EXIT_FAILED, str(exc))
    if todo and not args.scalar and isinstance(engine, LocalEngine):
        from fts_aerial.campaign.batch import warm_up
        took = warm_up()  # compiled once here; the workers load it from numba's cache
        if took > 2.0:
            _say(args.quiet, f'compiled the flight kernel in {took:.0f} s (cached for later)')
    from fts_aerial.campaign.summary import attitude_chain
    _say(args.quiet, f'{campaign.name}: {len(runs)} runs ({len(runs) - len(todo)} already in '
         f'{out}), {engine.describe()}, {kernel} kernel; controller to rotors: '
         f'{attitude_chain(campaign)}; {campaign.base.effects.describe()}')
    progress = Progress(len(runs), len(runs) - len(todo), campaign.name, quiet=args.quiet)

    def persist(chunk: Any, rows: list[dict]) -> None:
        store.save_chunk(rows)
        progress.update(len(rows))

    progress.start()
    try:
        engine.run(campaign, chunk_runs(todo, store.chunk_runs), persist)
    except KeyboardInterrupt:
        progress.close()
        saved = len([r for r in runs if r.run_id in store.completed()])
        print(f'fts-campaign: interrupted: {saved} of {len(runs)} runs are saved in {out}; '
              f'run again with --resume (and the same --out) to continue', file=sys.stderr)
        return EXIT_INTERRUPTED
    except (EngineError, StoreError) as exc:
        progress.close()
        return _fail(EXIT_FAILED, f'{exc} (the finished chunks are saved; --resume continues)')
    finally:
        if isinstance(engine, DaskEngine):
            engine.close()
    progress.close()

    from fts_aerial.campaign.figures import write_figures
    from fts_aerial.campaign.summary import scenario_seconds, summarize, write_summary
    ids = [run.run_id for run in runs]
    runs_path = store.write_runs(ids)
    rows = store.rows(ids)
    summary = summarize(campaign, rows, scenario_s=scenario_seconds(campaign, runs),
                        wall_s=store.wall_s(), engine=engine.kind.value,
                        workers=engine.workers, kernel=kernel)
    summary_path = write_summary(summary, out / 'summary.json')
    figures = write_figures(campaign.name, rows, summary, out)
    _say(args.quiet, f'{len(rows)} runs in {runs_path}, summary in {summary_path}'
         + (f', figures: {", ".join(p.name for p in figures)}' if figures else ''))
    if summary['throughput_scenario_s_per_s'] is not None:
        _say(args.quiet, f'{summary["scenario_seconds"]:.0f} scenario-seconds in '
             f'{summary["wall_s"]:.1f} s wall: {summary["throughput_scenario_s_per_s"]:.1f} '
             'scenario-s/s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
