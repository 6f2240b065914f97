"""The lab app, driven with Pilot: the frame assigned and locked, never shown; the questionnaire; resume."""

from __future__ import annotations

import json
import re
import time

import pytest
from sqlalchemy import select
from textual.widgets import Input

from core.recording.reader import inspect
from core.session.session import SessionEvent
from core.study.db import Database, Event, Participant, Response
from core.study.lab import FRAMES, LabError, LabSession
from tests.support.lab import answer_rows
from tui.app import MentalistApp
from tui.lab.app import LabApp, QuestionnaireApp
from tui.lab.questionnaire import QuestionnaireScreen
from tui.lab.run import build_lab
from tui.lab.widgets.differential import Differential
from tui.widgets.frame_switcher import FrameSwitcher
from web.catalogue import lab_texts

SIZE = (140, 44)
# Every name and alias of every frame, and the markers the main app puts on a robot turn.
CUES = re.compile(
    r"\b(intentional|teleological|mechanistic|agentive|mentalistic|design|physical|frame|fallback|llm|rules|"
    r"embedded|smollm\w*)\b|\[(intentional|teleological|mechanistic)\]",
    re.IGNORECASE,
)


def _launch(tmp_path, participant: str, **kw):
    kw.setdefault("minutes", 30)
    return build_lab(db_url=f"sqlite:///{tmp_path / 'study.db'}", participant=participant, world="small_house",
                     llm="rules", recordings=tmp_path / "rec", speed=kw.pop("speed", 20.0), **kw)  # fmt: skip


def screen_text(app) -> str:
    """Every character on the screen now (what the participant can read)."""
    return "\n".join(strip.text for strip in app.screen._compositor.render_strips())


async def _type(pilot, text: str) -> None:
    inp = pilot.app.query_one("#chat-input", Input)
    inp.focus()
    inp.value = text
    await pilot.press("enter")


async def _search_palette(pilot, query: str, wait: float = 0.5) -> None:
    """``query`` in the open command palette's search box, as typing it would leave it: one change
    of the box (the palette searches on every change), not one pilot key press per character; each
    press waits for the app to go idle, which it never does while the sim runs (up to 2 s a key)."""
    from textual.command import CommandInput

    pilot.app.screen.query_one(CommandInput).value = query
    await pilot.pause(wait)


async def _wait_for(pilot, predicate, timeout: float = 180.0) -> None:  # generous: 2 loaded cores
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError("timed out waiting in the app")
        await pilot.pause(0.05)


async def test_frames_are_counterbalanced_locked_and_never_shown(tmp_path):
    seen = []
    for k in range(3):
        launch = _launch(tmp_path, f"P{k}")
        app = launch.app
        assert isinstance(app, LabApp)
        frame = app.assignment.frame
        seen.append(frame)
        try:
            async with app.run_test(size=SIZE) as pilot:
                assert not app.query(FrameSwitcher)
                await pilot.press("ctrl+t")
                await _type(pilot, "What is your state?")
                await _type(pilot, "Go to the kitchen table")
                await _wait_for(pilot, lambda app=app: any(u["situation"] == "arrived" for u in app.utterances))
                # what a model backend would add: a notice, a fallback line, a frame event
                app.session.core.notice("embedded model warming: the rules answer meanwhile")
                fallback = {"frame": frame, "text": "I believe I am here.", "source": "fallback", "situation": "x"}
                app.post_message(MentalistApp.SessionUpdate(SessionEvent("utterance", 0.0, fallback)))
                app.post_message(MentalistApp.SessionUpdate(SessionEvent("frame", 0.0, {"frame": frame})))
                await pilot.pause(0.5)
                assert app.session.core.frame.value == frame  # ctrl+t did nothing
                assert all(u["frame"] == frame for u in app.utterances)
                text = screen_text(app)
                assert "I believe I am here." in text and "robot:" in text
                assert not CUES.search(text), CUES.search(text)
                # the palette has no frame, world or recording commands
                await pilot.press("ctrl+p")
                await _search_palette(pilot, "frame")
                shown = screen_text(app).replace("frame", "", 1)  # the query typed into the palette
                assert not CUES.search(shown) and "world" not in shown.lower() and "record" not in shown.lower()
                await _search_palette(pilot, "stop")
                assert "Stop the robot" in screen_text(app)  # the palette does search: the test can fail
                await pilot.press("escape")
        finally:
            launch.close()
    assert sorted(seen) == sorted(FRAMES)  # least-filled first: three participants, three frames


async def test_questionnaire_keyboard_only_stored_in_the_study_db(tmp_path):
    launch = _launch(tmp_path, "P07")
    app = launch.app
    try:
        async with app.run_test(size=SIZE) as pilot:
            await _type(pilot, "Go to the sofa")
            await pilot.pause(0.5)
            await pilot.press("ctrl+q")
            await _wait_for(pilot, lambda: isinstance(app.screen, QuestionnaireScreen))
            # the recording is closed when the questionnaire opens, and names participant and frame
            info = inspect(launch.recording)
            assert info["complete"]
            meta = info["metadata"]["mentalist"] if "mentalist" in info["metadata"] else info["metadata"]
            assert meta["participant"] == "P07" and meta["assigned_frame"] == app.assignment.frame
            await pilot.pause(0.2)
            await pilot.press("tab", "enter")  # Continue without moving the slider: refused
            await pilot.pause(0.2)
            assert "move the slider" in screen_text(app)
            await pilot.press("shift+tab", *["right"] * 30, "tab", "enter")
            await pilot.pause(0.3)
            rows = list(app.screen.query(Differential))
            layout = app.lab.layout(app.assignment)
            assert len(rows) == len(layout["rows"])
            await answer_rows(pilot, app, "2")
            await pilot.pause(0.3)
            await pilot.press(*"It wanted to sit", "tab", "enter")
            await pilot.pause(0.3)
            assert app.screen.finished
            assert "Thank you" in screen_text(app)
            assert not CUES.search(screen_text(app))
    finally:
        launch.close()
    db = Database(f"sqlite:///{tmp_path / 'study.db'}")
    with db.session() as s:
        p = s.scalars(select(Participant)).one()
        rows = {r.measure: r for r in s.scalars(select(Response).where(Response.participant_id == p.id))}
        lab = s.scalars(select(LabSession)).one()
    db.close()
    assert p.status == "completed" and p.attention_passed is True and lab.stage == "complete"
    side = rows["ist_side"].value
    assert rows["ist_handle"].value == "80"
    assert rows["ist"].value == ("80" if side == "mentalistic_right" else "20")
    assert rows["why"].value == "It wanted to sit"
    assert rows["ist"].condition == lab.frame and rows["ist"].view == "live"
    assert sum(m.startswith("godspeed.") for m in rows) == len(layout["rows"]) - 1


async def test_a_second_start_resumes_the_questionnaire_and_a_third_is_refused(tmp_path):
    launch = _launch(tmp_path, "P08")
    app = launch.app
    frame = app.assignment.frame
    try:
        async with app.run_test(size=SIZE) as pilot:
            await pilot.press("ctrl+q")
            await _wait_for(pilot, lambda: isinstance(app.screen, QuestionnaireScreen))
            await pilot.pause(0.2)
            await pilot.press("left", "tab", "enter")  # the slider page stored, then the participant leaves
            await pilot.pause(0.3)
            assert app.screen.page == "godspeed"
    finally:
        launch.close()
    again = _launch(tmp_path, "P08")
    assert again.resumed and isinstance(again.app, QuestionnaireApp) and again.session is None
    assert again.app.questionnaire.assignment.frame == frame
    try:
        async with again.app.run_test(size=SIZE) as pilot:
            await pilot.pause(0.3)
            q = again.app.questionnaire
            assert q.page == "godspeed"  # not a new session, not the slider again
            layout = q.layout_
            for r in layout["rows"]:
                digit = (
                    str(q.ins.check(r["id"].removeprefix("attention.")).expected) if "attention." in r["id"] else "4"
                )
                await pilot.press(digit, "tab")
            await pilot.press("enter")
            await pilot.pause(0.3)
            await pilot.press("tab", "enter")
            await pilot.pause(0.3)
            assert q.finished
    finally:
        again.close()
    with pytest.raises(LabError, match="already completed"):
        _launch(tmp_path, "P08")
    db = Database(f"sqlite:///{tmp_path / 'study.db'}")
    with db.session() as s:
        kinds = [e.kind for e in s.scalars(select(Event).order_by(Event.id))]
        assert s.scalar(select(Participant).where(Participant.status == "completed")) is not None
        assert len(s.scalars(select(Participant)).all()) == 1
    db.close()
    assert kinds.count("lab_assigned") == 1 and "lab_resumed" in kinds and kinds[-1] == "lab_completed"


async def test_time_up_opens_the_questionnaire(tmp_path):
    launch = _launch(tmp_path, "P09", minutes=0.03)
    app = launch.app
    try:
        async with app.run_test(size=SIZE) as pilot:
            await _wait_for(pilot, lambda: isinstance(app.screen, QuestionnaireScreen), timeout=30)
            assert launch.session.core.closed
    finally:
        launch.close()
    db = Database(f"sqlite:///{tmp_path / 'study.db'}")
    with db.session() as s:
        ev = s.scalars(select(Event).where(Event.kind == "lab_questionnaire")).one()
    db.close()
    assert json.loads(ev.payload)["reason"] == "time_up"


def test_bad_participant_ids_and_db_are_one_line_errors(tmp_path, capsys):
    from tui.cli import main

    for argv, message in [
        (["--participant", "../../etc", "--db", f"sqlite:///{tmp_path / 'a.db'}"], "pseudonym"),
        (["--participant", "P1", "--db", "nosuch://x"], "not a database URL"),
        (["--participant", "P1", "--db", f"sqlite:///{tmp_path / 'a.db'}", "--world", "moon"], "moon"),
        (["--participant", "P1", "--db", f"sqlite:///{tmp_path / 'a.db'}", "--minutes", "0"], "--minutes"),
    ]:
        assert main(["study", "lab", *argv, "--llm", "rules"]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err


def test_participant_screen_snapshot(snap_compare, tmp_path):
    launch = _launch(tmp_path, "S01", seed=0)
    launch.session.paused = True
    app = launch.app
    app.clock = lambda: 0.0
    app.started = 0.0

    async def prepare(pilot):
        pilot.app.query_one("#chat-input", Input).cursor_blink = False
        # The camera pane's first frame, drawn now rather than at its timer's first tick (0.5 s in):
        # how soon a snapshot is taken after start-up depends on the Textual release.
        pilot.app._refresh_camera()
        await pilot.pause()

    try:
        assert snap_compare(app, terminal_size=SIZE, run_before=prepare)
    finally:
        launch.close()


def _english_parts() -> list[str]:
    """The fixed parts of the lab's English texts that its Italian texts do not share (phrases: a
    single word, "Camera", may be an Italian place's too), and the English buttons."""
    italian = " ".join(lab_texts("it").values())
    parts = {p.strip(" .,:;…'") for v in lab_texts("en").values() for p in re.split(r"\{\w+\}", v)}
    return [*sorted(p for p in parts if " " in p and p not in italian), "Continue", "Close"]


async def test_the_lab_speaks_the_study_language(tmp_path):
    """``--language it``: the chat's screen, the palette and every questionnaire page in Italian, no English text."""
    from core.study.instruments import instruments_path, load_instruments

    it = lab_texts("it")
    ins_en, ins_it = load_instruments(), load_instruments(instruments_path(None, "it"))
    english = [*_english_parts(), ins_en.ist["prompt"], ins_en.godspeed_prompt, ins_en.why_prompt]

    def italian_only(text: str) -> None:
        flat = " ".join(text.split())
        found = [e for e in english if " ".join(e.split()) in flat]
        assert not found, found

    launch = _launch(tmp_path, "P10", language="it")
    app = launch.app
    try:
        async with app.run_test(size=SIZE) as pilot:
            await pilot.pause(0.5)
            text = screen_text(app)
            for shown in (it["stop_key"], it["finish_key"], it["palette_key"], it["camera"], "tempo rimasto"):
                assert shown in text, shown
            assert "Qui puoi parlare con il robot" in text and app.title == it["title"]
            assert "L'appartamento" in text and "Small house" not in text  # the world's Italian name
            italian_only(text)
            await pilot.press("ctrl+p")
            await _search_palette(pilot, "zzz", wait=0.8)  # nothing matches: the lab's commands, not Textual's English
            text = screen_text(app)
            assert it["command_finish"] in text and it["command_stop"] in text and "No matches" not in text
            await pilot.press("escape", "ctrl+q")
            await _wait_for(pilot, lambda: isinstance(app.screen, QuestionnaireScreen))
            await pilot.pause(0.3)
            text = screen_text(app)
            assert ins_it.ist["prompt"] in " ".join(text.split()) and it["continue"] in text
            italian_only(text)
            await pilot.press("tab", "enter")  # Continue without moving the slider: refused, in Italian
            await pilot.pause(0.2)
            assert it["move_slider"] in " ".join(screen_text(app).split())
            await pilot.press("shift+tab", *["right"] * 5, "tab", "enter")
            await pilot.pause(0.3)
            text = screen_text(app)
            assert ins_it.godspeed_prompt in " ".join(text.split()) and "Tab: riga successiva" in text
            italian_only(text)
            await answer_rows(pilot, app, "3")
            await pilot.pause(0.3)
            italian_only(screen_text(app))
            await pilot.press(*"Era gentile", "tab", "enter")
            await pilot.pause(0.3)
            assert app.screen.finished
            text = " ".join(screen_text(app).split())
            assert it["done"] in text and it["close"] in text
            italian_only(text)
    finally:
        launch.close()
