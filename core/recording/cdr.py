"""Little-endian CDR, by hand, for the few fixed message types a recording writes.

The generic encoder of ``mcap_ros2`` packs arrays one element at a time (a 360-ray scan or a
map of tens of thousands of cells would cost milliseconds), so the bytes are laid out here; the
tests check them against ``mcap_ros2``'s encoder and ``rosbags``' ROS 2 Humble type store.
Reading goes through ``mcap_ros2``'s decoder, except for the ``std_msgs/msg/String`` codec
that re-narration uses to rewrite JSON payloads without decoding anything else.
"""

from __future__ import annotations

import struct

from core.recording.messages import NS

CDR_LE = b"\x00\x01\x00\x00"
"""The encapsulation header of little-endian plain CDR."""
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")


class CdrBuffer:
    """A little-endian CDR buffer; alignment counts from the end of the 4-byte encapsulation header."""

    __slots__ = ("buf",)

    def __init__(self) -> None:
        self.buf = bytearray(CDR_LE)

    def align(self, size: int) -> None:
        """Pad with zeros to a multiple of ``size`` (counted after the header)."""
        pad = (4 - len(self.buf)) % size
        if pad:
            self.buf += bytes(pad)

    def u32(self, value: int) -> None:
        """An unsigned 32-bit integer (also the length prefix of a sequence)."""
        self.align(4)
        self.buf += _U32.pack(value)

    def stamp(self, ns: int) -> None:
        """A ``builtin_interfaces/Time`` from nanoseconds."""
        self.align(4)
        self.buf += _STAMP.pack(ns // NS, ns % NS)

    def string(self, text: str) -> None:
        """A CDR string: its UTF-8 length plus one, the bytes, and the terminating NUL."""
        data = text.encode()
        self.align(4)
        self.buf += _U32.pack(len(data) + 1)
        self.buf += data
        self.buf.append(0)

    def header(self, ns: int, frame_id: str) -> None:
        """A ``std_msgs/Header``."""
        self.stamp(ns)
        self.string(frame_id)

    def f64(self, *values: float) -> None:
        """Consecutive float64 values."""
        self.align(8)
        self.buf += struct.pack(f"<{len(values)}d", *values)

    def f32(self, *values: float) -> None:
        """Consecutive float32 values."""
        self.align(4)
        self.buf += struct.pack(f"<{len(values)}f", *values)

    def raw(self, data: bytes, alignment: int) -> None:
        """Bytes already in CDR layout (a packed array), aligned to ``alignment``."""
        self.align(alignment)
        self.buf += data

    def getvalue(self) -> bytes:
        """The message's bytes, header included."""
        return bytes(self.buf)


def encode_string_message(text: str) -> bytes:
    """A ``std_msgs/msg/String`` holding ``text``, in little-endian CDR."""
    c = CdrBuffer()
    c.string(text)
    return c.getvalue()


def decode_string_message(data: bytes) -> str:
    """The text of a little-endian CDR ``std_msgs/msg/String``.

    Raises:
        ValueError: the bytes are not a little-endian CDR string message.
    """
    if len(data) < 8 or data[:2] != CDR_LE[:2]:
        raise ValueError("not a little-endian CDR std_msgs/String")
    (n,) = _U32.unpack_from(data, 4)
    return data[8 : 8 + n - 1].decode()


__all__ = ["CDR_LE", "CdrBuffer", "decode_string_message", "encode_string_message"]
