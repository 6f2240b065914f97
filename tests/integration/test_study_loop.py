"""The whole study loop as a researcher types it, each command on what the one before really wrote.

``stimuli build`` -> ``stimuli check`` -> ``study serve`` (uvicorn, a subprocess) -> ``study simulate
--effect`` -> one participant in headless Chromium -> ``study export`` -> ``study report`` (the
planted effect recovered) -> ``study lab`` (the Textual app, driven by its pilot) on the same
database -> ``study report`` again, counting the lab participant; on SQLite and on a PostgreSQL
server the test starts. Then ``study pilot`` on the paper's study file, which does it all in one.
"""

from __future__ import annotations

import asyncio
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from core.formats.responses import PARTICIPANTS, RESPONSES, ParticipantRow, ResponseRow, read_rows
from core.formats.stimulus_set import read_lists, read_manifest
from core.study.analysis import term
from tests.support.lab import answer_rows
from tests.support.study_build import PAPER, STUDY
from web.testing import free_port, new_database, postgres_server

ROOT = Path(__file__).resolve().parents[2]
MENTALIST = [sys.executable, "-m", "tui.cli"]
TOKEN = "loop-token-0123456789"
LISTS = 16  # the small study's: 2 task orders x 4 cells, for each of its 2 frames
BOTS = 96  # 6 per list
EFFECT = 20.0
CUES = re.compile(r"intentional|teleological|mechanistic|\bbare\b|plan_view|front_view|\.mp4|fallback", re.I)

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("study-loop")]


def mentalist(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    """``mentalist ARGS`` as a user runs it; a failure shows what it printed."""
    run = subprocess.run([*MENTALIST, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    assert run.returncode == 0, (args, run.stdout[-3000:], run.stderr[-3000:])
    assert "Traceback" not in run.stderr, run.stderr[-3000:]
    return run


def mentalist_json(*args: str, timeout: float = 600) -> dict:
    """``mentalist ARGS --json``: its whole stdout is one JSON document."""
    return json.loads(mentalist(*args, "--json", timeout=timeout).stdout)


class Served:
    """``mentalist study serve SET --db URL`` running until the block ends (then Ctrl-C, as a user stops it)."""

    def __init__(self, set_dir: Path, db_url: str) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        cmd = [*MENTALIST, "study", "serve", str(set_dir), "--db", db_url, "--port", str(self.port), "--token", TOKEN]
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

    def __enter__(self) -> Served:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise AssertionError(f"study serve exited: {self.proc.stdout.read()}")
            try:
                if httpx.get(self.url + "/", timeout=1).status_code == 200:
                    return self
            except httpx.TransportError:
                time.sleep(0.1)
        raise AssertionError("study serve did not answer")

    def __exit__(self, *exc: object) -> None:
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``mentalist stimuli build`` of the small study into a fresh folder, then ``stimuli check`` of it."""
    out = tmp_path_factory.mktemp("loop") / "stimuli"
    summary = mentalist_json("stimuli", "build", str(STUDY), "--out", str(out), "--quiet")
    assert summary["out"] == str(out) and summary["lists"] == LISTS and summary["items"] == 6
    checked = mentalist_json("stimuli", "check", str(out))
    assert checked["ok"] and checked["audited"] == 4 and checked["problems"] == []
    return out


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request: pytest.FixtureRequest, tmp_path: Path):
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'study.db'}"
    else:
        with postgres_server() as prefix:
            yield new_database(prefix)


async def _lab_participant(db_url: str, tmp_path: Path) -> str:
    """``mentalist study lab --db URL --participant LAB01``: the app driven by Textual's pilot, chat then answers."""
    from textual.widgets import Input

    from tui.lab.questionnaire import QuestionnaireScreen
    from tui.lab.run import build_lab
    from tui.lab.widgets.differential import Differential

    launch = build_lab(db_url=db_url, participant="LAB01", world="small_house", llm="rules",
                       recordings=tmp_path / "rec", minutes=30, speed=20.0)  # fmt: skip
    app = launch.app
    try:
        async with app.run_test(size=(140, 44)) as pilot:
            box = app.query_one("#chat-input", Input)
            box.focus()
            box.value = "Go to the sofa"
            await pilot.press("enter")
            await pilot.pause(0.5)
            await pilot.press("ctrl+q")
            deadline = time.monotonic() + 120
            while not isinstance(app.screen, QuestionnaireScreen):
                assert time.monotonic() < deadline, "the questionnaire did not open"
                await pilot.pause(0.05)
            await pilot.pause(0.2)
            await pilot.press("tab", "enter")  # Continue without moving the slider: refused
            await pilot.pause(0.2)
            await pilot.press("shift+tab", *["right"] * 30, "tab", "enter")
            await pilot.pause(0.3)
            layout = app.lab.layout(app.assignment)
            assert len(list(app.screen.query(Differential))) == len(layout["rows"])
            await answer_rows(pilot, app, "4")
            await pilot.pause(0.3)
            await pilot.press(*"It wanted to sit down", "tab", "enter")
            await pilot.pause(0.3)
            assert app.screen.finished
    finally:
        launch.close()
    return app.assignment.frame


async def test_the_study_loop_through_the_command_line(built: Path, db_url: str, tmp_path: Path) -> None:
    from web.participant import take_study

    manifest, _ = read_manifest(built)
    rows = read_lists(built / "lists.csv")
    with Served(built, db_url) as server:
        bots = mentalist_json("study", "simulate", server.url, "--participants", str(BOTS),
                              "--effect", f"intentional={EFFECT:g}", "--token", TOKEN, "--seed", "5",
                              "--concurrency", "1")  # one at a time: the lists in turn, the ratings seeded  # fmt: skip
        assert bots["completed"] == BOTS and set(bots["lists"].values()) == {BOTS // LISTS}
        person = await asyncio.to_thread(take_study, server.url, prolific_pid="chromium-loop")
    assert person.completion_code and person.items == 2
    assert all(r.startswith(server.url) for r in person.requests)
    assert not any(CUES.search(text) for text in person.texts)  # nothing on screen cues the condition

    export = tmp_path / "export"
    mentalist("study", "export", "--db", db_url, "--out", str(export))
    responses = read_rows(export / RESPONSES, ResponseRow)
    people = read_rows(export / PARTICIPANTS, ParticipantRow)
    assert len(people) == BOTS + 1 and {p.status for p in people} == {"completed"}
    served = {(r.task, r.condition, r.view, r.item) for r in rows}
    assert {(r.task, r.condition, r.view, r.item) for r in responses} <= served  # what the set's lists hold
    assert {r.item for r in responses} <= {i.item for i in manifest.items}
    codebook = json.loads((export / "codebook.json").read_text())
    assert list(codebook["files"][RESPONSES]["columns"]) == list(ResponseRow.model_fields)

    report = mentalist_json("study", "report", "--db", db_url, "--out", str(tmp_path / "report"))
    assert report["counts"]["participants"] == BOTS + 1
    # One bot at a time with a seed: the same ratings on every run and database (+20.3 and -0.3 here);
    # the bounds are two standard errors of the bots' noise (SD 100/6) wide.
    intentional = term(report["model"], "condition[intentional]")
    assert abs(intentional["estimate"] - EFFECT) < 12 and intentional["p"] < 0.05, intentional
    mechanistic = term(report["model"], "condition[mechanistic]")
    assert abs(mechanistic["estimate"]) < 12, mechanistic

    frame = await _lab_participant(db_url, tmp_path)
    again = mentalist_json("study", "report", "--db", db_url, "--out", str(tmp_path / "report2"))
    assert again["counts"]["participants"] == BOTS + 2
    assert again["counts"]["by_mode"] == {"web": BOTS + 1, "lab": 1}, again["counts"]
    assert frame in ("intentional", "teleological", "mechanistic")


@pytest.mark.xdist_group("study-pilot")  # the longest test: a worker of its own while the others run
def test_study_pilot_of_the_paper_study_recovers_the_planted_effect(tmp_path: Path) -> None:
    out = tmp_path / "pilot"
    args = ("study", "pilot", str(PAPER), "--out", str(out), "--participants", "48", "--effect", "intentional=20",
            "--concurrency", "1")  # one bot at a time: the same data every run  # fmt: skip
    summary = mentalist_json(*args, timeout=1200)
    manifest, _ = read_manifest(out / "stimuli")
    assert summary["set"]["lists"] == manifest.lists.count == 48 and summary["set"]["items"] == 16
    assert summary["bots"]["completed"] == 48 and summary["server"]["stopped"]
    assert summary["export"]["participants"] == 48 and Path(summary["report"]["markdown"]).is_file()
    est = summary["estimates"]  # +20.2, -7.1, -3.0 here; about 3.1 points of standard error: bounds of three
    assert set(est) == {"intentional", "teleological", "mechanistic"}
    assert abs(est["intentional"]["estimate"] - 20) < 10 and est["intentional"]["p"] < 0.05, est
    for frame in ("teleological", "mechanistic"):
        assert abs(est[frame]["estimate"]) < 10, (frame, est[frame])
    # a second run reuses the set: nothing is built again, and the pilot starts on a fresh database
    # (8 bots: the export holds those 8 alone, not 56; the recovery was the first run's to show)
    again = mentalist_json(*args[:5], "--participants", "8", *args[7:], timeout=1200)
    assert sum(again["set"]["built"].values()) == 0 and again["bots"]["completed"] == 8
    assert again["export"]["participants"] == 8
    assert os.path.getsize(out / "pilot.db") > 0
