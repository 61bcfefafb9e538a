"""Engines: where the chunks of a campaign are flown.

A chunk is a few consecutive runs of the campaign's enumeration, grouped by run index
(``index // chunk_runs``), so the same run always falls in the same chunk, on every engine and
on every resume. A task flies one chunk with a pure function of (campaign, runs), by default
:func:`fts_aerial.campaign.rows.fly_chunk`, and returns its rows; it reads no global state and
writes nothing, so it can run again anywhere, or twice, harmlessly. The driver alone persists
the rows, chunk by chunk, as they arrive (``on_chunk``).

- :class:`LocalEngine`: a process pool of ``workers`` on this machine. A worker that dies in
  the middle of a chunk breaks the pool: the chunks not finished are flown again by a new pool
  (each chunk at most ``attempts`` times).
- :class:`DaskEngine`: an existing ``dask.distributed`` cluster (``tcp://HOST:PORT``): one
  ``client.submit`` per chunk, collected with ``as_completed``. A worker lost mid-chunk: the
  scheduler runs the chunk again on another worker; an exception in a task is retried
  (``retries``).

A later batch engine replaces the task function (or the engine) and nothing else: the chunks,
the rows and the store stay as they are.
"""

from __future__ import annotations

import os
import signal
import threading
import time
import uuid
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Callable, Sequence

__all__ = ['EngineKind', 'EngineError', 'Chunk', 'chunk_runs', 'LocalEngine', 'DaskEngine',
           'Task', 'OnChunk']

#: a task: (campaign, runs of one chunk) -> their rows, in the same order
Task = Callable[[Any, Sequence[Any]], list[dict]]


class EngineKind(StrEnum):
    """Which engine flew a campaign (``engine`` in summary.json)."""

    LOCAL = 'local'
    DASK = 'dask'


class EngineError(RuntimeError):
    """A chunk could not be flown (its task kept failing, or the cluster cannot be used)."""


@dataclass(frozen=True)
class Chunk:
    """Runs ``runs`` (RunSpecs, ascending index) of chunk number ``number``."""

    number: int
    runs: tuple[Any, ...]

    @property
    def key(self) -> str:
        """A name for the chunk: its first and last run index."""
        return f'chunk-{self.runs[0].index:07d}-{self.runs[-1].index:07d}'


#: called by the driver with each finished chunk and its rows
OnChunk = Callable[[Chunk, list[dict]], None]


def chunk_runs(runs: Sequence[Any], chunk_runs: int) -> list[Chunk]:
    """Group ``runs`` into chunks by run index: chunk k holds indices [k C, (k + 1) C).

    Runs already finished can be left out of ``runs``: the others keep their chunk numbers.
    """
    if chunk_runs < 1:
        raise ValueError(f'chunk_runs must be >= 1, got {chunk_runs}')
    groups: dict[int, list[Any]] = {}
    for run in sorted(runs, key=lambda r: r.index):
        groups.setdefault(run.index // chunk_runs, []).append(run)
    return [Chunk(number, tuple(group)) for number, group in sorted(groups.items())]


def _default_task() -> Task:
    from fts_aerial.campaign.rows import fly_chunk
    return fly_chunk


def _check_rows(chunk: Chunk, rows: Any) -> list[dict]:
    """The task's rows, checked to be exactly the chunk's runs, in order."""
    ids = [getattr(r, 'run_id', None) for r in chunk.runs]
    got = [row.get('run_id') for row in rows] if isinstance(rows, list) else None
    if got != ids:
        raise EngineError(f'{chunk.key}: the task returned rows of {got} instead of {ids}')
    return rows


def _value(value: Any) -> Any:
    """The campaign itself, as the result of a task the chunks depend on."""
    return value


def _worker_start(driver_pid: int) -> None:
    """A pool worker leaves Ctrl-C to the driver, which stops it, and ends if the driver dies.

    A driver killed outright (SIGKILL, the OOM killer) cannot stop its pool, and the pool's
    workers, which hold both ends of their task pipe, would wait for tasks for ever.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_watch_driver, args=(driver_pid,), name='driver-watch',
                     daemon=True).start()


def _watch_driver(driver_pid: int, period_s: float = 0.5) -> None:
    while True:
        time.sleep(period_s)
        try:
            os.kill(driver_pid, 0)
        except ProcessLookupError:
            os._exit(1)
        except PermissionError:  # alive, and another user's: cannot be ours, but harmless
            pass


class LocalEngine:
    """A process pool on this machine.

    Args:
        workers: worker processes (default: ``os.cpu_count()``).
        task: the function that flies a chunk (default ``rows.fly_chunk``).
        attempts: how many times a chunk is started before its failure stops the campaign.
        preload: modules the workers' fork server imports first (besides the task's), e.g.
            ``fts_aerial.campaign.preload``, which loads the compiled kernel there once.
    """

    kind = EngineKind.LOCAL

    def __init__(self, workers: int | None = None, *, task: Task | None = None,
                 attempts: int = 3, preload: Sequence[str] = ()) -> None:
        self.workers = int(workers or os.cpu_count() or 1)
        if self.workers < 1:
            raise ValueError(f'workers must be >= 1, got {workers}')
        self.task = task
        self.attempts = attempts
        self.preload = tuple(preload)
        self.restarts = 0  # pools replaced after a worker died

    def describe(self) -> str:
        """One line for the progress output."""
        return f'{self.workers} local worker process{"es" if self.workers > 1 else ""}'

    def run(self, campaign: Any, chunks: Sequence[Chunk], on_chunk: OnChunk) -> None:
        """Fly ``chunks``; ``on_chunk`` gets each as it finishes (in the driver's process).

        Raises KeyboardInterrupt after stopping the workers on Ctrl-C, EngineError when a
        chunk fails ``attempts`` times.
        """
        import multiprocessing
        task = self.task or _default_task()
        tries = {chunk.number: 0 for chunk in chunks}
        todo = list(chunks)
        context = multiprocessing.get_context('forkserver')
        # workers fork from a server that has imported the flight code once (a new pool after a
        # lost worker starts in milliseconds); a no-op once the server runs
        context.set_forkserver_preload(['fts_aerial.campaign.rows', task.__module__,
                                        *self.preload])
        while todo:
            pool = ProcessPoolExecutor(max_workers=min(self.workers, len(todo)),
                                       mp_context=context, initializer=_worker_start,
                                       initargs=(os.getpid(),))
            broken: list[Chunk] = []
            try:
                pending: dict[Future, Chunk] = {}
                for chunk in todo:
                    tries[chunk.number] += 1
                    pending[pool.submit(task, campaign, chunk.runs)] = chunk
                while pending:
                    done, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for future in done:
                        chunk = pending.pop(future)
                        try:
                            rows = future.result()
                        except BrokenProcessPool:
                            broken.append(chunk)
                            continue
                        except Exception as exc:
                            raise EngineError(f'{chunk.key}: {type(exc).__name__}: {exc}') \
                                from exc
                        on_chunk(chunk, _check_rows(chunk, rows))
            except BaseException:
                _stop_pool(pool)
                raise
            pool.shutdown(wait=True)
            for chunk in broken:
                if tries[chunk.number] >= self.attempts:
                    raise EngineError(f'{chunk.key}: its worker died {tries[chunk.number]} '
                                      'times')
            if broken:
                self.restarts += 1
            todo = sorted(broken, key=lambda c: c.number)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Stop a pool now: kill its workers (their chunks are flown again on a resume)."""
    # the executor has no public way to end running tasks; its worker processes are these
    for process in list(getattr(pool, '_processes', {}).values()):
        if process.is_alive():
            process.kill()
    pool.shutdown(wait=True, cancel_futures=True)


class DaskEngine:
    """A ``dask.distributed`` cluster that is already running.

    Args:
        address: the scheduler, ``tcp://HOST:PORT``.
        task: the function that flies a chunk (default ``rows.fly_chunk``); the workers import
            it, so they need this package installed.
        retries: how many times a task that raised is run again (a worker lost mid-task is
            handled by the scheduler, which moves the task to another worker).
        timeout_s: how long to wait for the scheduler and for a first worker.
    """

    kind = EngineKind.DASK

    def __init__(self, address: str, *, task: Task | None = None, retries: int = 2,
                 timeout_s: float = 30.0) -> None:
        if not address.startswith('tcp://') or ':' not in address[len('tcp://'):]:
            raise ValueError(f'the scheduler address must be tcp://HOST:PORT, got {address!r}')
        self.address = address
        self.task = task
        self.retries = retries
        self.timeout_s = timeout_s
        self.workers = 0
        self._client: Any = None

    def open(self) -> 'DaskEngine':
        """Connect to the scheduler and wait for a worker; raises EngineError if it cannot."""
        try:
            from distributed import Client
        except ImportError as exc:
            raise EngineError('--scheduler needs dask[distributed] installed') from exc
        try:
            self._client = Client(self.address, timeout=self.timeout_s, set_as_default=False)
            self._client.wait_for_workers(1, timeout=self.timeout_s)
        except (OSError, TimeoutError) as exc:
            self.close()
            raise EngineError(f'cannot use the Dask scheduler at {self.address}: {exc}') \
                from exc
        self.workers = self._slots()
        return self

    def _slots(self) -> int:
        info = self._client.scheduler_info()
        return int(sum(w.get('nthreads', 1) for w in info.get('workers', {}).values()))

    def describe(self) -> str:
        """One line for the progress output."""
        return f'Dask scheduler {self.address} ({self.workers} worker threads)'

    def close(self) -> None:
        """Disconnect from the scheduler (the cluster keeps running)."""
        if self._client is not None:
            try:
                self._client.close()
            finally:
                self._client = None

    def __enter__(self) -> 'DaskEngine':
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def run(self, campaign: Any, chunks: Sequence[Chunk], on_chunk: OnChunk) -> None:
        """Fly ``chunks`` on the cluster; ``on_chunk`` gets each as it arrives (driver only).

        Raises KeyboardInterrupt after cancelling the chunks not finished, EngineError when a
        chunk fails for good.
        """
        from distributed import as_completed
        if self._client is None:
            self.open()
        client = self._client
        task = self.task or _default_task()
        token = uuid.uuid4().hex[:8]  # this submission's keys: no clash with another driver's
        # the campaign goes to the cluster once, as a task rather than scattered data: a
        # worker lost with the only copy, the scheduler computes it again (scattered data it
        # could not, and would cancel the chunks that need it)
        spec = client.submit(_value, campaign, key=f'fts-campaign-{token}', pure=False)
        futures = {}
        for chunk in chunks:
            future = client.submit(task, spec, chunk.runs, key=f'fts-{chunk.key}-{token}',
                                   retries=self.retries, pure=False)
            futures[future.key] = (future, chunk)
        try:
            for future in as_completed([f for f, _ in futures.values()], loop=client.loop):
                chunk = futures[future.key][1]
                try:
                    rows = future.result()
                except Exception as exc:
                    raise EngineError(f'{chunk.key}: {type(exc).__name__}: {exc}') from exc
                on_chunk(chunk, _check_rows(chunk, rows))
                future.release()
        except BaseException:
            client.cancel([f for f, _ in futures.values()])
            raise
        finally:
            try:
                self.workers = max(self.workers, self._slots())
            except Exception:  # the scheduler is gone: keep the count seen at the start
                pass
