"""The MCAP container read defensively: open a file that claims to be one, find its summary, or
walk its records from the start up to the first damage (a file whose recorder never closed it).
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import IO, Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.summary import Summary

from core.recording.errors import DAMAGE_ERRORS, MCAP_MAGIC, RecordingError, why

_RECORD_HEAD = struct.Struct("<BQ")
_FOOTER_RECORD = 9 + 8 + 8 + 4


def _opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name
    except ValueError:
        return f"unknown (opcode 0x{opcode:02x})"


def open_checked(path: str | Path) -> tuple[Path, IO[bytes], int]:
    """Open a file that at least starts like an MCAP, or raise RecordingError saying why not."""
    p = Path(path)
    try:
        f = open(p, "rb")  # noqa: SIM115 - the caller owns it
    except FileNotFoundError:
        raise RecordingError(f"{p}: no such recording file") from None
    except IsADirectoryError:
        raise RecordingError(f"{p}: is a directory, not an MCAP recording") from None
    except OSError as exc:
        raise RecordingError(f"{p}: cannot open: {exc.strerror or exc}") from None
    try:
        size = f.seek(0, 2)
        f.seek(0)
        magic = f.read(len(MCAP_MAGIC))
    except OSError as exc:
        f.close()
        raise RecordingError(f"{p}: cannot read: {exc.strerror or exc}") from None
    if size == 0:
        f.close()
        raise RecordingError(f"{p}: file is empty (0 bytes), not an MCAP recording")
    if magic != MCAP_MAGIC:
        f.close()
        what = "too short to be" if MCAP_MAGIC.startswith(magic) else "not"
        raise RecordingError(f"{p}: {what} an MCAP file ({size} bytes, starts with {magic[:8]!r})")
    return p, f, size


def read_summary(f: IO[bytes], size: int) -> tuple[SeekingReader | None, Summary | None, str | None]:
    """The summary through the footer, or why there is none; never raises on damage."""
    if size < 2 * len(MCAP_MAGIC) + _FOOTER_RECORD:
        return None, None, "file too short for a footer"
    try:
        f.seek(size - len(MCAP_MAGIC) - _FOOTER_RECORD)
        tail = f.read(_FOOTER_RECORD + len(MCAP_MAGIC))
        if tail[-len(MCAP_MAGIC) :] != MCAP_MAGIC or tail[0] != Opcode.FOOTER:
            return None, None, "no footer"
        f.seek(0)
        reader = SeekingReader(f, validate_crcs=True)
        summary = reader.get_summary()
    except DAMAGE_ERRORS as exc:
        return None, None, f"unreadable footer or summary: {exc}"
    if summary is None:
        return None, None, "no summary section"
    return reader, summary, None


@dataclass
class RecordScan:
    """A sequential walk over the records of a file, stopping cleanly at the first damage.

    Once :meth:`messages` has ended, ``reason`` says where and why the walk stopped early
    (None when it reached the footer) and ``damage_offset`` is the byte where it did.
    """

    f: IO[bytes]
    size: int
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    reason: str | None = None
    damage_offset: int | None = None

    def messages(self) -> Iterator[tuple[Channel, Message]]:
        """The messages with their channels, in file order, up to the first damage."""
        self.f.seek(len(MCAP_MAGIC))
        pos = len(MCAP_MAGIC)
        while True:
            head = self.f.read(_RECORD_HEAD.size)
            if not head:
                self._damage(pos, f"file ends at byte {pos} without a footer: the recorder never closed it")
                return
            if len(head) < _RECORD_HEAD.size:
                self._damage(pos, f"file ends inside a record header at byte {pos}")
                return
            opcode, length = _RECORD_HEAD.unpack(head)
            name = _opcode_name(opcode)
            left = self.size - pos - _RECORD_HEAD.size
            if length > left:
                self._damage(pos, f"{name} record at byte {pos} needs {length} bytes but the file has {left} left")
                return
            body = self.f.read(length)
            try:
                records = self._parse(opcode, body)
            except DAMAGE_ERRORS as exc:
                self._damage(pos, f"unreadable {name} record at byte {pos}: {why(exc)}")
                return
            for record in records:
                if isinstance(record, Schema):
                    self.schemas[record.id] = record
                elif isinstance(record, Channel):
                    self.channels[record.id] = record
                elif isinstance(record, Message):
                    channel = self.channels.get(record.channel_id)
                    if channel is None:
                        self._damage(pos, f"message for unknown channel {record.channel_id} in record at byte {pos}")
                        return
                    yield channel, record
                elif isinstance(record, Metadata):
                    self.metadata.append(record)
                elif isinstance(record, Footer):
                    if self.f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                        end = pos + _RECORD_HEAD.size + length
                        self._damage(end, f"file ends at byte {self.size} inside the closing magic after the footer")
                    return
            pos += _RECORD_HEAD.size + length

    @staticmethod
    def _parse(opcode: int, body: bytes) -> list[Any]:
        stream = ReadDataStream(BytesIO(body))
        if opcode == Opcode.CHUNK:
            return breakup_chunk(Chunk.read(stream), validate_crc=True)
        if opcode == Opcode.MESSAGE:
            return [Message.read(stream, len(body))]
        if opcode == Opcode.SCHEMA:
            return [Schema.read(stream)]
        if opcode == Opcode.CHANNEL:
            return [Channel.read(stream)]
        if opcode == Opcode.METADATA:
            return [Metadata.read(stream)]
        if opcode == Opcode.FOOTER:
            return [Footer.read(stream)]
        return []

    def _damage(self, pos: int, reason: str) -> None:
        self.damage_offset = pos
        self.reason = reason


__all__ = ["RecordScan", "open_checked", "read_summary"]
