"""Walk the data section of an MCAP file record by record, up to its last intact record.

An MCAP file is the magic, then records framed as ``opcode (1 byte) | length (uint64 LE) |
content (length bytes)``: a Header, the data section (schemas, channels, messages, usually
grouped in compressed Chunks each followed by its MessageIndex records, metadata,
attachments), a DataEnd record, the summary section and the Footer, then the magic again.

A recorder that was killed leaves the file cut somewhere in the data section: no DataEnd, no
summary, no footer, and perhaps half a record at the end. :class:`RecordWalk` reads the records
in file order and stops at the first one that is not intact:

- its framing runs past the end of the file (the torn end),
- its opcode is not an MCAP opcode (0x01-0x0F, or 0x80-0xFF for private records: e.g. a
  zero-filled tail),
- its content does not parse (a field runs past the record's length), or, for a Chunk, it
  does not decompress to its ``uncompressed_size``, its ``uncompressed_crc`` (when not 0)
  does not match, or a record inside it does not parse.

Everything from that record's first byte on is dropped (:attr:`RecordWalk.dropped_bytes`). A
chunk is all or nothing: its records are yielded only once the whole chunk is checked. The
walk stops at DataEnd too: what follows is the summary, which describes the data and is
rebuilt by whoever writes the data again.
"""

from __future__ import annotations

import io
import zlib
from enum import StrEnum
from pathlib import Path
from typing import IO, Iterator

from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.records import (Attachment, Channel, Chunk, Header, McapRecord, Message, Metadata,
                          Schema)

from fts_aerial.bag.errors import BagError

__all__ = ['MAGIC', 'ExactStream', 'RecordWalk', 'WalkEnd', 'is_finalised']

MAGIC = b'\x89MCAP0\r\n'
_FRAME = 9  # opcode + uint64 length
_FOOTER = _FRAME + 20  # summary_start, summary_offset_start (uint64), summary_crc (uint32)
_PRIVATE = 0x80  # opcodes 0x80-0xFF are private records: skipped, not an error


class WalkEnd(StrEnum):
    """Why a walk ended."""

    DATA_END = 'data_end'  #: the DataEnd record: the data section is complete
    EOF = 'eof'  #: the file ends right after an intact record (no DataEnd)
    TORN = 'torn'  #: the last record runs past the end of the file
    CORRUPT = 'corrupt'  #: a record that does not parse or check


class ExactStream(ReadDataStream):
    """A ReadDataStream that raises on a short read (the library returns what it got)."""

    def read(self, length: int) -> bytes:
        data = super().read(length)
        if len(data) != length:
            raise EndOfFile()
        return data


def _parse(opcode: int, content: bytes) -> McapRecord | None:
    """The record of ``opcode`` in ``content`` (None for records the walk passes over)."""
    stream = ExactStream(io.BytesIO(content))
    if opcode == Opcode.HEADER:
        return Header.read(stream)
    if opcode == Opcode.SCHEMA:
        return Schema.read(stream)
    if opcode == Opcode.CHANNEL:
        return Channel.read(stream)
    if opcode == Opcode.MESSAGE:
        if len(content) < 22:
            raise EndOfFile()
        return Message.read(stream, len(content))
    if opcode == Opcode.CHUNK:
        return Chunk.read(stream)
    if opcode == Opcode.METADATA:
        return Metadata.read(stream)
    if opcode == Opcode.ATTACHMENT:
        return Attachment.read(stream)
    return None  # message/chunk/attachment/metadata indexes, private records


def _decompress(chunk: Chunk) -> bytes:
    if chunk.compression == 'zstd':
        import zstandard
        data = zstandard.ZstdDecompressor().decompress(
            chunk.data, max_output_size=chunk.uncompressed_size)
    elif chunk.compression == 'lz4':
        import lz4.frame
        data = lz4.frame.decompress(chunk.data)
    elif chunk.compression == '':
        data = chunk.data
    else:
        raise ValueError(f'unknown chunk compression {chunk.compression!r}')
    if len(data) != chunk.uncompressed_size:
        raise ValueError(f'chunk decompresses to {len(data)} bytes, its header says '
                         f'{chunk.uncompressed_size}')
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError('chunk CRC mismatch')
    return data


def _chunk_records(chunk: Chunk) -> list[McapRecord]:
    """The schemas, channels and messages of a chunk; raises if any of it is broken."""
    data = _decompress(chunk)
    out: list[McapRecord] = []
    pos = 0
    while pos < len(data):
        if pos + _FRAME > len(data):
            raise ValueError('chunk ends inside a record header')
        opcode = data[pos]
        length = int.from_bytes(data[pos + 1:pos + _FRAME], 'little')
        end = pos + _FRAME + length
        if end > len(data):
            raise ValueError('a record in the chunk runs past its end')
        if opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
            record = _parse(opcode, data[pos + _FRAME:end])
            assert record is not None
            out.append(record)
        pos = end
    return out


def _name(opcode: int) -> str:
    try:
        return Opcode(opcode).name
    except ValueError:
        return hex(opcode)


def _valid_opcode(opcode: int) -> bool:
    return Opcode.HEADER <= opcode <= Opcode.DATA_END or opcode >= _PRIVATE


class RecordWalk:
    """The intact records of one MCAP file, in file order: ``for record in RecordWalk(path)``.

    Yields Header, Schema, Channel, Message (chunks expanded), Metadata and Attachment
    records. Once the iteration is over, :attr:`end` says why it stopped, :attr:`intact_end`
    is the offset just past the last intact record [bytes], :attr:`detail` names the record
    that stopped it and :attr:`header` is the Header record (None if the file is cut inside
    it). The constructor opens nothing; the file is read during the iteration.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.size = 0
        self.intact_end = 0
        self.end: WalkEnd | None = None
        self.detail = ''
        self.chunks = 0
        self.compression = ''
        self.header: Header | None = None

    @property
    def dropped_bytes(self) -> int:
        """Bytes after the last intact record that are not the summary of a finalised file."""
        if self.end is None:
            raise BagError(str(self.path), 'the walk has not run')
        if self.end == WalkEnd.DATA_END:
            return 0
        return self.size - self.intact_end

    def __iter__(self) -> Iterator[McapRecord]:
        try:
            f = open(self.path, 'rb')
        except OSError as exc:
            raise BagError(str(self.path), f'cannot open: {exc.strerror}') from exc
        with f:
            self.size = f.seek(0, io.SEEK_END)
            f.seek(0)
            if f.read(len(MAGIC)) != MAGIC:
                raise BagError(str(self.path), 'not an MCAP file (no MCAP magic at the start)')
            self.intact_end = len(MAGIC)
            yield from self._records(f)

    def _stop(self, end: WalkEnd, detail: str) -> None:
        self.end = end
        self.detail = detail

    def _records(self, f: IO[bytes]) -> Iterator[McapRecord]:
        first = True
        while True:
            offset = self.intact_end
            frame = f.read(_FRAME)
            if not frame:
                self._stop(WalkEnd.EOF, f'the file ends after the record ending at {offset}')
                return
            if len(frame) < _FRAME:
                self._stop(WalkEnd.TORN, f'a record header at {offset} is cut short')
                return
            opcode = frame[0]
            length = int.from_bytes(frame[1:], 'little')
            name = _name(opcode)
            if not _valid_opcode(opcode):
                self._stop(WalkEnd.CORRUPT, f'no MCAP record at {offset} (opcode {name})')
                return
            if offset + _FRAME + length > self.size:
                self._stop(WalkEnd.TORN, f'the {name} record at {offset} needs {length} bytes, '
                           f'{self.size - offset - _FRAME} are left')
                return
            content = f.read(length)
            try:
                if first and opcode != Opcode.HEADER:
                    raise ValueError('the first record is not a Header')
                record = _parse(opcode, content)
                inner = _chunk_records(record) if isinstance(record, Chunk) else None
            except Exception as exc:  # noqa: BLE001 -- zstd, lz4, struct and mcap errors alike
                why = str(exc) or type(exc).__name__
                if first:
                    raise BagError(str(self.path), f'no intact MCAP header: {why}') from exc
                self._stop(WalkEnd.CORRUPT, f'the {name} record at {offset}: {why}')
                return
            if first:
                assert isinstance(record, Header)
                self.header = record
            first = False
            self.intact_end = offset + _FRAME + length
            if opcode == Opcode.DATA_END:
                self._stop(WalkEnd.DATA_END, f'the data section ends at {offset}')
                return
            if inner is not None:
                assert isinstance(record, Chunk)
                self.chunks += 1
                self.compression = self.compression or record.compression
                yield from inner
            elif record is not None:
                yield record


def is_finalised(path: str | Path) -> bool:
    """Whether the file ends with a Footer record and the magic (a finalised MCAP file)."""
    try:
        with open(path, 'rb') as f:
            size = f.seek(0, io.SEEK_END)
            if size < 2 * len(MAGIC) + _FOOTER:
                return False
            f.seek(size - len(MAGIC) - _FOOTER)
            tail = f.read(_FOOTER + len(MAGIC))
    except OSError as exc:
        raise BagError(str(path), f'cannot open: {exc.strerror}') from exc
    return (tail[-len(MAGIC):] == MAGIC and tail[0] == Opcode.FOOTER
            and int.from_bytes(tail[1:_FRAME], 'little') == 20)
