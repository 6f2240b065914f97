"""Writing a session's recording: :class:`Recorder`, which encodes each message and flushes often.

The container is written by the ``mcap`` library with its default statistics, message indexes,
chunk indexes and summary (rosbag2 needs them); the messages are those of
:mod:`core.recording.messages`, encoded by :mod:`core.recording.cdr`.
"""

from __future__ import annotations

import contextlib
import json
import math
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Self

import numpy as np
from mcap.writer import LIBRARY_IDENTIFIER, Writer

from core.geometry import quaternion_from_yaw
from core.recording.cdr import CdrBuffer
from core.recording.errors import RecordingError
from core.recording.jsonsafe import json_safe
from core.recording.messages import (
    LASER_SCAN,
    MESSAGE_ENCODING,
    METADATA_NAME,
    MSGDEFS,
    NS,
    OCCUPANCY_GRID,
    ODOMETRY,
    PATH,
    PROFILE,
    SCHEMA_ENCODING,
    STRING,
    TF_MESSAGE,
    TWIST,
)

CHUNK_SIZE = 256 * 1024
"""Bytes per MCAP chunk: 256 KiB (not mcap's 1 MiB) keeps a replay's seek to one small decompression."""
_ZERO_COV = bytes(36 * 8)
_IDENTITY = (0.0, 0.0, 0.0, 1.0)
# (x, y, yaw) sit at rows/columns 0, 1 and 5 of ROS's 6x6 (x, y, z, roll, pitch, yaw) covariance.
_COV_INDEX = (0, 1, 5)


def _cost_to_occupancy_table() -> np.ndarray:
    table = np.array([round(v * 98 / 252) for v in range(256)], dtype=np.int16)
    table[253] = 99
    table[254] = 100
    # 255 is Nav2's NO_INFORMATION; ROS grids say "unknown" with -1.
    table[255] = -1
    return table.astype(np.int8)


_OCCUPANCY = _cost_to_occupancy_table()


def _time_ns(t: float) -> int:
    ns = round(t * NS)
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
        self._writer = Writer(self._stream, chunk_size=CHUNK_SIZE)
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
        cov: Sequence[float] | np.ndarray | None = None,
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
        c = CdrBuffer()
        c.header(ns, frame_id)
        c.string(child_frame_id)
        c.f64(x, y, 0.0, *quaternion_from_yaw(yaw), *cov6)
        c.f64(v, 0.0, 0.0, 0.0, 0.0, w)
        c.raw(_ZERO_COV, 8)
        self._write(topic, ODOMETRY, ns, c.getvalue())

    def tf(self, t: float, transforms: Sequence[tuple[str, str, float, float, float]]) -> None:
        """Record a ``tf2_msgs/msg/TFMessage`` on "/tf" from (parent, child, x, y, yaw) tuples."""
        ns = _time_ns(t)
        c = CdrBuffer()
        c.u32(len(transforms))
        for parent, child, x, y, yaw in transforms:
            c.header(ns, parent)
            c.string(child)
            c.f64(x, y, 0.0, *quaternion_from_yaw(yaw))
        self._write("/tf", TF_MESSAGE, ns, c.getvalue())

    def cmd_vel(self, t: float, linear_x: float, angular_z: float) -> None:
        """Record a ``geometry_msgs/msg/Twist`` on "/cmd_vel"."""
        ns = _time_ns(t)
        c = CdrBuffer()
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
        c = CdrBuffer()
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
        c = CdrBuffer()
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
        c = CdrBuffer()
        c.header(ns, "map")
        c.u32(len(poses))
        yaw = 0.0
        for i, (x, y) in enumerate(poses):
            if i + 1 < len(poses):
                nx, ny = poses[i + 1]
                if nx != x or ny != y:
                    yaw = math.atan2(ny - y, nx - x)
            c.header(ns, "map")
            c.f64(x, y, 0.0, *quaternion_from_yaw(yaw))
        self._write("/plan", PATH, ns, c.getvalue())

    def json(self, t: float, topic: str, payload: dict[str, Any]) -> None:
        """Record ``payload`` as JSON in a ``std_msgs/msg/String`` (for "/chat", "/events", ...)."""
        ns = _time_ns(t)
        text = json.dumps(json_safe(payload), ensure_ascii=False, allow_nan=False)
        c = CdrBuffer()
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


__all__ = ["CHUNK_SIZE", "Recorder"]
