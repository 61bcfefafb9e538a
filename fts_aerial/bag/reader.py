"""Read MCAP bags: topics, metadata and decoded messages.

Messages are decoded with the schema stored in the bag (``mcap_ros2``'s dynamic decoder), so a
bag can be read without the message packages it was written with.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Iterable, Iterator

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from fts_aerial.bag.errors import BagError

__all__ = ['BagReader', 'BagMessage']


@dataclass(frozen=True)
class BagMessage:
    """One message: topic, type, log/publish time [ns], raw CDR and the decoded object."""

    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    message: Any


@dataclass
class _Scan:
    """Everything readable from an unfinalised bag (no summary: the writer was killed)."""

    profile: str = ''
    schemas: dict[int, Any] = field(default_factory=dict)
    channels: dict[int, Any] = field(default_factory=dict)
    messages: list[Any] = field(default_factory=list)
    metadata: list[Any] = field(default_factory=list)
    truncated: bool = False

    @classmethod
    def read(cls, path: Path) -> '_Scan':
        """Read ``path`` record by record, up to its last complete record."""
        from mcap.records import Channel, Header, Message, Metadata, Schema
        from mcap.stream_reader import StreamReader
        scan = cls()
        with open(path, 'rb') as f:
            try:
                for record in StreamReader(f, skip_magic=False).records:
                    if isinstance(record, Header):
                        scan.profile = record.profile
                    elif isinstance(record, Schema):
                        scan.schemas[record.id] = record
                    elif isinstance(record, Channel):
                        scan.channels[record.id] = record
                    elif isinstance(record, Message):
                        scan.messages.append(record)
                    elif isinstance(record, Metadata):
                        scan.metadata.append(record)
            except Exception:  # noqa: BLE001 -- a torn last record ends the readable part
                scan.truncated = True
        scan.messages.sort(key=lambda m: m.log_time)
        return scan


class BagReader:
    """Reader of one bag: ``with BagReader(path) as bag: bag.messages(['/fts/cmd'])``.

    A bag whose writer was killed has no summary: it is then read record by record up to the
    last complete chunk (:attr:`finalised` is False).

    ``path`` is an MCAP file or a bag directory of one MCAP file (rosbag2's layout, as
    ``fts-bag recover`` writes: :func:`fts_aerial.bag.layout.bag_files`); :attr:`file` is the
    file read.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.file = self.path
        self._stream: IO[bytes] | None = None
        self._reader: Any = None
        self._scan: _Scan | None = None
        self.finalised = True

    def __enter__(self) -> 'BagReader':
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open(self) -> 'BagReader':
        """Open and check the header and summary."""
        if self.path.is_dir():
            from fts_aerial.bag.layout import bag_files
            files = bag_files(self.path).files
            if len(files) != 1:
                raise BagError(str(self.path), f'a bag of {len(files)} files: name one of '
                               + ', '.join(f.name for f in files))
            self.file = files[0]
        try:
            self._stream = open(self.file, 'rb')
        except OSError as exc:
            raise BagError(str(self.path), f'cannot open bag: {exc.strerror}') from exc
        try:
            self._reader = make_reader(self._stream, decoder_factories=[DecoderFactory()])
            header = self._reader.get_header()
        except Exception as exc:  # noqa: BLE001 -- the mcap library raises many kinds
            self.close()
            raise BagError(str(self.path), f'not a readable MCAP file: {exc}') from exc
        profile = header.profile
        try:
            summary = self._reader.get_summary()
        except Exception:  # noqa: BLE001
            summary = None
        if summary is None:
            self.finalised = False
            self._scan = _Scan.read(self.file)
            profile = self._scan.profile
        if profile != 'ros2':
            self.close()
            raise BagError(str(self.path), f'MCAP profile is {profile!r}, not ros2')
        return self

    def close(self) -> None:
        """Close the file."""
        if self._stream is not None:
            self._stream.close()
        self._stream = None
        self._reader = None

    def _r(self) -> Any:
        if self._reader is None:
            raise BagError(str(self.path), 'bag is not open')
        return self._reader

    def topics(self) -> dict[str, str]:
        """Topic name -> message type name."""
        if self._scan is not None:
            return {ch.topic: self._scan.schemas[ch.schema_id].name
                    for ch in self._scan.channels.values()}
        summary = self._summary()
        return {ch.topic: summary.schemas[ch.schema_id].name
                for ch in summary.channels.values()}

    def channel_metadata(self) -> dict[str, dict[str, str]]:
        """Topic name -> channel metadata (``offered_qos_profiles``)."""
        if self._scan is not None:
            return {ch.topic: dict(ch.metadata) for ch in self._scan.channels.values()}
        return {ch.topic: dict(ch.metadata) for ch in self._summary().channels.values()}

    def message_counts(self) -> dict[str, int]:
        """Topic name -> number of messages, from the summary statistics."""
        if self._scan is not None:
            counts = {ch.topic: 0 for ch in self._scan.channels.values()}
            for m in self._scan.messages:
                counts[self._scan.channels[m.channel_id].topic] += 1
            return counts
        summary = self._summary()
        stats = summary.statistics
        counts = {ch.topic: 0 for ch in summary.channels.values()}
        if stats is not None:
            for cid, n in stats.channel_message_counts.items():
                counts[summary.channels[cid].topic] = n
        return counts

    def _summary(self) -> Any:
        try:
            summary = self._r().get_summary()
        except Exception as exc:  # noqa: BLE001
            raise BagError(str(self.path), f'cannot read the summary: {exc}') from exc
        if summary is None:
            raise BagError(str(self.path), 'bag has no summary (not finalised?)')
        return summary

    def metadata(self, name: str) -> dict[str, Any] | None:
        """The metadata record ``name`` (JSON values decoded), or None."""
        records = self._scan.metadata if self._scan is not None else self._r().iter_metadata()
        for record in records:
            if record.name == name:
                out: dict[str, Any] = {}
                for k, v in record.metadata.items():
                    try:
                        out[k] = json.loads(v)
                    except ValueError:
                        out[k] = v
                return out
        return None

    def messages(self, topics: Iterable[str] | None = None, *, decode: bool = True
                 ) -> Iterator[BagMessage]:
        """Messages in log-time order, optionally only of ``topics``."""
        wanted = None if topics is None else list(topics)
        if self._scan is not None:
            yield from self._scan_messages(wanted, decode)
            return
        try:
            if decode:
                for schema, channel, message, decoded in self._r().iter_decoded_messages(
                        topics=wanted, log_time_order=True):
                    yield BagMessage(channel.topic, schema.name if schema else '',
                                     message.log_time, message.publish_time, message.data,
                                     decoded)
            else:
                for schema, channel, message in self._r().iter_messages(topics=wanted,
                                                                        log_time_order=True):
                    yield BagMessage(channel.topic, schema.name if schema else '',
                                     message.log_time, message.publish_time, message.data,
                                     None)
        except BagError:
            raise
        except Exception as exc:  # noqa: BLE001
            raise BagError(str(self.path), f'cannot read messages: {exc}') from exc

    def _scan_messages(self, wanted: list[str] | None, decode: bool) -> Iterator[BagMessage]:
        assert self._scan is not None
        factory = DecoderFactory()
        decoders: dict[int, Any] = {}
        for m in self._scan.messages:
            ch = self._scan.channels[m.channel_id]
            if wanted is not None and ch.topic not in wanted:
                continue
            schema = self._scan.schemas[ch.schema_id]
            decoded = None
            if decode:
                if ch.id not in decoders:
                    decoders[ch.id] = factory.decoder_for(ch.message_encoding, schema)
                decoded = decoders[ch.id](m.data)
            yield BagMessage(ch.topic, schema.name, m.log_time, m.publish_time, m.data, decoded)
