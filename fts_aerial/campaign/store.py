"""The result store of a campaign: one folder, written chunk by chunk, atomically.

Layout of ``DIR``::

    campaign.json      which campaign the folder holds (name, fingerprint of its spec, chunk size)
    chunks/*.parquet   one file per finished chunk, named by the run indices it holds
    runs.parquet       at the end: every row, in run index order
    summary.json, *.png

Every file is written to a temporary name in its own folder, flushed to disk and then renamed
over its final name (``os.replace``), so a kill at any instant leaves either the whole file or
none of it. A resume reads the chunks present, ignores (and removes) temporary or torn files
and computes only the runs missing, so no row is lost or written twice. Only the campaign's
driver writes here; the tasks that fly the runs write nothing (docs/design.md section 2).

A chunk file's Parquet metadata carries the spec's fingerprint, the id of the session that
wrote it and the driver's elapsed wall time [s] at that moment: the wall time of a campaign
flown over several sessions (a kill, then ``--resume``) is the sum, over sessions, of the
latest elapsed time each of them saved.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
import math
import os
import time
import uuid
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

__all__ = ['StoreError', 'ResultStore', 'fingerprint', 'CHUNK_RUNS', 'read_rows',
           'write_json_atomic']

#: runs per chunk of a new campaign folder (kept in campaign.json, so a resume keeps it)
CHUNK_RUNS = 4
#: version of the folder layout, in campaign.json
FORMAT = 1

_META_FINGERPRINT = b'fts.fingerprint'
_META_SESSION = b'fts.session'
_META_ELAPSED = b'fts.elapsed_s'
_TMP_PREFIX = '.tmp-'


class StoreError(RuntimeError):
    """The result folder cannot be used; the message names the folder and the reason."""

    def __init__(self, path: str | Path, why: str) -> None:
        self.path = str(path)
        self.why = why
        super().__init__(f'{path}: {why}')


# --------------------------------------------------------------------------------------------
# the spec's fingerprint


def _canonical(value: Any) -> Any:
    """A JSON-able, order-independent image of ``value`` for hashing.

    Fields that only say where something was read from (``source``, ``*_file``) are left out:
    the same campaign read from the repository or from an installed share/ folder is the same
    campaign.
    """
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {'__type__': type(value).__name__,
                **{f.name: _canonical(getattr(value, f.name)) for f in dataclasses.fields(value)
                   if f.name != 'source' and not f.name.endswith('_file')}}
    if isinstance(value, enum.Enum):
        return _canonical(value.value)
    if isinstance(value, Mapping):
        return {str(k): _canonical(v) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))
                if str(k) != 'source' and not str(k).endswith('_file')}
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return repr(float(value))  # exact, and NaN/inf stay JSON-able
    if isinstance(value, Path):
        return str(value)
    tolist = getattr(value, 'tolist', None)  # numpy scalars and arrays
    if callable(tolist):
        return _canonical(tolist())
    text = repr(value)
    return type(value).__name__ if ' at 0x' in text else text


def fingerprint(campaign: Any) -> str:
    """SHA-256 (hex) of the campaign's spec: equal exactly for the same spec.

    The campaign's own ``fingerprint()`` if it has one (what its rows depend on), else the
    hash of its canonical form.
    """
    own = getattr(campaign, 'fingerprint', None)
    if callable(own):
        return str(own())
    blob = json.dumps(_canonical(campaign), sort_keys=True, separators=(',', ':'))
    return hashlib.sha256(blob.encode()).hexdigest()


# --------------------------------------------------------------------------------------------
# atomic files


def _write_atomic(path: Path, write: Any) -> Path:
    """Call ``write(binary file)`` on a temporary file beside ``path``, then rename it over."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f'{_TMP_PREFIX}{uuid.uuid4().hex}-{path.name}')
    try:
        with open(tmp, 'wb') as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Mapping):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def write_json_atomic(path: str | Path, data: Any) -> Path:
    """Write ``data`` as indented JSON (NaN and inf as null), atomically."""
    text = json.dumps(_json_safe(data), indent=2, allow_nan=False) + '\n'
    return _write_atomic(Path(path), lambda fh: fh.write(text.encode()))


def _table(rows: Sequence[Mapping[str, Any]], columns: Sequence[str],
           metadata: Mapping[bytes, bytes] | None = None) -> Any:
    import pyarrow as pa
    table = pa.table({key: [row[key] for row in rows] for key in columns})
    return table.replace_schema_metadata(dict(metadata or {}))


def _write_parquet(path: Path, table: Any) -> Path:
    import pyarrow.parquet as pq
    return _write_atomic(path, lambda fh: pq.write_table(table, fh))


def read_rows(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a Parquet file (``runs.parquet`` or a chunk), as dicts in column order."""
    import pyarrow.parquet as pq
    return pq.read_table(path).to_pylist()


# --------------------------------------------------------------------------------------------
# the store


class ResultStore:
    """The result folder of one campaign.

    The constructor only names the folder; :meth:`open` checks or creates it and reads the
    chunks already there.

    Args:
        directory: the output folder ``DIR``.
    """

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)
        self.chunk_dir = self.directory / 'chunks'
        self.chunk_runs = CHUNK_RUNS
        self.fingerprint = ''
        self.columns: tuple[str, ...] = ()
        self.session = uuid.uuid4().hex
        self.ignored: list[str] = []  # temporary or torn files removed by open()
        self._rows: dict[str, dict[str, Any]] = {}
        self._run_index: dict[str, int] = {}
        self._sessions: dict[str, float] = {}  # other sessions: latest elapsed wall time [s]
        self._started = 0.0
        self._opened = False

    # ---- opening

    def open(self, campaign: Any, *, columns: Sequence[str], resume: bool,
             chunk_runs: int = CHUNK_RUNS) -> 'ResultStore':
        """Take the folder for ``campaign``.

        A new folder groups ``chunk_runs`` runs a chunk; a resumed one keeps its own grouping.

        A new or empty folder is set up. A folder that already holds results is taken only
        with ``resume`` and only if it holds this same campaign (same fingerprint); its
        finished chunks are read. Raises :class:`StoreError` otherwise.
        """
        self.fingerprint = fingerprint(campaign)
        self.columns = tuple(columns)
        self._run_index = {run.run_id: run.index for run in campaign.runs}
        info_path = self.directory / 'campaign.json'
        if self.directory.exists() and not self.directory.is_dir():
            raise StoreError(self.directory, 'exists and is not a folder')
        if info_path.exists():
            info = self._read_info(info_path)
            if info.get('fingerprint') != self.fingerprint:
                held = info.get('name', '?')
                raise StoreError(self.directory, f"holds the results of another campaign "
                                 f"('{held}', another spec) than '{campaign.name}': "
                                 "choose another --out or remove the folder")
            if not resume and self._chunk_files():
                raise StoreError(self.directory, f"already holds results of '{campaign.name}': "
                                 '--resume continues them (or choose another --out)')
            self.chunk_runs = int(info.get('chunk_runs', CHUNK_RUNS))
        else:
            if self._chunk_files():
                raise StoreError(self.directory, 'holds chunks but no campaign.json: not a '
                                 'campaign folder of this version; choose another --out')
            self.chunk_runs = int(chunk_runs)
            write_json_atomic(info_path, {
                'format': FORMAT, 'name': campaign.name, 'source': str(campaign.source),
                'fingerprint': self.fingerprint, 'runs': len(campaign.runs),
                'chunk_runs': self.chunk_runs, 'columns': list(self.columns)})
        self.chunk_dir.mkdir(parents=True, exist_ok=True)
        self._load_chunks()
        self._started = time.perf_counter()
        self._opened = True
        return self

    def _read_info(self, path: Path) -> dict[str, Any]:
        try:
            info = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise StoreError(path, f'cannot read the campaign record: {exc}') from exc
        if not isinstance(info, dict) or info.get('format') != FORMAT:
            raise StoreError(path, f'not a campaign record of format {FORMAT}')
        return info

    def _chunk_files(self) -> list[Path]:
        if not self.chunk_dir.is_dir():
            return []
        return sorted(p for p in self.chunk_dir.iterdir() if p.suffix == '.parquet'
                      and not p.name.startswith(_TMP_PREFIX))

    def _load_chunks(self) -> None:
        import pyarrow.parquet as pq
        for tmp in sorted(self.chunk_dir.glob(f'{_TMP_PREFIX}*')):
            self.ignored.append(tmp.name)  # a write cut short by a kill
            tmp.unlink()
        for path in self._chunk_files():
            try:
                table = pq.read_table(path)
                rows = table.to_pylist()
            except Exception:  # a torn or foreign file: its runs are computed again
                self.ignored.append(path.name)
                path.unlink()
                continue
            meta = table.schema.metadata or {}
            if meta.get(_META_FINGERPRINT, b'').decode() != self.fingerprint:
                raise StoreError(path, 'a chunk of another campaign: remove it or the folder')
            for row in rows:
                if row.get('run_id') not in self._run_index:
                    raise StoreError(path, f"row {row.get('run_id')!r} is no run of this "
                                     'campaign')
                self._rows.setdefault(row['run_id'], row)
            session = meta.get(_META_SESSION, b'').decode()
            elapsed = float(meta.get(_META_ELAPSED, b'0') or 0.0)
            self._sessions[session] = max(self._sessions.get(session, 0.0), elapsed)

    # ---- reading

    def completed(self) -> set[str]:
        """The run_ids whose rows are saved."""
        return set(self._rows)

    def rows(self, run_ids: Iterable[str] | None = None) -> list[dict[str, Any]]:
        """The saved rows (of ``run_ids`` only, if given), in run index order."""
        wanted = self._rows.keys() if run_ids is None else \
            [r for r in run_ids if r in self._rows]
        return [self._rows[r] for r in sorted(wanted, key=self._run_index.__getitem__)]

    def elapsed_s(self) -> float:
        """This session's wall time since :meth:`open` [s]."""
        return time.perf_counter() - self._started

    def wall_s(self) -> float:
        """Wall time of the campaign so far: earlier sessions' plus this one's [s]."""
        return sum(v for k, v in self._sessions.items() if k != self.session) + self.elapsed_s()

    # ---- writing

    def save_chunk(self, rows: Sequence[Mapping[str, Any]]) -> Path:
        """Persist the rows of one finished chunk (one file, atomically); returns its path."""
        if not self._opened:
            raise StoreError(self.directory, 'save_chunk before open')
        if not rows:
            raise StoreError(self.directory, 'an empty chunk')
        ids = [row['run_id'] for row in rows]
        unknown = [r for r in ids if r not in self._run_index]
        if unknown:
            raise StoreError(self.directory, f'rows of runs not in the campaign: {unknown[:3]}')
        again = [r for r in ids if r in self._rows]
        if again or len(set(ids)) != len(ids):
            raise StoreError(self.directory, f'rows saved twice: {(again or ids)[:3]}')
        indices = sorted(self._run_index[r] for r in ids)
        name = f'{indices[0]:07d}-{indices[-1]:07d}.parquet'
        meta = {_META_FINGERPRINT: self.fingerprint.encode(),
                _META_SESSION: self.session.encode(),
                _META_ELAPSED: repr(self.elapsed_s()).encode()}
        path = _write_parquet(self.chunk_dir / name, _table(rows, self.columns, meta))
        for row in rows:
            self._rows[row['run_id']] = dict(row)
        return path

    def write_runs(self, run_ids: Iterable[str] | None = None) -> Path:
        """Write ``runs.parquet``: every saved row (of ``run_ids``), in run index order."""
        rows = self.rows(run_ids)
        if not rows:
            raise StoreError(self.directory, 'no rows to write')
        table = _table(rows, self.columns, {_META_FINGERPRINT: self.fingerprint.encode()})
        return _write_parquet(self.directory / 'runs.parquet', table)
