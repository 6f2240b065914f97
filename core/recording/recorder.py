"""Session recordings: MCAP files of ROS 2 (CDR) messages, and a reader that survives crashes.

A recording opens in Foxglove, ``ros2 bag play`` and ``rosbags`` because it keeps to the
ROS 2 profile: schema names ``pkg/msg/Type`` with ``ros2msg`` definitions, ``cdr`` on every
channel, and the writer's default statistics, message indexes, chunk indexes and summary.

The messages are encoded here, by hand, as little-endian CDR: the recorded types are few and
fixed, and the generic encoder of ``mcap_ros2`` packs arrays one element at a time (a 360-ray
scan or a map of tens of thousands of cells would cost milliseconds). The tests check these
bytes against ``mcap_ros2``'s encoder and against ``rosbags``' ROS 2 Humble type store.
"""

from __future__ import annotations

import contextlib
import json
import math
import struct
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Self

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.summary import Summary
from mcap.writer import LIBRARY_IDENTIFIER, Writer
from mcap_ros2.decoder import DecoderFactory

METADATA_NAME = "mentalist"
PROFILE = "ros2"
MESSAGE_ENCODING = "cdr"
SCHEMA_ENCODING = "ros2msg"

_SEP = "=" * 80 + "\n"


def _msgdef(main: str, *deps: tuple[str, str]) -> str:
    """A ROS 2 style definition: the type's own text, then each dependency after a separator."""
    parts = [main]
    parts.extend(f"{_SEP}MSG: {name}\n{text}" for name, text in deps)
    return "\n".join(parts)


_TIME = "int32 sec\nuint32 nanosec\n"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
_POINT = "float64 x\nfloat64 y\nfloat64 z\n"
_VECTOR3 = "float64 x\nfloat64 y\nfloat64 z\n"
_QUATERNION = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
_POSE = "Point position\nQuaternion orientation\n"
_POSE_WITH_COV = "Pose pose\nfloat64[36] covariance\n"
_TWIST = "Vector3 linear\nVector3 angular\n"
_TWIST_WITH_COV = "Twist twist\nfloat64[36] covariance\n"
_TRANSFORM = "Vector3 translation\nQuaternion rotation\n"
_TRANSFORM_STAMPED = "std_msgs/Header header\nstring child_frame_id\nTransform transform\n"
_POSE_STAMPED = "std_msgs/Header header\nPose pose\n"
_ODOMETRY = (
    "std_msgs/Header header\nstring child_frame_id\n"
    "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n"
)
_MAP_META_DATA = (
    "builtin_interfaces/Time map_load_time\nfloat32 resolution\nuint32 width\nuint32 height\n"
    "geometry_msgs/Pose origin\n"
)
_OCCUPANCY_GRID = "std_msgs/Header header\nMapMetaData info\nint8[] data\n"
_PATH = "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n"
_LASER_SCAN = (
    "std_msgs/Header header\n"
    "float32 angle_min\nfloat32 angle_max\nfloat32 angle_increment\n"
    "float32 time_increment\nfloat32 scan_time\n"
    "float32 range_min\nfloat32 range_max\n"
    "float32[] ranges\nfloat32[] intensities\n"
)
_TF_MESSAGE = "geometry_msgs/TransformStamped[] transforms\n"
_STRING = "string data\n"

_D_HEADER = ("std_msgs/Header", _HEADER)
_D_TIME = ("builtin_interfaces/Time", _TIME)
_D_POINT = ("geometry_msgs/Point", _POINT)
_D_QUATERNION = ("geometry_msgs/Quaternion", _QUATERNION)
_D_POSE = ("geometry_msgs/Pose", _POSE)
_D_VECTOR3 = ("geometry_msgs/Vector3", _VECTOR3)

ODOMETRY = "nav_msgs/msg/Odometry"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
TWIST = "geometry_msgs/msg/Twist"
LASER_SCAN = "sensor_msgs/msg/LaserScan"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
PATH = "nav_msgs/msg/Path"
STRING = "std_msgs/msg/String"

MSGDEFS: dict[str, str] = {
    ODOMETRY: _msgdef(
        _ODOMETRY,
        _D_HEADER,
        _D_TIME,
        ("geometry_msgs/PoseWithCovariance", _POSE_WITH_COV),
        _D_POSE,
        _D_POINT,
        _D_QUATERNION,
        ("geometry_msgs/TwistWithCovariance", _TWIST_WITH_COV),
        ("geometry_msgs/Twist", _TWIST),
        _D_VECTOR3,
    ),
    TF_MESSAGE: _msgdef(
        _TF_MESSAGE,
        ("geometry_msgs/TransformStamped", _TRANSFORM_STAMPED),
        _D_HEADER,
        _D_TIME,
        ("geometry_msgs/Transform", _TRANSFORM),
        _D_VECTOR3,
        _D_QUATERNION,
    ),
    TWIST: _msgdef(_TWIST, _D_VECTOR3),
    LASER_SCAN: _msgdef(_LASER_SCAN, _D_HEADER, _D_TIME),
    OCCUPANCY_GRID: _msgdef(
        _OCCUPANCY_GRID,
        _D_HEADER,
        _D_TIME,
        ("nav_msgs/MapMetaData", _MAP_META_DATA),
        _D_POSE,
        _D_POINT,
        _D_QUATERNION,
    ),
    PATH: _msgdef(
        _PATH,
        _D_HEADER,
        _D_TIME,
        ("geometry_msgs/PoseStamped", _POSE_STAMPED),
        _D_POSE,
        _D_POINT,
        _D_QUATERNION,
    ),
    STRING: _msgdef(_STRING),
}
"""Full ``ros2msg`` definition text (dependencies included) for every type a Recorder writes."""


class RecordingError(Exception):
    """A recording could not be written, or a file is not a readable recording."""


_CDR_LE = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_NS = 1_000_000_000
_ZERO_COV = bytes(36 * 8)
_IDENTITY = (0.0, 0.0, 0.0, 1.0)
# (x, y, yaw) sit at rows/columns 0, 1 and 5 of ROS's 6x6 (x, y, z, roll, pitch, yaw) covariance.
_COV_INDEX = (0, 1, 5)


class _Cdr:
    """A little-endian CDR buffer; alignment counts from the end of the 4-byte encapsulation header."""

    __slots__ = ("buf",)

    def __init__(self) -> None:
        self.buf = bytearray(_CDR_LE)

    def align(self, size: int) -> None:
        pad = (4 - len(self.buf)) % size
        if pad:
            self.buf += bytes(pad)

    def u32(self, value: int) -> None:
        self.align(4)
        self.buf += _U32.pack(value)

    def stamp(self, ns: int) -> None:
        self.align(4)
        self.buf += _STAMP.pack(ns // _NS, ns % _NS)

    def string(self, text: str) -> None:
        data = text.encode()
        self.align(4)
        self.buf += _U32.pack(len(data) + 1)
        self.buf += data
        self.buf.append(0)

    def header(self, ns: int, frame_id: str) -> None:
        self.stamp(ns)
        self.string(frame_id)

    def f64(self, *values: float) -> None:
        self.align(8)
        self.buf += struct.pack(f"<{len(values)}d", *values)

    def f32(self, *values: float) -> None:
        self.align(4)
        self.buf += struct.pack(f"<{len(values)}f", *values)

    def raw(self, data: bytes, alignment: int) -> None:
        self.align(alignment)
        self.buf += data

    def getvalue(self) -> bytes:
        return bytes(self.buf)


def _yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    half = 0.5 * yaw
    return (0.0, 0.0, math.sin(half), math.cos(half))


def _cost_to_occupancy_table() -> np.ndarray:
    table = np.array([round(v * 98 / 252) for v in range(256)], dtype=np.int16)
    table[253] = 99
    table[254] = 100
    # 255 is Nav2's NO_INFORMATION; ROS grids say "unknown" with -1.
    table[255] = -1
    return table.astype(np.int8)


_OCCUPANCY = _cost_to_occupancy_table()


def _json_safe(value: Any) -> Any:
    """A copy of ``value`` that ``json.dumps(allow_nan=False)`` accepts.

    Non-finite floats become None; numpy values become Python ones; anything else unknown
    becomes its ``str``, because a diagnostic payload must never stop a session.
    """
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_safe(value.tolist())
    if isinstance(value, np.generic):
        return _json_safe(value.item())
    return str(value)


def _time_ns(t: float) -> int:
    ns = round(t * _NS)
    if not math.isfinite(t) or ns < 0:
        raise ValueError(f"recording time must be a finite, non-negative number of seconds, got {t!r}")
    return ns


class _Stream:
    """The file as the MCAP writer sees it: one Python-level seam for the few calls it makes."""

    def __init__(self, file: IO[bytes]) -> None:
        self.file = file

    def write(self, data: bytes) -> int:
        return self.file.write(data)

    def tell(self) -> int:
        return self.file.tell()

    def flush(self) -> None:
        self.file.flush()

    def close(self) -> None:
        self.file.close()


class Recorder:
    """Writes one session to an MCAP file, flushing so that a crash loses about ``flush_interval``.

    Every method takes ``t``, the simulation time in seconds, used for the MCAP log and publish
    times and for ``header.stamp``. Methods are thread-safe. A write error raises
    :class:`RecordingError` once; from then on ``error`` says what happened and writes do nothing,
    so the session keeps running without its recording. Writes after :meth:`close` do nothing.
    The flush is checked on each write; a loop that may stop writing for long should call
    :meth:`flush` itself, or the last messages before the pause wait in memory.
    """

    def __init__(self, path: str | Path, metadata: dict[str, str], *, flush_interval: float = 1.0) -> None:
        """Create (or overwrite) the file at ``path``, and its folders, and write the header and metadata.

        Metadata keys and values are stored as strings (others are converted with ``str``).

        Raises:
            RecordingError: the file cannot be created or written.
        """
        if not hasattr(Writer, "flush"):
            raise RecordingError("recording needs mcap >= 1.6 (Writer.flush closes chunks so a crash loses little)")
        self.path = Path(path)
        self.flush_interval = float(flush_interval)
        self.error: str | None = None
        self.message_count = 0
        self._lock = threading.Lock()
        self._closed = False
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}
        self._sequence: dict[int, int] = {}
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._stream = _Stream(open(self.path, "wb"))  # noqa: SIM115 - lives until close()
        except OSError as exc:
            self._closed = True
            self.error = f"cannot create recording {self.path}: {exc}"
            raise RecordingError(self.error) from exc
        # Defaults kept on purpose: rosbag2 needs the statistics and the message indexes.
        # Chunks of 256 KiB (not mcap's 1 MiB) keep a replay's seek to one small decompression.
        self._writer = Writer(self._stream, chunk_size=256 * 1024)
        with self._lock:
            self._guard(self._start, metadata)
        self._last_flush = time.monotonic()

    def _start(self, metadata: dict[str, str]) -> None:
        self._writer.start(profile=PROFILE, library=f"mentalist ({LIBRARY_IDENTIFIER})")
        self._writer.add_metadata(METADATA_NAME, {str(k): str(v) for k, v in metadata.items()})
        # Header and metadata reach the disk now, so even a file killed in its first second is readable.
        self._writer.flush()

    @property
    def closed(self) -> bool:
        """True once :meth:`close` ran or a write failed."""
        return self._closed or self.error is not None

    def _guard(self, fn: Any, *args: Any) -> None:
        """Run a writer call; turn the first OSError into a RecordingError and stop writing."""
        try:
            fn(*args)
        except OSError as exc:
            self.error = f"writing recording {self.path} failed: {exc}; recording stopped, the session goes on"
            self._abandon()
            raise RecordingError(self.error) from exc

    def _abandon(self) -> None:
        # The writer's state is unknown after a failed write: no footer, just let go of the file.
        self._closed = True
        with contextlib.suppress(OSError):
            self._stream.close()

    def _channel_id(self, topic: str, schema_name: str) -> int:
        known = self._channels.get(topic)
        if known is not None:
            if known[1] != schema_name:
                raise ValueError(f"topic {topic} is recorded as {known[1]}, not {schema_name}")
            return known[0]
        schema_id = self._schemas.get(schema_name)
        if schema_id is None:
            schema_id = self._writer.register_schema(schema_name, SCHEMA_ENCODING, MSGDEFS[schema_name].encode())
            self._schemas[schema_name] = schema_id
        channel_id = self._writer.register_channel(topic, MESSAGE_ENCODING, schema_id, {})
        self._channels[topic] = (channel_id, schema_name)
        return channel_id

    def _write(self, topic: str, schema_name: str, ns: int, data: bytes) -> None:
        with self._lock:
            if self._closed or self.error is not None:
                return
            self._guard(self._add, topic, schema_name, ns, data)

    def _add(self, topic: str, schema_name: str, ns: int, data: bytes) -> None:
        channel_id = self._channel_id(topic, schema_name)
        sequence = self._sequence.get(channel_id, 0)
        self._sequence[channel_id] = sequence + 1
        self._writer.add_message(channel_id, log_time=ns, data=data, publish_time=ns, sequence=sequence)
        self.message_count += 1
        now = time.monotonic()
        if now - self._last_flush >= self.flush_interval:
            self._last_flush = now
            self._writer.flush()

    def flush(self) -> None:
        """Close the open chunk and hand it to the OS now (a loop that idles can call this)."""
        with self._lock:
            if self._closed or self.error is not None:
                return
            self._last_flush = time.monotonic()
            self._guard(self._writer.flush)

    def odom(
        self,
        t: float,
        topic: str,
        x: float,
        y: float,
        yaw: float,
        v: float,
        w: float,
        cov: Sequence[float] | None = None,
        frame_id: str = "odom",
        child_frame_id: str = "base_footprint",
    ) -> None:
        """Record a ``nav_msgs/msg/Odometry`` (for "/odom" and "/ground_truth").

        ``cov`` is the 3x3 row-major covariance over (x, y, yaw) (9 values or a 3x3 array), spread
        into the 6x6 pose covariance; None leaves it zero. ``v`` and ``w`` are the forward and yaw rates.
        """
        ns = _time_ns(t)
        cov6 = [0.0] * 36
        if cov is not None:
            cov9 = np.asarray(cov, dtype=float).ravel().tolist()
            if len(cov9) != 9:
                raise ValueError(f"odom covariance needs 9 values (3x3 over x, y, yaw), got {len(cov9)}")
            for i, row in enumerate(_COV_INDEX):
                for j, col in enumerate(_COV_INDEX):
                    cov6[row * 6 + col] = cov9[i * 3 + j]
        c = _Cdr()
        c.header(ns, frame_id)
        c.string(child_frame_id)
        c.f64(x, y, 0.0, *_yaw_quaternion(yaw), *cov6)
        c.f64(v, 0.0, 0.0, 0.0, 0.0, w)
        c.raw(_ZERO_COV, 8)
        self._write(topic, ODOMETRY, ns, c.getvalue())

    def tf(self, t: float, transforms: Sequence[tuple[str, str, float, float, float]]) -> None:
        """Record a ``tf2_msgs/msg/TFMessage`` on "/tf" from (parent, child, x, y, yaw) tuples."""
        ns = _time_ns(t)
        c = _Cdr()
        c.u32(len(transforms))
        for parent, child, x, y, yaw in transforms:
            c.header(ns, parent)
            c.string(child)
            c.f64(x, y, 0.0, *_yaw_quaternion(yaw))
        self._write("/tf", TF_MESSAGE, ns, c.getvalue())

    def cmd_vel(self, t: float, linear_x: float, angular_z: float) -> None:
        """Record a ``geometry_msgs/msg/Twist`` on "/cmd_vel"."""
        ns = _time_ns(t)
        c = _Cdr()
        c.f64(linear_x, 0.0, 0.0, 0.0, 0.0, angular_z)
        self._write("/cmd_vel", TWIST, ns, c.getvalue())

    def scan(
        self,
        t: float,
        ranges: np.ndarray | Sequence[float],
        angle_min: float = 0.0,
        angle_increment: float = 2 * math.pi / 360,
        range_min: float = 0.12,
        range_max: float = 3.5,
        frame_id: str = "base_scan",
    ) -> None:
        """Record a ``sensor_msgs/msg/LaserScan`` on "/scan"; ``inf`` in ``ranges`` means no return."""
        ns = _time_ns(t)
        values = np.ascontiguousarray(ranges, dtype="<f4").ravel()
        n = len(values)
        c = _Cdr()
        c.header(ns, frame_id)
        # ROS's angle_max is the angle of the last ray, not one increment past it.
        angle_max = angle_min + (n - 1) * angle_increment if n else angle_min
        c.f32(angle_min, angle_max, angle_increment, 0.0, 0.2, range_min, range_max)
        c.u32(n)
        c.raw(values.tobytes(), 4)
        c.u32(0)
        self._write("/scan", LASER_SCAN, ns, c.getvalue())

    def occupancy_grid(self, t: float, cost: np.ndarray, resolution: float, origin_x: float, origin_y: float) -> None:
        """Record a ``nav_msgs/msg/OccupancyGrid`` on "/map" from a costmap (row = y, col = x).

        Costs map to occupancy as 254 -> 100, 253 -> 99, 255 -> -1, else round(cost * 98 / 252).
        """
        ns = _time_ns(t)
        grid = np.asarray(cost)
        if grid.ndim != 2:
            raise ValueError(f"occupancy_grid needs a 2-D cost array, got shape {grid.shape}")
        if grid.dtype != np.uint8:
            grid = np.clip(grid, 0, 255).astype(np.uint8)
        height, width = grid.shape
        c = _Cdr()
        c.header(ns, "map")
        c.stamp(ns)
        c.f32(resolution)
        c.u32(width)
        c.u32(height)
        c.f64(origin_x, origin_y, 0.0, *_IDENTITY)
        c.u32(width * height)
        c.raw(_OCCUPANCY[grid].tobytes(), 1)
        self._write("/map", OCCUPANCY_GRID, ns, c.getvalue())

    def plan(self, t: float, poses: Sequence[tuple[float, float]]) -> None:
        """Record a ``nav_msgs/msg/Path`` on "/plan"; each pose faces the next one."""
        ns = _time_ns(t)
        c = _Cdr()
        c.header(ns, "map")
        c.u32(len(poses))
        yaw = 0.0
        for i, (x, y) in enumerate(poses):
            if i + 1 < len(poses):
                nx, ny = poses[i + 1]
                if nx != x or ny != y:
                    yaw = math.atan2(ny - y, nx - x)
            c.header(ns, "map")
            c.f64(x, y, 0.0, *_yaw_quaternion(yaw))
        self._write("/plan", PATH, ns, c.getvalue())

    def json(self, t: float, topic: str, payload: dict[str, Any]) -> None:
        """Record ``payload`` as JSON in a ``std_msgs/msg/String`` (for "/chat", "/events", ...)."""
        ns = _time_ns(t)
        text = json.dumps(_json_safe(payload), ensure_ascii=False, allow_nan=False)
        c = _Cdr()
        c.string(text)
        self._write(topic, STRING, ns, c.getvalue())

    def close(self) -> None:
        """Write the summary and index and close the file; safe to call more than once.

        Raises:
            RecordingError: the final write failed (the file then reads back as cut short).
        """
        with self._lock:
            if self._closed:
                return
            if self.error is not None:
                self._abandon()
                return
            self._guard(self._writer.finish)
            self._closed = True
            try:
                self._stream.close()
            except OSError as exc:
                self.error = f"closing recording {self.path} failed: {exc}"
                raise RecordingError(self.error) from exc

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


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


try:
    from zstandard import ZstdError as _ZstdError
except ImportError:  # pragma: no cover - zstandard is a hard dependency of mcap
    _ZstdError = McapError

# What damaged bytes make the mcap internals raise: short reads, bad lengths, bad CRCs,
# failed decompression (lz4 raises RuntimeError), records that point at unknown ids.
_DAMAGE = (McapError, struct.error, ValueError, EOFError, KeyError, IndexError, RuntimeError, _ZstdError)

_MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = struct.Struct("<BQ")
_FOOTER_RECORD = 9 + 8 + 8 + 4


def _why(exc: BaseException) -> str:
    return str(exc) or type(exc).__name__


def _opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name
    except ValueError:
        return f"unknown (opcode 0x{opcode:02x})"


def _open_checked(path: str | Path) -> tuple[Path, IO[bytes], int]:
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
        magic = f.read(len(_MAGIC))
    except OSError as exc:
        f.close()
        raise RecordingError(f"{p}: cannot read: {exc.strerror or exc}") from None
    if size == 0:
        f.close()
        raise RecordingError(f"{p}: file is empty (0 bytes), not an MCAP recording")
    if magic != _MAGIC:
        f.close()
        what = "too short to be" if _MAGIC.startswith(magic) else "not"
        raise RecordingError(f"{p}: {what} an MCAP file ({size} bytes, starts with {magic[:8]!r})")
    return p, f, size


def _read_summary(f: IO[bytes], size: int) -> tuple[SeekingReader | None, Summary | None, str | None]:
    """The summary through the footer, or why there is none; never raises on damage."""
    if size < 2 * len(_MAGIC) + _FOOTER_RECORD:
        return None, None, "file too short for a footer"
    try:
        f.seek(size - len(_MAGIC) - _FOOTER_RECORD)
        tail = f.read(_FOOTER_RECORD + len(_MAGIC))
        if tail[-len(_MAGIC) :] != _MAGIC or tail[0] != Opcode.FOOTER:
            return None, None, "no footer"
        f.seek(0)
        reader = SeekingReader(f, validate_crcs=True)
        summary = reader.get_summary()
    except _DAMAGE as exc:
        return None, None, f"unreadable footer or summary: {exc}"
    if summary is None:
        return None, None, "no summary section"
    return reader, summary, None


@dataclass
class _Scan:
    """A sequential walk over the records of a file, stopping cleanly at the first damage."""

    f: IO[bytes]
    size: int
    report: ReadReport
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)

    def messages(self) -> Iterator[tuple[Channel, Message]]:
        self.f.seek(len(_MAGIC))
        pos = len(_MAGIC)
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
            except _DAMAGE as exc:
                self._damage(pos, f"unreadable {name} record at byte {pos}: {_why(exc)}")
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
                    if self.f.read(len(_MAGIC)) != _MAGIC:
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
        self.report.truncated = True
        self.report.damage_offset = pos
        self.report.reason = reason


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
        self._start = None if start is None else round(start * _NS)
        self._end = None if end is None else round(end * _NS)
        if self._start is not None and self._end is not None and self._start > self._end:
            raise ValueError(f"read_messages: start {start} is after end {end}")
        self._opened = opened
        if opened is not None:
            self.report = ReadReport(path=str(opened.path), complete=True)
            self._decoders = opened.decoders  # shared: building a decoder parses the schema
            self._factory = opened.factory
            self._gen = self._indexed(opened.reader, opened.summary)
            return
        path_, self._f, self._size = _open_checked(path)
        self.report = ReadReport(path=str(path_))
        self._decoders: dict[int, Any] = {}
        self._factory = DecoderFactory()
        self._gen = self._run()

    def _run(self) -> Iterator[RecordedMessage]:
        try:
            reader, summary, _ = _read_summary(self._f, self._size)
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
            except _DAMAGE as exc:
                self.report.truncated = True
                self.report.reason = f"damaged data despite an intact summary: {_why(exc)}"
                return
            self.report.last_t = decoded.t
            yield decoded

    def _sequential(self) -> Iterator[RecordedMessage]:
        scan = _Scan(self._f, self._size, self.report)
        for channel, message in scan.messages():
            # Every intact message moves the mark, filtered or not: it is where the damage begins.
            self.report.last_t = message.log_time / _NS
            if self._topics is not None and channel.topic not in self._topics:
                continue
            if self._start is not None and message.log_time < self._start:
                continue
            if self._end is not None and message.log_time >= self._end:
                continue
            try:
                decoded = self._decode(scan.schemas.get(channel.schema_id), channel, message)
            except _DAMAGE as exc:
                self.report.truncated = True
                self.report.reason = f"undecodable message on {channel.topic}: {_why(exc)}"
                return
            yield decoded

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
        return RecordedMessage(channel.topic, name, message.log_time / _NS, msg, payload)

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
        self.path, self._f, size = _open_checked(path)
        reader, summary, why = _read_summary(self._f, size)
        if reader is None or summary is None:
            self._f.close()
            raise RecordingError(f"{self.path}: no index to seek with ({why}); read it sequentially")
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
    p, f, size = _open_checked(path)
    with f:
        reader, _, _ = _read_summary(f, size)
        if reader is not None:
            try:
                return _merge_metadata(list(reader.iter_metadata()))
            except _DAMAGE:
                pass  # an unreadable metadata index: walk the file instead
        scan = _Scan(f, size, ReadReport(path=str(p)))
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
    p, f, size = _open_checked(path)
    with f:
        reader, summary, why = _read_summary(f, size)
        if reader is not None and summary is not None and summary.statistics is not None:
            stats = summary.statistics
            counts: dict[str, list[Any]] = {}
            for channel_id, channel in summary.channels.items():
                schema = summary.schemas.get(channel.schema_id)
                entry = counts.setdefault(channel.topic, [schema.name if schema else "", 0])
                entry[1] += stats.channel_message_counts.get(channel_id, 0)
            n = stats.message_count
            first = stats.message_start_time / _NS if n else None
            last = stats.message_end_time / _NS if n else None
            try:
                metadata = _merge_metadata(list(reader.iter_metadata()))
            except _DAMAGE:
                metadata = {}
            complete, reason = True, None
        else:
            scan = _Scan(f, size, ReadReport(path=str(p)))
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
            first = None if lo is None else lo / _NS
            last = None if hi is None else hi / _NS
            metadata = _merge_metadata(scan.metadata)
            complete = False
            reason = scan.report.reason if scan.report.truncated else why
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
    "MSGDEFS",
    "MessageStream",
    "ReadReport",
    "RecordedMessage",
    "Recorder",
    "RecordingError",
    "inspect",
    "read_messages",
    "read_metadata",
]
