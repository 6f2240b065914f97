"""Recordings: ROS 2 validity (checked by mcap_ros2 and by the independent rosbags), crash safety, errors."""

from __future__ import annotations

import io
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.writer import Writer as Ros2Writer
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

import core.recording.writer as recording
from core.recording.errors import RecordingError
from core.recording.messages import MSGDEFS
from core.recording.reader import inspect, read_messages, read_metadata
from core.recording.writer import Recorder

REPO = Path(__file__).resolve().parents[1]
META = {"world": "bookstore", "seed": "7", "frame": "intentional"}
COV = [0.01, 0.002, 0.0, 0.002, 0.02, 0.001, 0.0, 0.001, 0.03]


def _ranges() -> np.ndarray:
    ranges = np.full(360, np.inf)
    ranges[:90] = np.linspace(0.2, 3.0, 90)
    ranges[180] = 0.5
    return ranges


def _cost() -> np.ndarray:
    cost = np.zeros((4, 6), dtype=np.uint8)
    cost[0, 0] = 254
    cost[1, 2] = 253
    cost[2, 3] = 126
    cost[3, 5] = 252
    cost[3, 0] = 1
    return cost


def _write_sample(path: Path, flush_every: int = 0) -> list[tuple[str, float]]:
    """Every topic type, several times, at increasing t; returns the (topic, t) written, in order."""
    written: list[tuple[str, float]] = []
    with Recorder(path, META) as rec:
        for i in range(10):
            t = 0.1 * i
            rec.odom(t, "/odom", 1.0 + i, 2.0, 0.5, 0.26, -0.3, COV)
            rec.odom(t, "/ground_truth", 1.0 + i, 2.0, 0.5, 0.26, -0.3, None)
            rec.tf(t + 0.01, [("odom", "base_footprint", 1.0 + i, 2.0, 0.5), ("map", "odom", 0.1, -0.2, 0.05)])
            rec.cmd_vel(t + 0.02, 0.26, -0.3)
            rec.scan(t + 0.03, _ranges())
            rec.json(t + 0.04, "/events", {"i": i, "kind": "tick", "score": float("nan") if i == 3 else 0.5})
            written += [
                ("/odom", t),
                ("/ground_truth", t),
                ("/tf", t + 0.01),
                ("/cmd_vel", t + 0.02),
                ("/scan", t + 0.03),
                ("/events", t + 0.04),
            ]
            if i == 4:
                rec.occupancy_grid(t + 0.05, _cost(), 0.05, -1.5, -2.0)
                rec.plan(t + 0.06, [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)])
                rec.json(t + 0.07, "/chat", {"role": "user", "text": "va à la caisse ☕"})
                written += [("/map", t + 0.05), ("/plan", t + 0.06), ("/chat", t + 0.07)]
            if flush_every and i % flush_every == flush_every - 1:
                rec.flush()
    return written


def test_round_trip_through_mcap(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    written = _write_sample(path)
    stream = read_messages(path)
    msgs = list(stream)
    assert stream.report.complete and not stream.report.truncated
    assert [(m.topic, round(m.t, 6)) for m in msgs] == [(k, round(t, 6)) for k, t in written]

    odom = next(m for m in msgs if m.topic == "/odom" and m.t == pytest.approx(0.3))
    assert odom.schema == "nav_msgs/msg/Odometry"
    o = odom.msg
    assert (o.header.frame_id, o.child_frame_id) == ("odom", "base_footprint")
    assert (o.header.stamp.sec, o.header.stamp.nanosec) == (0, 300_000_000)
    assert o.pose.pose.position.x == pytest.approx(4.0)
    assert o.pose.pose.position.y == pytest.approx(2.0)
    q = o.pose.pose.orientation
    assert math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2)) == pytest.approx(0.5)
    cov6 = np.array(o.pose.covariance).reshape(6, 6)
    idx = [0, 1, 5]
    assert np.allclose(cov6[np.ix_(idx, idx)], np.array(COV).reshape(3, 3))
    assert np.count_nonzero(cov6) == np.count_nonzero(COV)
    assert (o.twist.twist.linear.x, o.twist.twist.angular.z) == pytest.approx((0.26, -0.3))
    truth = next(m for m in msgs if m.topic == "/ground_truth")
    assert not any(truth.msg.pose.covariance)

    tf = next(m for m in msgs if m.topic == "/tf").msg
    assert [(x.header.frame_id, x.child_frame_id) for x in tf.transforms] == [
        ("odom", "base_footprint"),
        ("map", "odom"),
    ]
    assert tf.transforms[1].transform.translation.y == pytest.approx(-0.2)
    assert tf.transforms[1].transform.rotation.z == pytest.approx(math.sin(0.025))

    cmd = next(m for m in msgs if m.topic == "/cmd_vel").msg
    assert (cmd.linear.x, cmd.angular.z) == pytest.approx((0.26, -0.3))

    scan = next(m for m in msgs if m.topic == "/scan").msg
    ranges = np.array(scan.ranges)
    assert ranges.shape == (360,)
    assert np.allclose(ranges[:90], np.linspace(0.2, 3.0, 90), atol=1e-6)
    assert ranges[180] == pytest.approx(0.5)
    assert np.isinf(ranges[91:180]).all() and np.isinf(ranges[181:]).all()
    assert scan.angle_max == pytest.approx(359 * 2 * math.pi / 360, rel=1e-6)
    assert (scan.range_min, scan.range_max, scan.scan_time) == pytest.approx((0.12, 3.5, 0.2))
    assert scan.header.frame_id == "base_scan"
    assert list(scan.intensities) == []

    grid = next(m for m in msgs if m.topic == "/map").msg
    assert (grid.info.width, grid.info.height) == (6, 4)
    assert grid.info.resolution == pytest.approx(0.05)
    assert (grid.info.origin.position.x, grid.info.origin.position.y) == pytest.approx((-1.5, -2.0))
    assert grid.header.frame_id == "map"
    data = np.array(grid.data, dtype=np.int8).reshape(4, 6)
    assert data[0, 0] == 100 and data[1, 2] == 99 and data[2, 3] == 49 and data[3, 5] == 98
    assert data[3, 0] == 0 and data[0, 1] == 0

    plan = next(m for m in msgs if m.topic == "/plan").msg
    assert len(plan.poses) == 3
    assert plan.header.frame_id == "map"
    assert plan.poses[2].pose.position.y == pytest.approx(1.0)
    heading = plan.poses[1].pose.orientation
    assert 2 * math.atan2(heading.z, heading.w) == pytest.approx(math.pi / 2)

    events = [m for m in msgs if m.topic == "/events"]
    assert [e.payload["i"] for e in events] == list(range(10))
    assert events[3].payload["score"] is None
    assert events[0].schema == "std_msgs/msg/String"
    chat = next(m for m in msgs if m.topic == "/chat")
    assert chat.payload == {"role": "user", "text": "va à la caisse ☕"}
    assert "caisse ☕" in chat.msg.data


def test_topic_and_time_filters(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    _write_sample(path)
    odom = list(read_messages(path, topics={"/odom"}, start=0.2, end=0.5))
    assert [round(m.t, 6) for m in odom] == [0.2, 0.3, 0.4]
    assert {m.topic for m in odom} == {"/odom"}
    with pytest.raises(ValueError):
        read_messages(path, start=2.0, end=1.0)


def test_rosbags_reads_the_bare_mcap_as_ros2(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    written = _write_sample(path)
    humble = get_typestore(Stores.ROS2_HUMBLE)
    seen = []
    with Rosbag2Reader(path) as reader:
        assert reader.message_count == len(written)
        for conn, timestamp, raw in reader.messages():
            msg = humble.deserialize_cdr(raw, conn.msgtype)
            # Re-encoding with ROS 2 Humble's own layout must give back the very same bytes.
            assert humble.serialize_cdr(msg, conn.msgtype) == raw, conn.topic
            seen.append((conn.topic, timestamp, msg))
    assert [(topic, ts) for topic, ts, _ in seen] == [(k, round(t * 1e9)) for k, t in written]
    scan = next(msg for topic, _, msg in seen if topic == "/scan")
    assert np.isinf(scan.ranges[200])
    grid = next(msg for topic, _, msg in seen if topic == "/map")
    assert grid.data.tolist()[:2] == [100, 0]

    # AnyReader builds its types from the definitions embedded in the file.
    with AnyReader([path]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
    assert types["/tf"] == "tf2_msgs/msg/TFMessage"
    assert types["/chat"] == "std_msgs/msg/String"


def test_msgdefs_match_ros2_humble() -> None:
    humble = get_typestore(Stores.ROS2_HUMBLE)
    for name, text in MSGDEFS.items():
        types = get_types_from_msg(text, name)
        assert name in types
        for dep, (_, fields) in types.items():
            assert humble.fielddefs[dep][1] == fields, dep


def test_cdr_bytes_match_mcap_ros2_encoder(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    _write_sample(path)
    msgs = list(read_messages(path))
    buf = io.BytesIO()
    writer = Ros2Writer(buf)
    schemas = {name: writer.register_msgdef(name, MSGDEFS[name]) for name in {m.schema for m in msgs}}
    for m in msgs:
        writer.write_message(m.topic, schemas[m.schema], m.msg, log_time=round(m.t * 1e9))
    writer.finish()
    buf.seek(0)
    theirs = [msg.data for _, _, msg in make_reader(buf).iter_messages()]
    with open(path, "rb") as f:
        ours = [msg.data for _, _, msg in make_reader(f).iter_messages()]
    assert ours == theirs


def test_file_is_ros2_profile_with_statistics_and_indexes(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    written = _write_sample(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == len(written)
        assert summary.chunk_indexes and all(ci.message_index_offsets for ci in summary.chunk_indexes)
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}


def test_inspect_complete(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    written = _write_sample(path)
    info = inspect(path)
    assert info["complete"] is True and info["truncated_reason"] is None
    assert info["message_count"] == len(written)
    assert info["metadata"] == META
    topics = {t["topic"]: (t["type"], t["count"]) for t in info["topics"]}
    assert topics == {
        "/odom": ("nav_msgs/msg/Odometry", 10),
        "/ground_truth": ("nav_msgs/msg/Odometry", 10),
        "/tf": ("tf2_msgs/msg/TFMessage", 10),
        "/cmd_vel": ("geometry_msgs/msg/Twist", 10),
        "/scan": ("sensor_msgs/msg/LaserScan", 10),
        "/events": ("std_msgs/msg/String", 10),
        "/map": ("nav_msgs/msg/OccupancyGrid", 1),
        "/plan": ("nav_msgs/msg/Path", 1),
        "/chat": ("std_msgs/msg/String", 1),
    }
    assert info["start"] == pytest.approx(0.0)
    assert info["end"] == pytest.approx(0.94)
    assert info["duration"] == pytest.approx(0.94)
    assert read_metadata(path) == META


def test_copy_before_close_reads_up_to_the_last_flush(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    killed = tmp_path / "killed.mcap"
    rec = Recorder(path, META, flush_interval=3600)
    for i in range(5):
        rec.odom(i * 0.1, "/odom", float(i), 0.0, 0.0, 0.0, 0.0, None)
    rec.flush()
    rec.json(0.6, "/chat", {"text": "never flushed"})
    shutil.copyfile(path, killed)  # the bytes a SIGKILL would leave now
    rec.close()

    stream = read_messages(killed)
    msgs = list(stream)
    assert [m.msg.pose.pose.position.x for m in msgs] == [0.0, 1.0, 2.0, 3.0, 4.0]
    report = stream.report
    assert report.truncated and not report.complete
    assert report.last_t == pytest.approx(0.4)
    assert "without a footer" in (report.reason or "")
    assert "cut short at t=0.400" in report.describe()

    info = inspect(killed)
    assert info["complete"] is False and info["truncated_reason"]
    assert info["message_count"] == 5 and info["end"] == pytest.approx(0.4)
    assert info["metadata"] == META
    assert read_metadata(killed) == META
    assert len(list(read_messages(path))) == 6


def test_truncated_at_any_offset_reads_a_prefix(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    _write_sample(path, flush_every=2)
    full = [(m.topic, m.t) for m in read_messages(path)]
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    counts = []
    for size in [*range(8, len(data), max(1, len(data) // 150)), len(data) - 1]:
        cut.write_bytes(data[:size])
        stream = read_messages(cut)
        got = [(m.topic, m.t) for m in stream]
        assert got == full[: len(got)], size
        assert stream.report.truncated and not stream.report.complete, size
        info = inspect(cut)
        assert info["complete"] is False and info["truncated_reason"], size
        assert info["message_count"] == len(got), size
        counts.append(len(got))
    assert counts == sorted(counts)
    assert counts[-1] == len(full)  # only the closing magic is missing at the last cut
    # Five flushed chunks: cuts inside the data section recover every whole chunk before them.
    assert len({c for c in counts if 0 < c < len(full)}) >= 3


def test_corrupted_chunk_stops_the_read_cleanly(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    with Recorder(path, META, flush_interval=3600) as rec:
        for i in range(3):
            rec.cmd_vel(i * 0.1, 0.1 * i, 0.0)
            rec.flush()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    second = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)[1]
    data = bytearray(path.read_bytes())
    # The compressed records end the chunk record: flipping a byte there breaks the chunk's CRC.
    data[second.chunk_start_offset + second.chunk_length - 3] ^= 0xFF
    for name, content in [("indexed.mcap", data), ("cut.mcap", data[: second.chunk_start_offset + 200])]:
        damaged = tmp_path / name
        damaged.write_bytes(bytes(content))
        stream = read_messages(damaged)
        got = [m.msg.linear.x for m in stream]
        assert got == pytest.approx([0.0]), name
        assert stream.report.truncated and stream.report.reason, name
        assert stream.report.last_t == pytest.approx(0.0), name
    assert inspect(tmp_path / "cut.mcap")["message_count"] == 1


def test_sigkill_leaves_a_readable_file(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    script = textwrap.dedent(
        f"""
        import os, signal, time
        import numpy as np
        from core.recording.writer import Recorder
        rec = Recorder({str(path)!r}, {{"run": "kill"}}, flush_interval=0.5)
        ranges = np.full(360, np.inf)
        start = time.monotonic()
        i = 0
        while (t := time.monotonic() - start) < 2.5:
            rec.odom(t, "/odom", t, 0.0, 0.0, 0.1, 0.0, None)
            rec.cmd_vel(t, 0.1, 0.0)
            if i % 6 == 0:
                rec.scan(t, ranges)
            i += 1
            time.sleep(1 / 30)
        os.kill(os.getpid(), signal.SIGKILL)
        """
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run([sys.executable, "-c", script], cwd=REPO, env=env, timeout=60, capture_output=True)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()
    stream = read_messages(path)
    msgs = list(stream)
    assert stream.report.truncated and not stream.report.complete
    assert stream.report.last_t is not None and stream.report.last_t >= 2.5 - 1.0
    odom = [m for m in msgs if m.topic == "/odom"]
    # Log times are whole nanoseconds: the first message, written within a microsecond of the start,
    # has a time whose relative rounding is far above approx's default 1e-6.
    assert odom and all(m.msg.pose.pose.position.x == pytest.approx(m.t, abs=1e-9) for m in odom)
    assert {m.topic for m in msgs} == {"/odom", "/cmd_vel", "/scan"}
    assert read_metadata(path) == {"run": "kill"}


def test_flush_interval_uses_wall_clock(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    clock = [100.0]
    monkeypatch.setattr(recording.time, "monotonic", lambda: clock[0])
    path = tmp_path / "s.mcap"
    rec = Recorder(path, {}, flush_interval=1.0)
    rec.cmd_vel(0.0, 0.1, 0.0)
    assert list(read_messages(path)) == []
    clock[0] += 1.01
    rec.cmd_vel(0.05, 0.2, 0.0)
    rec.cmd_vel(0.10, 0.3, 0.0)
    on_disk = [m.msg.linear.x for m in read_messages(path)]
    assert on_disk == pytest.approx([0.1, 0.2])
    rec.close()
    assert len(list(read_messages(path))) == 3


@pytest.mark.parametrize(
    ("content", "words"),
    [
        (b"this is certainly not a recording, just some text\n" * 10, "not an MCAP file"),
        (b"", "empty"),
        (b"\x89MCA", "too short"),
    ],
)
def test_bad_files_raise_recording_error(tmp_path: Path, content: bytes, words: str) -> None:
    path = tmp_path / "bad_file.mcap"
    path.write_bytes(content)
    for fn in (inspect, read_metadata, read_messages):
        with pytest.raises(RecordingError, match=words) as err:
            fn(path)
        assert "bad_file.mcap" in str(err.value)


def test_missing_file_and_directory_raise_recording_error(tmp_path: Path) -> None:
    for fn in (inspect, read_metadata, read_messages):
        with pytest.raises(RecordingError, match=r"no_such\.mcap.*no such"):
            fn(tmp_path / "no_such.mcap")
        with pytest.raises(RecordingError, match="directory"):
            fn(tmp_path)


def test_magic_only_file_is_a_cut_short_recording(tmp_path: Path) -> None:
    path = tmp_path / "magic.mcap"
    path.write_bytes(b"\x89MCAP0\r\n")
    info = inspect(path)
    assert info["message_count"] == 0 and info["complete"] is False and info["truncated_reason"]
    assert info["metadata"] == {} and info["duration"] == 0.0 and info["start"] is None


def test_write_error_is_raised_once_then_writes_are_ignored(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "s.mcap"
    rec = Recorder(path, META, flush_interval=0.0)
    rec.cmd_vel(0.0, 0.1, 0.0)
    rec.cmd_vel(0.1, 0.2, 0.0)

    def disk_full(data: bytes) -> int:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(rec._stream, "write", disk_full)
    with pytest.raises(RecordingError, match="No space left on device") as err:
        rec.cmd_vel(0.2, 0.3, 0.0)
    assert "s.mcap" in str(err.value)
    assert rec.error is not None and "No space left" in rec.error
    assert rec.closed
    rec.cmd_vel(0.3, 0.4, 0.0)
    rec.odom(0.3, "/odom", 0.0, 0.0, 0.0, 0.0, 0.0, None)
    rec.json(0.3, "/chat", {"text": "still running"})
    rec.flush()
    rec.close()
    rec.close()
    stream = read_messages(path)
    assert [m.msg.linear.x for m in stream] == pytest.approx([0.1, 0.2])
    assert stream.report.truncated


def test_unwritable_path_raises_recording_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(RecordingError, match="cannot create"):
        Recorder(blocker / "s.mcap", {})


def test_close_is_idempotent_and_writes_after_close_are_ignored(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    with Recorder(path, {"a": "1"}) as rec:
        rec.cmd_vel(0.0, 0.1, 0.0)
    rec.close()
    rec.cmd_vel(1.0, 0.1, 0.0)
    assert rec.error is None
    assert inspect(path)["message_count"] == 1


def test_json_payloads_are_made_strict(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    payload = {
        "nan": float("nan"),
        "inf": [1.0, float("-inf")],
        "np": np.float32(1.5),
        "arr": np.array([1, 2]),
        "nested": {"x": (np.int64(3), float("inf"))},
    }
    with Recorder(path, {}) as rec:
        rec.json(0.0, "/frame", payload)
    (msg,) = list(read_messages(path))
    assert msg.payload == {"nan": None, "inf": [1.0, None], "np": 1.5, "arr": [1, 2], "nested": {"x": [3, None]}}
    json.loads(msg.msg.data)  # strict JSON: no NaN or Infinity tokens
    assert "NaN" not in msg.msg.data and "Infinity" not in msg.msg.data


def test_topic_keeps_its_type(tmp_path: Path) -> None:
    with Recorder(tmp_path / "s.mcap", {}) as rec:
        rec.json(0.0, "/odom_json", {"a": 1})
        with pytest.raises(ValueError, match="recorded as"):
            rec.odom(0.0, "/odom_json", 0.0, 0.0, 0.0, 0.0, 0.0, None)


def test_write_cost_is_well_under_a_millisecond(tmp_path: Path) -> None:
    ranges = _ranges()
    with Recorder(tmp_path / "s.mcap", {}, flush_interval=0.1) as rec:
        n = 0
        start = time.perf_counter()
        for i in range(600):
            t = i / 30
            rec.odom(t, "/odom", 1.0, 2.0, 0.3, 0.2, 0.1, COV)
            rec.tf(t, [("odom", "base_footprint", 1.0, 2.0, 0.3)])
            rec.cmd_vel(t, 0.2, 0.1)
            n += 3
            if i % 6 == 0:
                rec.scan(t, ranges)
                n += 1
        per_message = (time.perf_counter() - start) / n
    # Typically 20-40 us here; the bound leaves room for a busy shared machine.
    assert per_message < 0.5e-3
