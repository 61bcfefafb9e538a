"""fts-campaign on a real Dask cluster on this machine: a worker killed mid-chunk loses nothing.

The test starts ``dask scheduler`` and two ``dask worker`` processes (one thread each, no nanny,
so a killed worker stays dead), all bound to 127.0.0.1 with the dashboard off, flies a small
campaign through ``--scheduler``, kills one worker while it flies a chunk, and compares the
rows with the local engine's. Every process it started is stopped in a ``finally``.

It is not marked ``live`` (no DDS, no deadline but its generous one): it runs in the fast tier,
before test_campaign_kernel.py, and its local compiled run compiles the kernel into numba's cache
that the rest of the tier then loads (one cold compile in a session, not one per tier).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import ROOT
from test_campaign_engine import assert_same_rows, short_spec

DEADLINE_S = 120.0  # a hang guard for each step, not a speed limit
#: the first compiled run compiles the kernel: over a minute of CPU, several minutes of wall time
#: for the fast tier's nice 19 beside the live tier on a loaded host
COMPILE_DEADLINE_S = 900.0
LIMIT = 12  # three chunks for two workers: the first done takes the third
DASK = str(Path(sys.executable).parent / 'dask')


def _wait(predicate, what: str, procs=()):
    deadline = time.monotonic() + DEADLINE_S
    while True:
        value = predicate()
        if value:
            return value
        for proc in procs:
            if proc.poll() is not None:
                _, err = proc.communicate()
                raise AssertionError(f'{what}: {proc.args} ended early:\n{err}')
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        time.sleep(0.05)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=30)


def _campaign(spec: str, out: Path, *args: str, compiled: bool = False) -> subprocess.Popen:
    """fts-campaign on ``spec``; the scalar kernel unless ``compiled`` (its slower chunks give
    the kill time to land mid-chunk)."""
    kernel = () if compiled else ('--scalar',)
    return subprocess.Popen([sys.executable, '-m', 'fts_aerial.campaign.cli', spec, '--out',
                             str(out), '--limit', str(LIMIT), '--quiet', *args, *kernel],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_dask_rows_equal_local_rows_with_a_worker_killed_mid_chunk(tmp_path):
    pytest.importorskip('distributed')
    from distributed import Client

    from fts_aerial.campaign.store import read_rows
    procs: list[subprocess.Popen] = []
    client = None
    logs = tmp_path / 'logs'
    logs.mkdir()
    try:
        # the local reference, flown alongside the cluster's start-up
        spec = short_spec(tmp_path)
        local = _campaign(spec, tmp_path / 'local', '--workers', '1')
        procs.append(local)
        scheduler_file = tmp_path / 'scheduler.json'
        procs.append(subprocess.Popen(
            [DASK, 'scheduler', '--host', '127.0.0.1', '--port', '0', '--no-dashboard',
             '--scheduler-file', str(scheduler_file)],
            stdout=subprocess.DEVNULL, stderr=open(logs / 'scheduler.log', 'w')))
        _wait(lambda: scheduler_file.exists() and scheduler_file.stat().st_size > 0,
              'the scheduler file', procs[1:])
        address = json.loads(scheduler_file.read_text())['address']
        assert address.startswith('tcp://127.0.0.1:')
        workers = {}
        for name in ('w1', 'w2'):
            worker = subprocess.Popen(
                [DASK, 'worker', address, '--host', '127.0.0.1', '--no-dashboard',
                 '--nthreads', '1', '--no-nanny', '--name', name,
                 '--local-directory', str(tmp_path / name)],
                stdout=subprocess.DEVNULL, stderr=open(logs / f'{name}.log', 'w'))
            procs.append(worker)
            workers[name] = worker
        client = Client(address, timeout=DEADLINE_S, set_as_default=False)
        client.wait_for_workers(2, timeout=DEADLINE_S)
        by_name = {w['name']: addr for addr, w in client.scheduler_info()['workers'].items()}
        assert all(addr.startswith('tcp://127.0.0.1:') for addr in by_name.values())

        out = tmp_path / 'dask'
        flying = _campaign(spec, out, '--scheduler', address)
        procs.append(flying)

        def busy_worker():
            """A worker flying a chunk, once a first chunk is saved (None before)."""
            if not list((out / 'chunks').glob('[0-9]*.parquet')) if out.exists() else True:
                return None
            for name, addr in by_name.items():
                busy = client.processing().get(addr, ())
                if any(str(key).startswith('fts-chunk-') for key in busy):
                    return name
            return None

        victim = _wait(busy_worker, 'a worker flying a chunk after a first chunk was saved',
                       [flying])
        os.kill(workers[victim].pid, signal.SIGKILL)
        _, stderr = flying.communicate(timeout=DEADLINE_S)
        assert flying.returncode == 0, stderr
        assert workers[victim].wait(timeout=30) == -signal.SIGKILL
        _, local_err = local.communicate(timeout=DEADLINE_S)
        assert local.returncode == 0, local_err

        rows = read_rows(out / 'runs.parquet')
        assert_same_rows(rows, read_rows(tmp_path / 'local' / 'runs.parquet'))
        ids = [row['run_id'] for p in sorted((out / 'chunks').glob('[0-9]*.parquet'))
               for row in read_rows(p)]
        assert sorted(ids) == sorted(row['run_id'] for row in rows)  # none twice
        summary = json.loads((out / 'summary.json').read_text())
        assert summary['engine'] == 'dask' and summary['runs'] == LIMIT
        assert summary['workers'] == 2

        # the compiled kernel on the cluster (the remaining worker) gives the local rows too;
        # the local run first: its driver compiles the kernel into numba's cache (a fresh
        # machine's first compile), which the Dask worker then loads
        for args in (('--workers', '1'), ('--scheduler', address)):
            name = 'local_compiled' if args[0] == '--workers' else 'dask_compiled'
            proc = _campaign(spec, tmp_path / name, *args, compiled=True)
            procs.append(proc)
            _, err = proc.communicate(timeout=COMPILE_DEADLINE_S)
            assert proc.returncode == 0, err
        assert_same_rows(read_rows(tmp_path / 'dask_compiled' / 'runs.parquet'),
                         read_rows(tmp_path / 'local_compiled' / 'runs.parquet'))
        summary = json.loads((tmp_path / 'dask_compiled' / 'summary.json').read_text())
        assert summary['engine'] == 'dask' and summary['kernel'] == 'compiled'
    finally:
        if client is not None:
            client.close()
        for proc in reversed(procs):
            _stop(proc)
