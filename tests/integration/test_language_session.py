"""A session in Italian (``mentalist run --language it``, ``study lab --language it``): the robot's
lines come from prompts/phrasings.it.toml, pass the Italian audit, write numbers 0,22; the
recording names the language; an unknown language is one line on the command line."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from core.language.audit import audit_transcript, audit_utterance
from core.paths import source_root
from core.recording.reader import inspect
from core.session.builder import SessionConfig, build_session


def test_a_session_in_italian_speaks_italian_and_its_recording_says_so(tmp_path: Path) -> None:
    out = tmp_path / "it.mcap"
    session = build_session(
        SessionConfig("small_house", 1, "mechanistic", llm="rules", record_to=out, realtime=False, language="it")
    )
    core = session.core
    assert core.say("Vai al tavolo della cucina").target == "table"  # the session reads Italian
    for _ in range(20):
        core.tick()
    lines = [core.speak(situation) for situation in ("answer_position", "answer_state", "answer_goal")]
    transcript = list(core.transcript)
    core.close()
    for utt in lines:
        assert utt is not None and audit_utterance(utt.text, utt.frame, utt.snapshot, language="it").ok, utt.text
        assert re.search(r"\d,\d", utt.text) and not re.search(r"\d\.\d", utt.text), utt.text
        assert re.search(r"\b(Odometria|odometria|posa|Stato|stato|waypoint|Posa)\b", utt.text), utt.text
    # the English audit does not pass an Italian line: the lexicons are the language's
    assert not all(audit_utterance(u.text, u.frame, u.snapshot).ok for u in lines)
    assert inspect(out)["metadata"]["language"] == "it"
    # every robot line of the transcript names its language, and the audit of a recording reads it so
    robot = [line for line in transcript if line["role"] == "robot"]
    assert len(robot) >= 4 and {line["language"] for line in robot} == {"it"}
    summary = audit_transcript(transcript)
    assert summary and all(f["in_frame"] == f["grounded"] == f["facts"] == 1.0 for f in summary.values()), summary


def test_an_unknown_language_is_a_usage_error_in_one_line() -> None:
    for args in (
        ["run", "--language", "xx"],
        ["study", "lab", "--db", "sqlite://", "--participant", "p1", "--language", "de"],
    ):
        done = subprocess.run(
            [sys.executable, "-m", "tui.cli", *args], cwd=source_root(), capture_output=True, text=True, timeout=120
        )
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 2 and len(lines) == 1 and "language" in lines[0], done.stderr


def test_a_set_in_italian_takes_the_italian_instruments_beside_the_file_given(tmp_path: Path) -> None:
    from core.study.instruments import DEFAULT_FILE, InstrumentsError, load_for_language, load_instruments

    italian = load_for_language(load_instruments(), "it")
    assert italian.source.name == "default.it.toml" and italian.language == "it"
    assert [g.id for g in italian.godspeed] == [g.id for g in load_instruments().godspeed]  # the data line up
    custom = tmp_path / "custom.toml"
    custom.write_bytes(DEFAULT_FILE.read_bytes())
    try:
        load_for_language(load_instruments(custom), "it")
    except InstrumentsError as exc:
        assert "custom.it.toml: no such file" in str(exc) and "\n" not in str(exc)
    else:
        raise AssertionError("an Italian set served with English instruments and no Italian file beside them")
