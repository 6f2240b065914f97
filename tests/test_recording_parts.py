"""The recording's shared parts: JSON sanitising, the CDR string codec, the recorder's declared interface."""

from __future__ import annotations

import inspect
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from core.language.types import Decision, Frame
from core.nav.status import GoalStatus
from core.recording.cdr import decode_string_message, encode_string_message
from core.recording.errors import MCAP_MAGIC
from core.recording.interfaces import SessionRecorder
from core.recording.jsonsafe import json_safe
from core.recording.messages import STRING
from core.recording.writer import Recorder


@dataclass
class _Pose:
    x: float
    y: float


def test_json_safe_flattens_what_sessions_record() -> None:
    value = {
        "frame": Frame.MECHANISTIC,
        "status": GoalStatus.SUCCEEDED,
        "decision": Decision("move", "sofa", reason="named"),
        "pose": _Pose(1.0, math.nan),
        "ranges": np.array([0.5, np.inf], dtype=np.float32),
        "count": np.int64(3),
        "seen": {"a"},
        "pair": (1, -math.inf),
        7: object.__new__(object),
    }
    out = json_safe(value)
    assert out["frame"] == "mechanistic" and type(out["frame"]) is str
    assert out["status"] == 4 and type(out["status"]) is int
    assert out["decision"] == {"action": "move", "target": "sofa"}  # its own to_dict, not every field
    assert out["pose"] == {"x": 1.0, "y": None}
    assert out["ranges"] == [0.5, None]
    assert out["count"] == 3 and type(out["count"]) is int
    assert out["seen"] == ["a"]
    assert out["pair"] == [1, None]
    assert out["7"].startswith("<object object")  # unknown: its str, keys as strings
    json.dumps(out, allow_nan=False)


_json_like = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8) | st.sampled_from(list(Frame)),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner, max_size=4),
    max_leaves=20,
)


@given(_json_like)
def test_json_safe_output_is_strict_json_and_a_fixed_point(value: object) -> None:
    out = json_safe(value)
    json.dumps(out, allow_nan=False)  # raises on NaN or an unknown type
    assert json_safe(out) == out


@pytest.mark.parametrize("text", ["", "plain", '{"t": 1.5, "text": "Ça va — 机器人"}', "a\x00b"])
def test_the_cdr_string_codec_round_trips_and_matches_ros2(text: str) -> None:
    data = encode_string_message(text)
    assert decode_string_message(data) == text
    decoder = DecoderFactory().decoder_for("cdr", _string_schema())
    if "\x00" not in text:  # ROS strings end at the first NUL
        assert decoder(data).data == text


def test_the_cdr_string_decoder_refuses_other_bytes() -> None:
    with pytest.raises(ValueError, match="little-endian CDR"):
        decode_string_message(b"\x00\x00\x00\x00\x01\x00\x00\x00\x00")  # big-endian header
    with pytest.raises(ValueError, match="little-endian CDR"):
        decode_string_message(b"\x00\x01\x00")


def test_the_recorder_writes_json_with_the_one_string_codec(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    payload = {"frame": Frame.TELEOLOGICAL, "x": math.nan, "text": "hé"}
    with Recorder(path, {}) as rec:
        rec.json(0.5, "/chat", payload)
    data = path.read_bytes()
    assert data.startswith(MCAP_MAGIC) and data.endswith(MCAP_MAGIC)
    with open(path, "rb") as f:
        [(schema, _, message)] = list(make_reader(f).iter_messages())
    assert schema.name == STRING
    text = json.dumps(json_safe(payload), ensure_ascii=False, allow_nan=False)
    assert message.data == encode_string_message(text)
    assert json.loads(decode_string_message(message.data)) == {"frame": "teleological", "x": None, "text": "hé"}


def test_the_recorder_is_a_session_recorder(tmp_path: Path) -> None:
    with Recorder(tmp_path / "s.mcap", {}) as rec:
        assert isinstance(rec, SessionRecorder)
    # Every declared call exists with the same leading parameters and defaults (Recorder may add more).
    for name, member in vars(SessionRecorder).items():
        if name.startswith("_") or not callable(member):
            continue
        declared = list(inspect.signature(member).parameters.values())
        actual = list(inspect.signature(getattr(Recorder, name)).parameters.values())
        assert [(p.name, p.default) for p in actual[: len(declared)]] == [(p.name, p.default) for p in declared], name
        assert all(p.default is not inspect.Parameter.empty for p in actual[len(declared) :]), name


def _string_schema():
    from mcap.records import Schema

    from core.recording.messages import MSGDEFS, SCHEMA_ENCODING

    return Schema(id=1, name=STRING, encoding=SCHEMA_ENCODING, data=MSGDEFS[STRING].encode())
