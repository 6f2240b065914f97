"""Reading recordings back: decoded messages, a held-open index for seeking, metadata and a summary.

A closed file is read through its summary and index; one cut short (its recorder killed) is
walked from the start up to the first damage, and a :class:`ReadReport` says where it ends.
Messages are decoded by ``mcap_ros2``; ``std_msgs/msg/String`` payloads that hold a JSON object
come with it parsed.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Self

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.summary import Summary
from mcap_ros2.decoder import DecoderFactory

from core.recording.errors import DAMAGE_ERRORS, RecordingError, why
from core.recording.messages import METADATA_NAME, NS, STRING
from core.recording.scan import RecordScan, open_checked, read_summary


@dataclass(slots=True)
class RecordedMessage:
    """One message read back: ``t`` is its log time in seconds; ``payload`` the JSON of a String."""

    topic: str
    schema: str
    t: float
    msg: Any
    payload: dict[str, Any] | None = None


@dataclass
class ReadReport:
    """How a read went; final once the iteration that fills it has ended.

    ``complete`` means the summary and index were present and used. ``truncated`` means reading
    stopped at damage (most often the end of a file whose recorder never closed it); then
    ``reason`` says what was found where, and ``last_t`` is the log time of the last intact
    message read, so a caller can say "cut short at t=...".
    """

    path: str
    complete: bool = False
    truncated: bool = False
    reason: str | None = None
    damage_offset: int | None = None
    last_t: float | None = None
    messages: int = 0

    def describe(self) -> str:
        """One line for a person: intact, or where and why the recording was cut short."""
        if not self.truncated:
            return f"{self.path}: intact, {self.messages} messages read"
        at = "before any message" if self.last_t is None else f"at t={self.last_t:.3f} s"
        return f"{self.path}: cut short {at} ({self.reason})"


class MessageStream(Iterator[RecordedMessage]):
    """The messages of one recording, with a :class:`ReadReport` filled in as they are read.

    Use it as an iterator (or a context manager, to close the file early); ``report`` is final
    once iteration has ended.
    """

    def __init__(
        self,
        path: str | Path,
        topics: set[str] | None,
        start: float | None,
        end: float | None,
        opened: RecordingIndex | None = None,
    ) -> None:
        if isinstance(topics, str):
            topics = {topics}
        self._topics = None if topics is None else set(topics)
        self._start = None if start is None else round(start * NS)
        self._end = None if end is None else round(end * NS)
        if self._start is not None and self._end is not None and self._start > self._end:
            raise ValueError(f"read_messages: start {start} is after end {end}")
        self._opened = opened
        if opened is not None:
            self.report = ReadReport(path=str(opened.path), complete=True)
            self._decoders = opened.decoders  # shared: building a decoder parses the schema
            self._factory = opened.factory
            self._gen = self._indexed(opened.reader, opened.summary)
            return
        path_, self._f, self._size = open_checked(path)
        self.report = ReadReport(path=str(path_))
        self._decoders: dict[int, Any] = {}
        self._factory = DecoderFactory()
        self._gen = self._run()

    def _run(self) -> Iterator[RecordedMessage]:
        try:
            reader, summary, _ = read_summary(self._f, self._size)
            if reader is not None and summary is not None:
                self.report.complete = True
                yield from self._indexed(reader, summary)
            else:
                yield from self._sequential()
        finally:
            self._f.close()

    def _indexed(self, reader: SeekingReader, summary: Summary) -> Iterator[RecordedMessage]:
        it = reader.iter_messages(self._topics, log_time_order=True, starting_at=self._start, ending_before=self._end)
        while True:
            try:
                item = next(it, None)
                if item is None:
                    return
                schema, channel, message = item
                decoded = self._decode(schema, channel, message)
            except DAMAGE_ERRORS as exc:
                self.report.truncated = True
                self.report.reason = f"damaged data despite an intact summary: {why(exc)}"
                return
            self.report.last_t = decoded.t
            yield decoded

    def _sequential(self) -> Iterator[RecordedMessage]:
        scan = RecordScan(self._f, self._size)
        for channel, message in scan.messages():
            # Every intact message moves the mark, filtered or not: it is where the damage begins.
            self.report.last_t = message.log_time / NS
            if self._topics is not None and channel.topic not in self._topics:
                continue
            if self._start is not None and message.log_time < self._start:
                continue
            if self._end is not None and message.log_time >= self._end:
                continue
            try:
                decoded = self._decode(scan.schemas.get(channel.schema_id), channel, message)
            except DAMAGE_ERRORS as exc:
                self.report.truncated = True
                self.report.reason = f"undecodable message on {channel.topic}: {why(exc)}"
                return
            yield decoded
        if scan.reason is not None:
            self.report.truncated = True
            self.report.damage_offset = scan.damage_offset
            self.report.reason = scan.reason

    def _decode(self, schema: Schema | None, channel: Channel, message: Message) -> RecordedMessage:
        decoder = self._decoders.get(channel.id)
        if decoder is None:
            decoder = self._factory.decoder_for(channel.message_encoding, schema)
            if decoder is None:
                raise McapError(f"no CDR decoder for channel {channel.topic} (encoding {channel.message_encoding})")
            self._decoders[channel.id] = decoder
        msg = decoder(message.data)
        payload = None
        name = schema.name if schema is not None else ""
        if name == STRING:
            try:
                parsed = json.loads(msg.data)
            except ValueError:
                parsed = None
            if isinstance(parsed, dict):
                payload = parsed
        self.report.messages += 1
        return RecordedMessage(channel.topic, name, message.log_time / NS, msg, payload)

    def __next__(self) -> RecordedMessage:
        return next(self._gen)

    def close(self) -> None:
        """Stop reading and close the file (an index's file stays open for its next read)."""
        self._gen.close()
        if self._opened is None:
            self._f.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def read_messages(
    path: str | Path, topics: set[str] | None = None, start: float | None = None, end: float | None = None
) -> MessageStream:
    """Decoded messages of a recording, ``start <= t < end`` (seconds), optionally only ``topics``.

    A closed file is read through its index, in log-time order. A file cut short (no footer or
    summary) is read from the start, in file order, up to the first damage, where iteration ends
    quietly; ``.report`` (a :class:`ReadReport`) then says so.

    Raises:
        RecordingError: the file is missing, empty or not MCAP at all.
    """
    return MessageStream(path, topics, start, end)


class RecordingIndex:
    """A closed recording held open, its summary parsed once, for many windowed reads.

    Replay seeks with it: each read then costs the chunks it touches, not the summary again.
    """

    def __init__(self, path: str | Path) -> None:
        """Raises RecordingError when the file is unreadable or has no summary (cut short)."""
        self.path, self._f, size = open_checked(path)
        reader, summary, missing = read_summary(self._f, size)
        if reader is None or summary is None:
            self._f.close()
            raise RecordingError(f"{self.path}: no index to seek with ({missing}); read it sequentially")
        self.reader, self.summary = reader, summary
        self.decoders: dict[int, Any] = {}
        self.factory = DecoderFactory()

    def messages(
        self, topics: set[str] | None = None, start: float | None = None, end: float | None = None
    ) -> MessageStream:
        """Like :func:`read_messages`, through the open index."""
        return MessageStream(self.path, topics, start, end, opened=self)

    def close(self) -> None:
        self._f.close()


def _merge_metadata(records: Iterator[Metadata] | list[Metadata]) -> dict[str, str]:
    merged: dict[str, str] = {}
    for record in records:
        if record.name == METADATA_NAME:
            merged.update(record.metadata)
    return merged


def read_metadata(path: str | Path) -> dict[str, str]:
    """The "mentalist" metadata record of a recording ({} if it has none).

    Raises:
        RecordingError: the file is missing, empty or not MCAP at all.
    """
    _, f, size = open_checked(path)
    with f:
        reader, _, _ = read_summary(f, size)
        if reader is not None:
            try:
                return _merge_metadata(list(reader.iter_metadata()))
            except DAMAGE_ERRORS:
                pass  # an unreadable metadata index: walk the file instead
        scan = RecordScan(f, size)
        for _ in scan.messages():
            pass
        return _merge_metadata(scan.metadata)


def inspect(path: str | Path) -> dict[str, Any]:
    """What a recording holds: topics with types and counts, times, metadata, and its state.

    ``complete`` is True when the summary is present and readable; for a file cut short, the
    counts and times are those of the intact part and ``truncated_reason`` says where it ends.

    Raises:
        RecordingError: the file is missing, empty or not MCAP at all.
    """
    p, f, size = open_checked(path)
    with f:
        reader, summary, missing = read_summary(f, size)
        if reader is not None and summary is not None and summary.statistics is not None:
            stats = summary.statistics
            counts: dict[str, list[Any]] = {}
            for channel_id, channel in summary.channels.items():
                schema = summary.schemas.get(channel.schema_id)
                entry = counts.setdefault(channel.topic, [schema.name if schema else "", 0])
                entry[1] += stats.channel_message_counts.get(channel_id, 0)
            n = stats.message_count
            first = stats.message_start_time / NS if n else None
            last = stats.message_end_time / NS if n else None
            try:
                metadata = _merge_metadata(list(reader.iter_metadata()))
            except DAMAGE_ERRORS:
                metadata = {}
            complete, reason = True, None
        else:
            scan = RecordScan(f, size)
            counts = {}
            n = 0
            lo: int | None = None
            hi: int | None = None
            for channel, message in scan.messages():
                schema = scan.schemas.get(channel.schema_id)
                entry = counts.setdefault(channel.topic, [schema.name if schema else "", 0])
                entry[1] += 1
                n += 1
                lo = message.log_time if lo is None else min(lo, message.log_time)
                hi = message.log_time if hi is None else max(hi, message.log_time)
            first = None if lo is None else lo / NS
            last = None if hi is None else hi / NS
            metadata = _merge_metadata(scan.metadata)
            complete = False
            reason = scan.reason if scan.reason is not None else missing
    return {
        "path": str(p),
        "topics": [{"topic": k, "type": v[0], "count": v[1]} for k, v in sorted(counts.items())],
        "duration": 0.0 if first is None or last is None else last - first,
        "start": first,
        "end": last,
        "message_count": n,
        "metadata": metadata,
        "complete": complete,
        "truncated_reason": reason,
    }


__all__ = [
    "MessageStream",
    "ReadReport",
    "RecordedMessage",
    "RecordingIndex",
    "inspect",
    "read_messages",
    "read_metadata",
]
