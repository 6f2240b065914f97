"""`mentalist study ...` on bad input: one clear line naming the file or field, exit status 2, no traceback."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from core.study.instruments import DEFAULT_FILE, InstrumentsError, load_instruments
from core.study.stimulus_set import StimulusSetError, load_stimulus_set
from tui.cli import main


def run(capsys, *argv: str) -> tuple[int, str]:
    rc = main(list(argv))
    err = capsys.readouterr().err.strip()
    return rc, err


def test_serve_refuses_what_it_cannot_serve(capsys, tmp_path: Path, set_dir: Path) -> None:
    rc, err = run(capsys, "study", "serve", str(tmp_path / "nope"))
    assert rc == 2 and err.count("\n") == 0 and "not a folder" in err
    rc, err = run(capsys, "study", "serve", str(set_dir), "--db", "nosuch://x", "--port", "1")
    assert rc == 2 and "Traceback" not in err
    rc, err = run(capsys, "study", "serve", str(set_dir), "--db", "nosuch://x", "--port", "0")
    assert rc == 2 and "--port" in err
    rc, err = run(capsys, "study", "serve", str(set_dir), "--db", "nosuch://x", "--port", "18999")
    assert rc == 2 and "--db" in err and err.count("\n") == 0
    rc, err = run(capsys, "study", "serve", str(set_dir), "--instruments", str(tmp_path / "x.toml"), "--port", "18999")
    assert rc == 2 and "x.toml" in err


def test_simulate_and_export_refuse_bad_arguments(capsys, tmp_path: Path) -> None:
    rc, err = run(capsys, "study", "simulate", "localhost:1", "--participants", "1", "--token", "t")
    assert rc == 2 and "URL" in err
    rc, err = run(capsys, "study", "simulate", "http://127.0.0.1:1", "--participants", "1")
    assert rc == 2 and "--token" in err
    rc, err = run(
        capsys, "study", "simulate", "http://127.0.0.1:1", "--participants", "1", "--token", "t", "--effect", "x"
    )
    assert rc == 2 and "FRAME=DELTA" in err
    rc, err = run(capsys, "study", "export", "--db", f"sqlite:///{tmp_path / 'none.db'}", "--out", str(tmp_path / "o"))
    assert rc == 2 and "no such database file" in err and not (tmp_path / "none.db").exists()


def test_a_damaged_set_is_refused_with_the_file_and_the_fix(set_dir: Path, tmp_path: Path) -> None:
    bad = tmp_path / "set"
    shutil.copytree(set_dir, bad)
    (bad / "sofa" / "plan_view.mp4").write_bytes(b"not the video")
    with pytest.raises(StimulusSetError, match=r"plan_view.mp4: does not match its sha256"):
        load_stimulus_set(bad)
    shutil.copyfile(set_dir / "sofa" / "plan_view.mp4", bad / "sofa" / "plan_view.mp4")
    lists = (bad / "lists.csv").read_text()
    (bad / "lists.csv").write_text(lists.replace("table/plan_view.mp4", "../../etc/passwd", 1))
    with pytest.raises(StimulusSetError, match="not a relative path inside the set"):
        load_stimulus_set(bad)
    (bad / "lists.csv").write_text(lists.replace("list_id", "list", 1))
    with pytest.raises(StimulusSetError, match="column"):
        load_stimulus_set(bad)
    (bad / "lists.csv").write_text(lists)
    manifest = json.loads((bad / "manifest.json").read_text())
    del manifest["files"]["sofa/mechanistic/subtitles.vtt"]
    (bad / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(StimulusSetError, match=r"not in manifest\.json"):
        load_stimulus_set(bad)


def test_instruments_files_are_checked(tmp_path: Path) -> None:
    ins = load_instruments()
    assert len(ins.godspeed) == 16 and {g.scale for g in ins.godspeed} == {
        "anthropomorphism",
        "animacy",
        "perceived_intelligence",
    }
    text = DEFAULT_FILE.read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("start = 50", "start = 500"))
    with pytest.raises(InstrumentsError, match=r"\[ist\]"):
        load_instruments(bad)
    bad.write_text(text.replace('scales = ["anthropomorphism"', 'scales = ["charm"'))
    with pytest.raises(InstrumentsError, match="charm"):
        load_instruments(bad)
    bad.write_text(text.replace("expected = 4", "expected = 7"))
    with pytest.raises(InstrumentsError, match="expected must be 1 to 5"):
        load_instruments(bad)
