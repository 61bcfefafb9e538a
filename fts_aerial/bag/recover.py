"""Recover a bag: every message up to the last intact record, written as a finalised bag.

Each MCAP file of the bag is walked by :class:`fts_aerial.bag.scan.RecordWalk` (which says how
the last intact record is found and what is dropped) and its records are written again, in file
order, by the ``mcap`` library's writer: the same Header profile and library, the same schemas,
channels (with their metadata: rosbag2's ``offered_qos_profiles``), messages (log_time,
publish_time, sequence and bytes unchanged), metadata records and attachments. The writer adds
what the killed one never wrote: zstd chunks with CRCs, message indexes, chunk indexes,
statistics, summary offsets and the footer. The ``rosbag2`` metadata record is written anew
from what was recovered (a finalised source's old one is replaced), and so is
``metadata.yaml``: the output is a rosbag2 bag directory ``OUT/`` with ``OUT/metadata.yaml`` and
``OUT/<OUT name>_<i>.mcap``.

Schema and channel ids are those of the new file; a writer that numbers them 1, 2, ... in the
order they first appear (rosbag2, the ``mcap`` library and so :class:`BagWriter`) gets its own
ids back. The output is built in a hidden directory beside ``OUT``, read back through its
summary, and only then renamed to ``OUT``: an interrupted recovery leaves no ``OUT``.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import yaml
from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from fts_aerial.bag.errors import BagError
from fts_aerial.bag.info import HASH_KEY, QOS_KEY
from fts_aerial.bag.layout import (METADATA_FILE, FileCount, TopicCount, bag_files,
                                   rosbag2_metadata)
from fts_aerial.bag.scan import RecordWalk, WalkEnd

__all__ = ['FileRecovery', 'Recovery', 'default_out', 'recover']


@dataclass(frozen=True)
class FileRecovery:
    """One file: where from, where to, what was kept and what dropped."""

    source: Path
    out: Path
    messages: int
    topics: int
    dropped_bytes: int
    end: WalkEnd
    detail: str


@dataclass(frozen=True)
class Recovery:
    """A recovered bag."""

    source: Path
    out: Path
    files: tuple[FileRecovery, ...]

    @property
    def messages(self) -> int:
        """Messages written."""
        return sum(f.messages for f in self.files)

    @property
    def dropped_bytes(self) -> int:
        """Bytes after the last intact record, over all files."""
        return sum(f.dropped_bytes for f in self.files)


def default_out(bag: str | Path) -> Path:
    """``<BAG>_recovered`` beside the bag (``run.mcap`` -> ``run_recovered``)."""
    bag = Path(bag)
    stem = bag.stem if bag.is_file() and bag.suffix == '.mcap' else bag.name
    return bag.parent / f'{stem}_recovered'


@dataclass
class _Topic:
    channel: Channel
    type_name: str
    count: int = 0


class _Copy:
    """Copies the intact records of one walk into one new MCAP file."""

    def __init__(self, stream: IO[bytes], chunk_size: int) -> None:
        self.stream = stream
        self.chunk_size = chunk_size
        self.writer: Writer | None = None
        self.schemas: dict[int, int] = {}  # old id -> new id
        self.schema_names: dict[int, str] = {}
        self.channels: dict[int, int] = {}
        self.topics: dict[int, _Topic] = {}  # new channel id -> topic
        self.first_ns: int | None = None
        self.last_ns: int | None = None
        self.messages = 0

    def _w(self, path: Path) -> Writer:
        if self.writer is None:
            raise BagError(str(path), 'a record comes before the MCAP header')
        return self.writer

    def add(self, path: Path, record: Any) -> None:
        if isinstance(record, Header):
            self.writer = Writer(self.stream, chunk_size=self.chunk_size,
                                 compression=CompressionType.ZSTD, enable_crcs=True)
            self.writer.start(profile=record.profile, library=record.library)
        elif isinstance(record, Message):
            cid = self.channels.get(record.channel_id)
            if cid is None:
                raise BagError(str(path), f'a message of channel {record.channel_id} comes '
                               'before that channel')
            self._w(path).add_message(channel_id=cid, log_time=record.log_time,
                                      data=record.data, publish_time=record.publish_time,
                                      sequence=record.sequence)
            self.topics[cid].count += 1
            self.messages += 1
            t = record.log_time
            self.first_ns = t if self.first_ns is None else min(self.first_ns, t)
            self.last_ns = t if self.last_ns is None else max(self.last_ns, t)
        elif isinstance(record, Schema):
            if record.id not in self.schemas:  # writers may repeat it in every chunk
                self.schemas[record.id] = self._w(path).register_schema(
                    name=record.name, encoding=record.encoding, data=record.data)
                self.schema_names[record.id] = record.name
        elif isinstance(record, Channel):
            if record.id in self.channels:
                return
            if record.schema_id and record.schema_id not in self.schemas:
                raise BagError(str(path), f'channel {record.topic} names schema '
                               f'{record.schema_id}, which comes nowhere before it')
            cid = self._w(path).register_channel(
                topic=record.topic, message_encoding=record.message_encoding,
                schema_id=self.schemas.get(record.schema_id, 0),
                metadata=dict(record.metadata))
            self.channels[record.id] = cid
            self.topics[cid] = _Topic(record, self.schema_names.get(record.schema_id, ''))
        elif isinstance(record, Metadata):
            if record.name != 'rosbag2':  # rewritten from what is recovered
                self._w(path).add_metadata(record.name, dict(record.metadata))
        elif isinstance(record, Attachment):
            self._w(path).add_attachment(create_time=record.create_time,
                                         log_time=record.log_time, name=record.name,
                                         media_type=record.media_type, data=record.data)

    def counts(self) -> list[TopicCount]:
        return [TopicCount(t.channel.topic, t.type_name, t.channel.message_encoding,
                           t.channel.metadata.get(QOS_KEY, ''),
                           t.channel.metadata.get(HASH_KEY, ''), t.count)
                for _, t in sorted(self.topics.items())]

    def file_count(self, name: str) -> FileCount:
        start = self.first_ns or 0
        return FileCount(name, start, (self.last_ns - start) if self.last_ns is not None else 0,
                         self.messages)


def _merge(topics: list[TopicCount]) -> list[TopicCount]:
    """One entry per topic over the files (counts summed), in order of first appearance."""
    out: dict[str, TopicCount] = {}
    for t in topics:
        if t.name in out:
            old = out[t.name]
            out[t.name] = TopicCount(old.name, old.type_name, old.serialization_format,
                                     old.offered_qos_profiles, old.type_description_hash,
                                     old.count + t.count)
        else:
            out[t.name] = t
    return list(out.values())


def _check(path: Path, messages: int) -> None:
    """Read the new file back through its summary: the statistics count what was written."""
    from mcap.reader import make_reader
    try:
        with open(path, 'rb') as f:
            summary = make_reader(f).get_summary()
    except Exception as exc:  # noqa: BLE001
        raise BagError(str(path), f'the recovered file does not read back: {exc}') from exc
    if summary is None or summary.statistics is None or \
            summary.statistics.message_count != messages:
        raise BagError(str(path), 'the recovered file does not count what was written')


def recover(bag: str | Path, out: str | Path | None = None, *,
            chunk_size: int = 1 << 20) -> Recovery:
    """Write every intact message of ``bag`` into the new bag directory ``out``.

    ``out`` defaults to :func:`default_out`; it must not exist (BagError).
    """
    files = bag_files(bag)
    out = default_out(bag) if out is None else Path(out)
    if out.exists() or out.is_symlink():
        raise BagError(str(out), 'already exists; name another output with -o')
    if not out.parent.is_dir():
        raise BagError(str(out), f'cannot create: {out.parent} is not a directory')
    tmp = out.parent / f'.{out.name}.partial-{os.getpid()}'
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        tmp.mkdir()
    except OSError as exc:
        raise BagError(str(out), f'cannot create: {exc.strerror}') from exc
    try:
        results, file_counts, topics = [], [], []
        for k, src in enumerate(files.files):
            name = f'{out.name}_{k}.mcap'
            walk = RecordWalk(src)
            with open(tmp / name, 'wb') as stream:
                copy = _Copy(stream, chunk_size)
                for record in walk:
                    copy.add(src, record)
                if walk.header is None or copy.writer is None:
                    raise BagError(str(src), f'no intact MCAP header ({walk.detail})')
                assert walk.end is not None
                custom = {'recovered_from': src.name,
                          'dropped_bytes': str(walk.dropped_bytes)}
                meta = rosbag2_metadata([copy.file_count(name)], copy.counts(),
                                        custom_data=custom)
                copy.writer.add_metadata('rosbag2', {
                    'serialized_metadata': yaml.safe_dump(meta, sort_keys=False)})
                copy.writer.finish()
            _check(tmp / name, copy.messages)
            file_counts.append(copy.file_count(name))
            topics += copy.counts()
            results.append(FileRecovery(src, out / name, copy.messages, len(copy.topics),
                                        walk.dropped_bytes, walk.end, walk.detail))
        custom = {'recovered_from': ', '.join(f.name for f in files.files),
                  'dropped_bytes': str(sum(r.dropped_bytes for r in results))}
        meta = rosbag2_metadata(file_counts, _merge(topics), custom_data=custom)
        (tmp / METADATA_FILE).write_text(yaml.safe_dump(meta, sort_keys=False))
        if out.exists():
            raise BagError(str(out), 'appeared while recovering; name another output with -o')
        os.rename(tmp, out)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise BagError(str(out), f'cannot write: {exc.strerror or exc}') from exc
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return Recovery(files.path, out, tuple(results))
