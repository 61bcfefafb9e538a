"""What is in a bag, as ``ros2 bag info`` prints it: files, size, times, counts, topics, QoS.

A finalised file is described from its summary: the Statistics record (message counts,
first and last log_time), the channels and schemas, and the MessageIndex records the chunk
indexes point to (each topic's first and last log_time, for its rate) -- nothing is
decompressed. A file without a summary (its writer was killed) is walked record by record up
to its last intact record (:class:`fts_aerial.bag.scan.RecordWalk`) and counted on the way.

Rate of a topic = (count - 1) / (last log_time - first log_time) [Hz], over the topic's own
span (a topic that starts late is not diluted by the bag's duration); none below 2 messages.
"""

from __future__ import annotations

import io
import time
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

from mcap.records import Channel, Message, MessageIndex, Metadata, Schema

from fts_aerial.bag.errors import BagError
from fts_aerial.bag.layout import bag_files, qos_profiles, qos_summary
from fts_aerial.bag.scan import RecordWalk, WalkEnd, ExactStream, is_finalised
from fts_aerial.core.timing import NS

__all__ = ['BagInfo', 'ChannelCount', 'FileInfo', 'TopicInfo', 'Counted', 'bag_info', 'file_info',
           'format_info', 'iso_utc']

QOS_KEY = 'offered_qos_profiles'  #: channel metadata key of rosbag2's offered QoS (YAML text)
HASH_KEY = 'topic_type_hash'  #: channel metadata key of rosbag2's type description hash


class Counted(StrEnum):
    """Where a file's counts come from."""

    SUMMARY = 'summary'
    SCAN = 'scan'


@dataclass
class ChannelCount:
    """One channel of one file: topic, type, encoding, metadata, count, first/last [ns]."""

    topic: str
    type_name: str
    encoding: str
    metadata: dict[str, str]
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None

    def seen(self, first_ns: int, last_ns: int, count: int = 1) -> None:
        """Count ``count`` messages logged from ``first_ns`` to ``last_ns``."""
        self.count += count
        self.first_ns = first_ns if self.first_ns is None else min(self.first_ns, first_ns)
        self.last_ns = last_ns if self.last_ns is None else max(self.last_ns, last_ns)


@dataclass(frozen=True)
class TopicInfo:
    """One topic: type, count, first/last log_time [ns], serialization and offered QoS."""

    name: str
    type_name: str
    count: int
    serialization_format: str
    offered_qos_profiles: str
    qos: tuple[dict[str, Any], ...]
    type_description_hash: str
    first_ns: int | None
    last_ns: int | None

    @property
    def rate_hz(self) -> float | None:
        """(count - 1) / (last - first) [Hz]; None below 2 messages or over no time."""
        if self.count < 2 or self.first_ns is None or self.last_ns is None \
                or self.last_ns <= self.first_ns:
            return None
        return (self.count - 1) * NS / (self.last_ns - self.first_ns)


@dataclass(frozen=True)
class FileInfo:
    """One MCAP file of the bag."""

    path: Path
    size_bytes: int
    finalised: bool
    counted: Counted
    profile: str
    library: str
    message_count: int
    start_ns: int | None
    end_ns: int | None
    dropped_bytes: int = 0
    end_detail: str = ''
    channels: tuple[ChannelCount, ...] = field(default=(), repr=False)
    ros_distro: str | None = None


@dataclass(frozen=True)
class BagInfo:
    """A bag: its files and its topics merged over them."""

    path: Path
    files: tuple[FileInfo, ...]
    topics: tuple[TopicInfo, ...]
    ros_distro: str | None

    @property
    def size_bytes(self) -> int:
        """Bytes of all files."""
        return sum(f.size_bytes for f in self.files)

    @property
    def message_count(self) -> int:
        """Messages of all files."""
        return sum(f.message_count for f in self.files)

    @property
    def start_ns(self) -> int | None:
        """First log_time [ns]."""
        return min((f.start_ns for f in self.files if f.start_ns is not None), default=None)

    @property
    def end_ns(self) -> int | None:
        """Last log_time [ns]."""
        return max((f.end_ns for f in self.files if f.end_ns is not None), default=None)

    @property
    def duration_ns(self) -> int:
        """Last - first log_time [ns] (0 without messages), as rosbag2's ``duration``."""
        start, end = self.start_ns, self.end_ns
        return 0 if start is None or end is None else end - start

    @property
    def torn(self) -> bool:
        """Whether a file has no summary section (its writer did not finish it)."""
        return any(not f.finalised for f in self.files)

    @property
    def state(self) -> str:
        """One line: finalised, or torn and how it was counted."""
        if not self.torn:
            how = 'from the summary' if all(f.counted == Counted.SUMMARY for f in self.files) \
                else 'by scanning'
            return f'finalised; counted {how}'
        dropped = sum(f.dropped_bytes for f in self.files)
        return (f'torn: no summary section; counted by scanning '
                f'({dropped} bytes after the last intact record)')

    def as_dict(self) -> dict[str, Any]:
        """The same as :func:`format_info` prints, JSON-ready."""
        def stamp(ns: int | None) -> dict[str, Any] | None:
            return None if ns is None else {'ns': ns, 'iso': iso_utc(ns)}
        return {
            'path': str(self.path),
            'files': [{'path': str(f.path), 'size_bytes': f.size_bytes,
                       'finalised': f.finalised, 'counted': f.counted.value,
                       'profile': f.profile, 'library': f.library,
                       'message_count': f.message_count, 'start': stamp(f.start_ns),
                       'end': stamp(f.end_ns), 'dropped_bytes': f.dropped_bytes,
                       'end_detail': f.end_detail} for f in self.files],
            'size_bytes': self.size_bytes,
            'storage_id': 'mcap',
            'ros_distro': self.ros_distro,
            'torn': self.torn,
            'state': self.state,
            'duration_ns': self.duration_ns,
            'start': stamp(self.start_ns),
            'end': stamp(self.end_ns),
            'message_count': self.message_count,
            'topics': [{'name': t.name, 'type': t.type_name, 'count': t.count,
                        'rate_hz': t.rate_hz, 'serialization_format': t.serialization_format,
                        'qos': [dict(q) for q in t.qos],
                        'offered_qos_profiles': t.offered_qos_profiles,
                        'type_description_hash': t.type_description_hash,
                        'first': stamp(t.first_ns), 'last': stamp(t.last_ns)}
                       for t in self.topics],
        }


def iso_utc(ns: int) -> str:
    """``2025-01-02T03:04:05.123456789Z`` of a time since the epoch [ns]."""
    seconds, frac = divmod(int(ns), NS)
    return time.strftime('%Y-%m-%dT%H:%M:%S', time.gmtime(seconds)) + f'.{frac:09d}Z'


def _distro(records: list[Metadata]) -> str | None:
    import yaml
    for record in records:
        if record.name == 'rosbag2' and 'serialized_metadata' in record.metadata:
            try:
                info = yaml.safe_load(record.metadata['serialized_metadata'])
                distro = info['rosbag2_bagfile_information'].get('ros_distro')
            except (yaml.YAMLError, KeyError, TypeError, AttributeError):
                return None
            return str(distro) if distro else None
    return None


def _from_summary(path: Path, size: int) -> FileInfo | None:
    """A finalised file from its summary; None if the summary lacks what is needed."""
    from mcap.reader import make_reader
    with open(path, 'rb') as f:
        reader = make_reader(f)
        try:
            header = reader.get_header()
            summary = reader.get_summary()
        except Exception:  # noqa: BLE001 -- a bad summary: count by scanning instead
            return None
        if summary is None or summary.statistics is None:
            return None
        stats = summary.statistics
        if stats.message_count and (not summary.chunk_indexes or any(
                not ci.message_index_offsets for ci in summary.chunk_indexes)):
            return None  # no message indexes to take the topics' spans from
        names = {sid: schema.name for sid, schema in summary.schemas.items()}
        channels = {cid: ChannelCount(ch.topic, names.get(ch.schema_id, ''),
                                      ch.message_encoding, dict(ch.metadata))
                    for cid, ch in summary.channels.items()}
        try:
            for ci in summary.chunk_indexes:
                for cid, offset in ci.message_index_offsets.items():
                    f.seek(offset)
                    frame = f.read(9)
                    content = f.read(int.from_bytes(frame[1:9], 'little'))
                    index = MessageIndex.read(ExactStream(io.BytesIO(content)))
                    if index.channel_id != cid or cid not in channels:
                        return None
                    if index.records:
                        stamps = [t for t, _ in index.records]
                        channels[cid].seen(min(stamps), max(stamps), len(stamps))
            distro = _distro(list(reader.iter_metadata()))
        except Exception:  # noqa: BLE001 -- a bad index: count by scanning instead
            return None
    if sum(ch.count for ch in channels.values()) != stats.message_count:
        return None
    return FileInfo(path, size, True, Counted.SUMMARY, header.profile, header.library,
                    stats.message_count,
                    stats.message_start_time if stats.message_count else None,
                    stats.message_end_time if stats.message_count else None,
                    channels=tuple(channels.values()), ros_distro=distro)


def _from_scan(path: Path, finalised: bool) -> FileInfo:
    """A file walked record by record up to its last intact record."""
    walk = RecordWalk(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, ChannelCount] = {}
    metadata: list[Metadata] = []
    for record in walk:
        if isinstance(record, Message):
            ch = channels.get(record.channel_id)
            if ch is None:
                raise BagError(str(path), f'a message of channel {record.channel_id} comes '
                               'before that channel')
            ch.seen(record.log_time, record.log_time)
        elif isinstance(record, Schema):
            schemas.setdefault(record.id, record)
        elif isinstance(record, Channel) and record.id not in channels:
            schema = schemas.get(record.schema_id)
            channels[record.id] = ChannelCount(record.topic, schema.name if schema else '',
                                               record.message_encoding, dict(record.metadata))
        elif isinstance(record, Metadata):
            metadata.append(record)
    if walk.header is None:
        raise BagError(str(path), f'no intact MCAP header ({walk.detail})')
    counted = [ch for ch in channels.values() if ch.count]
    return FileInfo(path, walk.size, finalised, Counted.SCAN, walk.header.profile,
                    walk.header.library, sum(ch.count for ch in counted),
                    min((ch.first_ns for ch in counted if ch.first_ns is not None),
                        default=None),
                    max((ch.last_ns for ch in counted if ch.last_ns is not None), default=None),
                    dropped_bytes=0 if finalised else walk.dropped_bytes,
                    end_detail='' if walk.end == WalkEnd.DATA_END else walk.detail,
                    channels=tuple(channels.values()), ros_distro=_distro(metadata))


def file_info(path: str | Path) -> FileInfo:
    """One MCAP file: from its summary when finalised, else by walking it."""
    path = Path(path)
    finalised = is_finalised(path)
    if finalised:
        info = _from_summary(path, path.stat().st_size)
        if info is not None:
            return info
    return _from_scan(path, finalised)


def bag_info(path: str | Path) -> BagInfo:
    """The bag ``path`` (an .mcap file or a bag directory): its files and topics."""
    bag = bag_files(path)
    files = tuple(file_info(f) for f in bag.files)
    yaml_topics: dict[str, dict[str, Any]] = {}
    if bag.metadata is not None:
        for entry in bag.metadata.get('topics_with_message_count') or []:
            meta = entry.get('topic_metadata') if isinstance(entry, dict) else None
            if isinstance(meta, dict) and 'name' in meta:
                yaml_topics[str(meta['name'])] = meta
    merged: dict[str, ChannelCount] = {}
    for f in files:
        for ch in f.channels:
            if ch.topic not in merged:
                merged[ch.topic] = ChannelCount(ch.topic, ch.type_name, ch.encoding,
                                                dict(ch.metadata))
            if ch.count:
                assert ch.first_ns is not None and ch.last_ns is not None
                merged[ch.topic].seen(ch.first_ns, ch.last_ns, ch.count)
    topics = []
    for name in sorted(merged):
        ch = merged[name]
        from_yaml = yaml_topics.get(name, {})
        qos_text = ch.metadata.get(QOS_KEY, from_yaml.get(QOS_KEY, ''))
        if not isinstance(qos_text, str):  # a metadata.yaml may hold the list itself
            import yaml
            qos_text = yaml.safe_dump(qos_text, sort_keys=False)
        try:
            qos = tuple(qos_profiles(qos_text))
        except ValueError as exc:
            raise BagError(str(bag.path), f'{name}: {exc}') from exc
        topics.append(TopicInfo(
            name, ch.type_name, ch.count, ch.encoding, qos_text, qos,
            str(ch.metadata.get(HASH_KEY, from_yaml.get('type_description_hash', ''))),
            ch.first_ns, ch.last_ns))
    distro = (bag.metadata or {}).get('ros_distro') or next(
        (f.ros_distro for f in files if f.ros_distro), None)
    return BagInfo(bag.path, files, tuple(topics), distro)


def _size(n: int) -> str:
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if n < 1024 or unit == 'GiB':
            return f'{n:.1f} {unit}' if unit != 'B' else f'{n} B'
        n /= 1024  # type: ignore[assignment]
    raise AssertionError  # unreachable


def format_info(info: BagInfo) -> str:
    """The text of ``fts-bag info``: ``ros2 bag info``'s lines, plus the state and rates."""
    def stamp(ns: int | None) -> str:
        return 'n/a' if ns is None else f'{iso_utc(ns)} ({ns} ns)'
    lines = []
    for k, f in enumerate(info.files):
        state = 'finalised' if f.finalised else \
            f'torn, {f.dropped_bytes} bytes after the last intact record'
        lines.append(f'{"Files:" if k == 0 else "":<19}{f.path.name} ({state})')
    profiles = sorted({f.profile for f in info.files})
    lines += [
        f'{"Bag size:":<19}{_size(info.size_bytes)} ({info.size_bytes} bytes)',
        f'{"Storage id:":<19}mcap (profile {", ".join(profiles)})',
        f'{"ROS Distro:":<19}{info.ros_distro or "unknown"}',
        f'{"State:":<19}{info.state}',
        f'{"Duration:":<19}{info.duration_ns / NS:.9f} s ({info.duration_ns} ns)',
        f'{"Start:":<19}{stamp(info.start_ns)}',
        f'{"End:":<19}{stamp(info.end_ns)}',
        f'{"Messages:":<19}{info.message_count}',
    ]
    if not info.topics:
        lines.append(f'{"Topic information:":<19}none')
    for k, t in enumerate(info.topics):
        rate = 'n/a' if t.rate_hz is None else f'{t.rate_hz:.4g} Hz'
        lines.append(f'{"Topic information:" if k == 0 else "":<19}Topic: {t.name} | '
                     f'Type: {t.type_name} | Count: {t.count} | Rate: {rate} | '
                     f'Serialization Format: {t.serialization_format} | '
                     f'QoS: {qos_summary(t.qos)}')
    return '\n'.join(lines)
