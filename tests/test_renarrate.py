"""Re-narration: behaviour copied byte for byte, only the robot's words change frame."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from core.language.backends import BackendError
from core.paths import sha256_file
from core.recording.errors import RecordingError
from core.recording.reader import inspect, read_messages, read_metadata
from core.stimuli.audit import audit_recording
from core.stimuli.renarrate import decision_from_dict, renarrate

from .conftest import record

# Topics whose messages re-narration must leave untouched, byte for byte.
BEHAVIOUR = {"/ground_truth", "/odom", "/tf", "/cmd_vel", "/scan", "/map", "/plan"}


STEPS = [
    {"say": "Go to the kitchen table"},
    {"wait": 3.0},
    {"say": "What is your state?"},
    {"wait": 2.0},
    {"frame": "teleological"},
    {"say": "Where are you going?"},
    {"until": "arrived", "timeout": 60},
    {"say": "Where are you?"},
]


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record(tmp_path_factory.mktemp("renarrate") / "session.mcap", STEPS, flush=0.02)


@pytest.fixture(scope="module")
def mechanistic(source: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("renarrated") / "mechanistic.mcap"
    result = renarrate(source, "mechanistic", out, transcript=out.with_suffix(".jsonl"))
    return out, result


def raw(path: Path) -> list[tuple[str, int, bytes]]:
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages(log_time_order=False)]


def payloads(path: Path, topic: str) -> list[dict]:
    return [m.payload for m in read_messages(path, topics={topic})]


def test_behaviour_is_copied_byte_for_byte(source: Path, mechanistic: tuple[Path, dict]) -> None:
    out, result = mechanistic
    ours = [m for m in raw(out) if m[0] in BEHAVIOUR]
    theirs = [m for m in raw(source) if m[0] in BEHAVIOUR]
    assert ours == theirs
    assert any(topic == "/ground_truth" for topic, _, _ in ours)
    assert result["truncated"] is None


def test_user_decisions_are_kept_and_robot_lines_change_frame(source: Path, mechanistic: tuple[Path, dict]) -> None:
    out, result = mechanistic
    before, after = payloads(source, "/chat"), payloads(out, "/chat")
    assert [(x["t"], x["role"]) for x in before] == [(x["t"], x["role"]) for x in after]
    users = [(a, b) for a, b in zip(before, after, strict=True) if a["role"] == "user"]
    assert users and all((a["text"], a["decision"]) == (b["text"], b["decision"]) for a, b in users)
    robots = [(a, b) for a, b in zip(before, after, strict=True) if a["role"] == "robot"]
    assert len(robots) == result["robot_lines"] == result["regenerated"] >= 4
    for a, b in robots:
        assert b["frame"] == "mechanistic" and b["original_frame"] == a["frame"]
        assert (a["state"], a["situation"], a["t"]) == (b["state"], b["situation"], b["t"])
        assert a["text"] != b["text"]
    assert {a["frame"] for a, _ in robots} == {"intentional", "teleological"}
    assert result["source_frames"] == ["intentional", "teleological"]


def test_new_lines_pass_the_audit(mechanistic: tuple[Path, dict]) -> None:
    out, result = mechanistic
    assert result["audit"]["mechanistic"]["in_frame"] == 1.0
    assert result["audit"]["mechanistic"]["grounded"] == 1.0
    report = audit_recording(out)
    assert report["ok"] and set(report["frames"]) == {"mechanistic"}


def test_output_is_one_frame_throughout(source: Path, mechanistic: tuple[Path, dict]) -> None:
    out, result = mechanistic
    assert any(e["type"] == "frame_changed" for e in payloads(source, "/events"))
    assert not any(e["type"] == "frame_changed" for e in payloads(out, "/events"))
    assert not any(tr["event"]["type"] == "frame_changed" for tr in payloads(out, "/bdi/transition"))
    assert [f["frame"] for f in payloads(out, "/frame")] == ["mechanistic"]
    assert {k["frame"] for k in payloads(out, "/bdi/state")} == {"mechanistic"}
    assert {line["frame"] for line in payloads(out, "/chat")} == {"mechanistic"}
    # Everything else on /events and /bdi/transition is the source's, in order.
    src_events = [e for e in payloads(source, "/events") if e["type"] != "frame_changed"]
    assert payloads(out, "/events") == src_events
    assert result["dropped"] == 3  # the frame_changed event, its transition and the second /frame


def test_metadata_names_the_new_frame_and_the_source(source: Path, mechanistic: tuple[Path, dict]) -> None:
    out, _ = mechanistic
    before, after = read_metadata(source), read_metadata(out)
    assert after["frame"] == "mechanistic" and after["frame_policy"] == "renarrated"
    assert json.loads(after["renarrated_from"]) == {"file": source.name, "sha256": sha256_file(source)}
    assert after["renarrated_backend"] == "rules"
    assert {k: v for k, v in after.items() if k in before and k not in ("frame", "frame_policy")} == {
        k: v for k, v in before.items() if k not in ("frame", "frame_policy")
    }


def test_output_is_a_complete_ros2_recording(source: Path, mechanistic: tuple[Path, dict]) -> None:
    out, result = mechanistic
    info = inspect(out)
    assert info["complete"] and info["message_count"] == result["messages"]
    assert info["message_count"] == inspect(source)["message_count"] - result["dropped"]
    with open(out, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary.statistics is not None and len(summary.chunk_indexes) > 1
    with AnyReader([out]) as reader:  # an independent reader builds the types from the file
        for conn, _, data in reader.messages():
            reader.deserialize(data, conn.msgtype)


def test_transcript_is_the_new_chat(mechanistic: tuple[Path, dict]) -> None:
    out, result = mechanistic
    lines = [json.loads(x) for x in Path(result["transcript"]).read_text().splitlines()]
    assert lines == payloads(out, "/chat")


def test_recorded_frame_is_reproduced_until_the_switch(source: Path, tmp_path: Path) -> None:
    """Rules, same seed, same frame: the lines said before the frame switch come back word for word."""
    renarrate(source, "intentional", tmp_path / "i.mcap")
    before, after = payloads(source, "/chat"), payloads(tmp_path / "i.mcap", "/chat")
    pairs = [(a, b) for a, b in zip(before, after, strict=True) if a["role"] == "robot"]
    intentional = [(a, b) for a, b in pairs if a["frame"] == "intentional"]
    assert intentional and all(a["text"] == b["text"] for a, b in intentional)
    assert all(b["frame"] == "intentional" for _, b in pairs)


def test_truncated_source_is_renarrated_up_to_the_damage(source: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    data = source.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    result = renarrate(cut, "teleological", tmp_path / "t.mcap")
    assert result["truncated"]
    info = inspect(tmp_path / "t.mcap")
    assert info["complete"]
    assert 0 < info["message_count"] < inspect(source)["message_count"]
    assert {line["frame"] for line in payloads(tmp_path / "t.mcap", "/chat")} == {"teleological"}


def test_bad_arguments(source: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="new file"):
        renarrate(source, "mechanistic", source)
    with pytest.raises(ValueError, match="unknown frame"):
        renarrate(source, "poetic", tmp_path / "x.mcap")
    with pytest.raises(BackendError):
        renarrate(source, "mechanistic", tmp_path / "x.mcap", llm="nonsense")
    bad = tmp_path / "notes.txt"
    bad.write_text("not a recording")
    with pytest.raises(RecordingError, match="not an MCAP"):
        renarrate(bad, "mechanistic", tmp_path / "x.mcap")
    assert not (tmp_path / "x.mcap").exists()


def test_decision_from_dict() -> None:
    d = decision_from_dict({"action": "chat", "target": None}, "answer_position")
    assert d is not None and d.query == "position"
    d = decision_from_dict({"action": "move", "target": "bed", "mentioned": "", "random_choice": True}, "move_random")
    assert d is not None and d.random_choice and d.target == "bed"
    assert decision_from_dict(None) is None
    assert decision_from_dict({"action": "dance"}) is None
