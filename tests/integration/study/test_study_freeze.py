"""``mentalist study freeze`` as a researcher runs it: a frozen set serves unchanged, refuses a changed
file, and the report says whether its data came from a frozen design and prints the hashes.

Each test copies the small test set (built once by the real builder, :mod:`tests.support.study_build`)
before it freezes or changes it; the participants are the real bots (``study simulate``) on the real
server (``study serve`` in a subprocess).
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from core.formats.analysis import DEFAULT_FILE as ANALYSIS
from core.formats.analysis import load_analysis
from core.formats.freeze import FREEZE, read_freeze
from core.formats.stimulus_set import MANIFEST, read_manifest
from core.paths import source_root
from core.study.instruments import DEFAULT_FILE as INSTRUMENTS
from tests.support.study_build import BUILD_DIR, bilingual, reference
from web.testing import Server, free_port

ROOT = source_root()
MENTALIST = [sys.executable, "-m", "tui.cli"]
TOKEN = "freeze-token-0123456789"

pytestmark = pytest.mark.slow  # real servers and reports in subprocesses: about 30 s of CPU in all


def run(*args: str) -> subprocess.CompletedProcess:
    """``mentalist ARGS`` as a user types it (never a traceback, whatever the exit status)."""
    done = subprocess.run([*MENTALIST, *args], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert "Traceback" not in done.stderr, done.stderr[-3000:]
    return done


def ok_json(*args: str) -> dict:
    done = run(*args, "--json")
    assert done.returncode == 0, (args, done.stdout[-2000:], done.stderr[-2000:])
    return json.loads(done.stdout)


@pytest.fixture
def set_copy(tmp_path: Path) -> Path:
    """The built test set, copied (without the build's state) so a test may freeze and change it."""
    out = tmp_path / "set"
    shutil.copytree(reference()[0], out, ignore=shutil.ignore_patterns(BUILD_DIR))
    return out


@pytest.fixture
def instruments(tmp_path: Path) -> Path:
    """A copy of the shipped instruments (a test may change it)."""
    path = tmp_path / "instruments.toml"
    shutil.copyfile(INSTRUMENTS, path)
    return path


def freeze(set_dir: Path, instruments: Path) -> dict:
    return ok_json("study", "freeze", str(set_dir), "--analysis", str(ANALYSIS), "--instruments", str(instruments))


def bots(db_url: str, set_dir: Path, n: int, seed: int) -> None:
    """``study serve`` the set, ``study simulate`` n bots one at a time, stop the server."""
    with Server(set_dir, db_url, TOKEN) as server:
        done = ok_json("study", "simulate", server.url, "--participants", str(n), "--token", TOKEN,
                       "--seed", str(seed), "--concurrency", "1")  # fmt: skip
    assert done["completed"] == n


def serve_refused(set_dir: Path, db_url: str, *more: str) -> str:
    """``study serve`` that must refuse before it listens: exit 2 and one line on stderr; returns it."""
    done = run("study", "serve", str(set_dir), "--db", db_url, "--port", str(free_port()), *more)
    assert done.returncode == 2, (done.stdout, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    return lines[0]


def test_freeze_records_every_file_the_set_lists_and_the_settings(set_copy: Path, instruments: Path) -> None:
    done = freeze(set_copy, instruments)
    record, raw = read_freeze(set_copy)
    manifest, manifest_raw = read_manifest(set_copy)
    assert (
        done["sha256"]
        == hashlib.sha256(raw).hexdigest()
        == hashlib.sha256((set_copy / FREEZE).read_bytes()).hexdigest()
    )
    assert record.set.manifest_sha256 == hashlib.sha256(manifest_raw).hexdigest()
    assert record.set.files == manifest.files and len(record.set.files) == done["set"]["files"] > 10
    assert record.instruments.sha256 == hashlib.sha256(instruments.read_bytes()).hexdigest()
    assert record.analysis.sha256 == hashlib.sha256(ANALYSIS.read_bytes()).hexdigest()
    assert record.analysis.settings == load_analysis(ANALYSIS)
    assert record.frozen_at.endswith("Z") and record.code.sha256
    again = freeze(set_copy, instruments)  # freezing again replaces the record, and says so
    assert again["replaces"] == done["sha256"]
    # the freeze is about the set, not part of it: the manifest (the set's identity) is unchanged
    assert read_manifest(set_copy)[1] == manifest_raw and FREEZE not in manifest.files


@pytest.mark.parametrize("what", ["subtitles", "video"])
def test_serve_refuses_a_frozen_set_whose_file_changed(
    set_copy: Path, instruments: Path, tmp_path: Path, what: str
) -> None:
    freeze(set_copy, instruments)
    manifest, _ = read_manifest(set_copy)
    item = next(i for i in manifest.items if i.explained)
    view = next(iter(item.views.values()))
    rel = view.subtitles_vtt if what == "subtitles" else view.video
    with (set_copy / rel).open("ab") as f:
        f.write(b"\n")  # one byte more: what an editor's save or a re-encode would do
    line = serve_refused(set_copy, f"sqlite:///{tmp_path / 'study.db'}", "--instruments", str(instruments))
    assert rel in line and "frozen" in line and MANIFEST not in line, line


def test_serve_refuses_other_instruments_than_the_frozen_ones(
    set_copy: Path, instruments: Path, tmp_path: Path
) -> None:
    freeze(set_copy, instruments)
    with instruments.open("a", encoding="utf-8") as f:
        f.write("\n# a change after the freeze\n")
    line = serve_refused(set_copy, f"sqlite:///{tmp_path / 'study.db'}", "--instruments", str(instruments))
    assert str(instruments) in line and "frozen" in line, line
    assert not (tmp_path / "study.db").exists()  # refused before the database was made


def test_a_bilingual_freeze_holds_each_languages_instruments_and_serve_refuses_a_changed_one(
    tmp_path: Path,
) -> None:
    """A set of two languages shows each participant their language's instruments: the freeze holds
    both files, and a change to the Italian one after the freeze is refused by name."""
    set_dir = tmp_path / "set"
    shutil.copytree(bilingual()[0], set_dir, ignore=shutil.ignore_patterns(BUILD_DIR))
    instruments, italian = tmp_path / "instruments.toml", tmp_path / "instruments.it.toml"
    shutil.copyfile(INSTRUMENTS, instruments)
    shutil.copyfile(INSTRUMENTS.with_name("default.it.toml"), italian)
    done = freeze(set_dir, instruments)
    record, _ = read_freeze(set_dir)
    assert done["instruments"]["file"] == str(instruments)
    assert record.instruments_of("en").sha256 == hashlib.sha256(instruments.read_bytes()).hexdigest()
    assert record.instruments_of("it").file == str(italian)
    assert record.instruments_of("it").sha256 == hashlib.sha256(italian.read_bytes()).hexdigest()
    with italian.open("a", encoding="utf-8") as f:
        f.write("\n# a change after the freeze\n")
    line = serve_refused(set_dir, f"sqlite:///{tmp_path / 'study.db'}", "--instruments", str(instruments))
    assert str(italian) in line and "frozen" in line, line


def test_report_says_whether_the_data_came_from_a_frozen_design(
    set_copy: Path, instruments: Path, tmp_path: Path
) -> None:
    db_url = f"sqlite:///{tmp_path / 'study.db'}"
    bots(db_url, set_copy, 2, seed=1)  # served before the freeze
    with sqlite3.connect(tmp_path / "study.db") as src, sqlite3.connect(tmp_path / "old.db") as old:
        src.backup(old)  # unfrozen data, for the last check (as a database of the schema before freezes)

    frozen = freeze(set_copy, instruments)
    bots(db_url, set_copy, 2, seed=2)  # the same database, served frozen (the default instruments: the same bytes)
    other = tmp_path / "other_analysis.toml"  # a report analysed otherwise than frozen says so
    other.write_text(ANALYSIS.read_text(encoding="utf-8").replace("alpha = 0.05", "alpha = 0.01"), encoding="utf-8")
    p = ok_json("study", "report", "--db", db_url, "--out", str(tmp_path / "r2"), "--analysis", str(other))[
        "provenance"
    ]
    assert p["status"] == "partly frozen" and p["participants"] == {"served": 4, "frozen": 2, "not_frozen": 2}
    assert p["by_freeze"] == {frozen["sha256"]: 2} and p["freezes"][0]["analysis_as_frozen"] is False
    assert "differ from the frozen ones" in (tmp_path / "r2" / "report.md").read_text()
    assert run("study", "export", "--db", db_url, "--out", str(tmp_path / "export")).returncode == 0
    design = json.loads((tmp_path / "export" / "codebook.json").read_text())["design"]  # the shared data say so too
    assert design["status"] == "partly frozen" and design["freezes"][0]["sha256"] == frozen["sha256"]
    assert design["freezes"][0]["analysis"]["sha256"] == frozen["analysis"]["sha256"]

    fresh = f"sqlite:///{tmp_path / 'fresh.db'}"
    bots(fresh, set_copy, 2, seed=3)
    p = ok_json("study", "report", "--db", fresh, "--out", str(tmp_path / "r3"))["provenance"]
    assert p["status"] == "frozen" and p["participants"]["frozen"] == 2
    (f,) = p["freezes"]
    assert f["sha256"] == frozen["sha256"] and f["set"]["manifest_sha256"] == frozen["set"]["manifest_sha256"]
    assert f["instruments"]["sha256"] == frozen["instruments"]["sha256"]
    assert f["analysis"]["sha256"] == frozen["analysis"]["sha256"] and f["analysis_as_frozen"] is True
    md = (tmp_path / "r3" / "report.md").read_text()
    assert "a **frozen** study" in md
    for digest in (frozen["sha256"], frozen["set"]["manifest_sha256"], frozen["instruments"]["sha256"],
                   frozen["analysis"]["sha256"]):  # fmt: skip
        assert digest in md

    with sqlite3.connect(tmp_path / "old.db") as conn:  # the tables as the version before freezes wrote them
        conn.execute("DROP INDEX ix_participants_freeze_sha256")
        conn.execute("ALTER TABLE participants DROP COLUMN freeze_sha256")
        conn.execute("DROP TABLE freezes")
    p = ok_json("study", "report", "--db", f"sqlite:///{tmp_path / 'old.db'}", "--out", str(tmp_path / "r4"))
    assert p["provenance"]["status"] == "not frozen" and p["provenance"]["freezes"] == []
    assert p["counts"]["participants"] == 2 and "was **not frozen**" in (tmp_path / "r4" / "report.md").read_text()


def test_a_frozen_design_is_reported_with_its_frozen_settings(set_copy: Path, tmp_path: Path) -> None:
    """``study report`` without ``--analysis`` analyses by the settings the freeze holds, not the shipped ones."""
    settings = tmp_path / "preregistered.toml"
    settings.write_text(ANALYSIS.read_text(encoding="utf-8").replace("alpha = 0.05", "alpha = 0.01"), encoding="utf-8")
    frozen = ok_json("study", "freeze", str(set_copy), "--analysis", str(settings))
    db_url = f"sqlite:///{tmp_path / 'study.db'}"
    bots(db_url, set_copy, 2, seed=4)
    settings.unlink()  # the report needs no copy of the file: the database keeps the freeze
    report = ok_json("study", "report", "--db", db_url, "--out", str(tmp_path / "r"))
    assert report["analysis"]["tests"]["alpha"] == 0.01, report["analysis"]
    assert frozen["sha256"][:12] in report["analysis"]["file"] and "frozen" in report["analysis"]["file"]
    assert report["provenance"]["freezes"][0]["analysis_as_frozen"] is True
