"""MCAP writer in the layout rosbag2 itself writes.

Profile ``ros2``, ``ros2msg`` schemas with the full dependency text, ``cdr`` channels with
``offered_qos_profiles`` metadata, and the ``rosbag2`` metadata record (``serialized_metadata``)
written on close. Chunked, compressed (zstd), with CRCs. Messages are raw CDR bytes: nothing is
deserialised on the way in.

Timestamps are int nanoseconds: ``log_time`` = receive time, ``publish_time`` = send time.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import IO, Any

import yaml
from mcap.writer import CompressionType, Writer

from fts_aerial import __version__
from fts_aerial.bag.errors import BagError
from fts_aerial.bag.layout import FileCount, TopicCount, rosbag2_metadata
from fts_aerial.bag.schemas import message_definition
from fts_aerial.topics import QosSpec

__all__ = ['BagWriter', 'qos_yaml']

_MAX_DURATION = {'sec': 9223372036, 'nsec': 854775807}


def qos_yaml(qos: QosSpec) -> str:
    """``offered_qos_profiles`` text as rosbag2 (Jazzy) stores it for one publisher."""
    profile = {
        'history': 'keep_last',
        'depth': int(qos.depth),
        'reliability': qos.reliability.value,
        'durability': qos.durability.value,
        'deadline': dict(_MAX_DURATION),
        'lifespan': dict(_MAX_DURATION),
        'liveliness': 'automatic',
        'liveliness_lease_duration': dict(_MAX_DURATION),
        'avoid_ros_namespace_conventions': False,
    }
    return yaml.safe_dump([profile], sort_keys=False)


class BagWriter:
    """Writes one MCAP bag: ``with BagWriter(path) as bag`` (or :meth:`open` ... :meth:`close`).

    The constructor only checks the options; :meth:`open` creates the file.

    ``add_topic`` registers a topic (schema + channel) once; ``write`` appends raw CDR.
    ``flush`` closes the current chunk and pushes it to disk (a crash then loses at most what
    came after the last flush). ``close`` writes the ``rosbag2`` metadata and the summary.
    """

    def __init__(self, path: str | Path, *, chunk_size: int = 1 << 20,
                 compression: str = 'zstd') -> None:
        self.path = Path(path)
        self._chunk_size = chunk_size
        try:
            self._compression = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                                 'none': CompressionType.NONE}[compression]
        except KeyError:
            raise BagError(str(path), f'unknown compression {compression!r} '
                           '(zstd, lz4 or none)') from None
        self._stream: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._types: dict[str, str] = {}
        self._qos: dict[str, str] = {}
        self.counts: dict[str, int] = {}
        self._first_ns: int | None = None
        self._last_ns: int | None = None
        self._sequence: dict[str, int] = {}

    # lifecycle ----------------------------------------------------------------------------------
    def open(self) -> 'BagWriter':
        """Create the file and write the header."""
        if self._writer is not None:
            return self
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._stream = open(self.path, 'wb')
        except OSError as exc:
            raise BagError(str(self.path), f'cannot create bag: {exc.strerror}') from exc
        self._writer = Writer(self._stream, chunk_size=self._chunk_size,
                              compression=self._compression, enable_crcs=True)
        self._writer.start(profile='ros2', library=f'fts_aerial {__version__}')
        return self

    def __enter__(self) -> 'BagWriter':
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        """Whether the bag accepts messages."""
        return self._writer is not None

    def _w(self) -> Writer:
        if self._writer is None:
            raise BagError(str(self.path), 'bag is not open')
        return self._writer

    # content ----------------------------------------------------------------------------------
    def add_topic(self, name: str, type_name: str, qos: QosSpec | str) -> int:
        """Register ``name`` of ``type_name`` (e.g. ``nav_msgs/msg/Odometry``); returns its id."""
        if name in self._channels:
            if self._types[name] != type_name:
                raise BagError(str(self.path), f'topic {name} registered as {self._types[name]}, '
                               f'now offered as {type_name}')
            return self._channels[name]
        writer = self._w()
        if type_name not in self._schemas:
            self._schemas[type_name] = writer.register_schema(
                name=type_name, encoding='ros2msg',
                data=message_definition(type_name).encode())
        qos_text = qos if isinstance(qos, str) else qos_yaml(qos)
        cid = writer.register_channel(topic=name, message_encoding='cdr',
                                      schema_id=self._schemas[type_name],
                                      metadata={'offered_qos_profiles': qos_text})
        self._channels[name] = cid
        self._types[name] = type_name
        self._qos[name] = qos_text
        self.counts[name] = 0
        self._sequence[name] = 0
        return cid

    def write(self, name: str, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Append one raw CDR message of a registered topic."""
        if name not in self._channels:
            raise BagError(str(self.path), f'topic {name} was not registered')
        log_time_ns = int(log_time_ns)
        self._w().add_message(channel_id=self._channels[name], log_time=log_time_ns,
                              publish_time=int(publish_time_ns if publish_time_ns is not None
                                               else log_time_ns),
                              data=bytes(data), sequence=self._sequence[name])
        self._sequence[name] += 1
        self.counts[name] += 1
        if self._first_ns is None or log_time_ns < self._first_ns:
            self._first_ns = log_time_ns
        if self._last_ns is None or log_time_ns > self._last_ns:
            self._last_ns = log_time_ns

    def add_metadata(self, name: str, values: dict[str, Any]) -> None:
        """A metadata record; non-string values are stored as JSON."""
        self._w().add_metadata(name, {k: v if isinstance(v, str) else json.dumps(v)
                                      for k, v in values.items()})

    def flush(self) -> None:
        """Finish the chunk in progress and push it to the operating system."""
        if self._writer is not None:
            self._writer.flush()

    def close(self) -> None:
        """Write the ``rosbag2`` metadata record and the summary; close the file."""
        if self._writer is None:
            return
        self._writer.add_metadata('rosbag2', {'serialized_metadata': self._rosbag2_metadata()})
        self._writer.finish()
        assert self._stream is not None
        self._stream.close()
        self._writer = None
        self._stream = None

    def _rosbag2_metadata(self) -> str:
        start = self._first_ns or 0
        duration = (self._last_ns - start) if self._last_ns is not None else 0
        files = [FileCount(self.path.name, start, duration, sum(self.counts.values()))]
        topics = [TopicCount(name, self._types[name], 'cdr', self._qos[name], '',
                             self.counts[name]) for name in self._channels]
        return yaml.safe_dump(rosbag2_metadata(files, topics), sort_keys=False)
