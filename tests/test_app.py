"""The Textual app, driven for real with Pilot: chat, arrival, tables, frame switching, recording."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time

import pytest
from textual.widgets import Input

from core.recording.reader import inspect
from tui.app import AppConfig, MentalistApp
from tui.widgets.bdi_tables import BDITables
from tui.widgets.chat import ChatPane
from tui.widgets.frame_switcher import FrameSwitcher
from tui.widgets.plan_view import PlanView


def _app(tmp_path, **kw) -> MentalistApp:
    config = AppConfig(llm="rules", recordings_dir=tmp_path, speed=kw.pop("speed", 25.0), **kw)
    return MentalistApp(config)


async def _type(pilot, text: str) -> None:
    inp = pilot.app.query_one("#chat-input", Input)
    inp.focus()
    inp.value = text
    await pilot.press("enter")


async def _wait_for(pilot, predicate, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError("timed out waiting in the app")
        await pilot.pause(0.05)


async def test_type_a_command_the_robot_arrives_and_the_tables_update(tmp_path):
    app = _app(tmp_path, world="small_house")
    async with app.run_test(size=(140, 44)) as pilot:
        await _type(pilot, "Go to the kitchen table")
        await _wait_for(pilot, lambda: any(u["situation"] == "arrived" for u in app.utterances))
        await pilot.pause(0.4)  # one table refresh
        tables = app.query_one(BDITables)
        intentions = tables.table_rows("intentions")
        assert intentions and intentions[0][0] == "move" and "table" in intentions[0][1]
        assert intentions[0][2] == "succeeded"
        beliefs = {row[0] for row in tables.table_rows("beliefs")}
        assert {"identity", "capability", "position", "navigation", "user_intent", "locations"} <= beliefs
        chat = app.query_one(ChatPane)
        assert any("you:" in str(line.render()) for line in chat.lines)
        plan = app.query_one(PlanView)
        assert plan.redraws > 5
        wp = app.world.waypoint("table").pose
        assert abs(plan.state.x - wp.x) < 0.3 and abs(plan.state.y - wp.y) < 0.3


async def test_a_frame_switch_changes_the_next_reports_frame(tmp_path):
    app = _app(tmp_path)
    async with app.run_test(size=(140, 44)) as pilot:
        await _type(pilot, "What is your position?")
        await _wait_for(pilot, lambda: len(app.utterances) >= 1)
        assert app.utterances[-1]["frame"] == "intentional"
        await pilot.press("ctrl+t")
        await pilot.pause(0.1)
        assert app.query_one(FrameSwitcher).frame.value == "teleological"
        await _type(pilot, "What is your position?")
        await _wait_for(pilot, lambda: len(app.utterances) >= 2)
        assert app.utterances[-1]["frame"] == "teleological"
        await pilot.click("#frame-mechanistic")
        await pilot.pause(0.1)
        await _type(pilot, "What is your state?")
        await _wait_for(pilot, lambda: len(app.utterances) >= 3)
        assert app.utterances[-1]["frame"] == "mechanistic"
        events = [e.type for e in app.session.core.agent.events]
        assert events.count("frame_changed") == 2


async def test_messages_posted_by_the_widgets(tmp_path):
    posted = []
    app = _app(tmp_path)
    async with app.run_test(size=(140, 44), message_hook=posted.append) as pilot:
        await pilot.click("#frame-teleological")
        await _type(pilot, "hello")
        await pilot.pause(0.2)
    kinds = {type(m).__name__ for m in posted}
    assert {"Chosen", "Submitted", "SessionUpdate"} <= kinds


async def test_input_history_and_responsiveness_while_driving(tmp_path):
    app = _app(tmp_path, speed=1.0)
    async with app.run_test(size=(140, 44)) as pilot:
        await _type(pilot, "Go to the internet point")
        await _type(pilot, "What is your state?")
        await pilot.pause(0.2)
        inp = app.query_one("#chat-input", Input)
        await pilot.press("up")
        assert inp.value == "What is your state?"
        await pilot.press("up")
        assert inp.value == "Go to the internet point"
        await pilot.press("end", "!", "!")
        assert inp.value == "Go to the internet point!!"  # typing goes on while the robot drives
        assert app.session.core.robot.navigator.active


async def test_recording_is_on_by_default_and_finalized_on_quit(tmp_path):
    app = _app(tmp_path)
    async with app.run_test(size=(140, 44)) as pilot:
        await _type(pilot, "Go to cash.")
        await pilot.pause(0.5)
        await pilot.press("ctrl+q")
    files = list(tmp_path.glob("session-*-bookstore.mcap"))
    assert len(files) == 1
    info = inspect(files[0])
    assert info["complete"] and info["message_count"] > 0


async def test_a_failing_task_shows_a_notice_and_the_session_goes_on(tmp_path):
    app = _app(tmp_path)
    async with app.run_test(size=(140, 44)) as pilot:

        def broken(*args, **kwargs):
            raise RuntimeError("the planner fell over")

        original = app.session.core.robot.navigator.planner.plan
        app.session.core.robot.navigator.planner.plan = broken
        await _type(pilot, "Go to cash.")
        await pilot.pause(0.5)
        chat = app.query_one(ChatPane)
        assert any("planner fell over" in str(line.render()) for line in chat.lines)
        nav = app.session.core.robot.navigator
        assert nav.goal.status.name == "ABORTED" and nav.goal.error_code == "PLANNER_ERROR"
        nav.planner.plan = original
        await _type(pilot, "Go to cash.")
        # The session went on: a new goal runs (or, at 25x, has already arrived).
        await _wait_for(pilot, lambda: nav.goal.goal_id == 2 and nav.goal.status.name in ("EXECUTING", "SUCCEEDED"))


def test_main_screen_snapshot(snap_compare):
    def prepare(pilot):
        pilot.app.query_one("#chat-input", Input).cursor_blink = False

    app = MentalistApp(AppConfig(llm="rules", record=False, paused=True))
    assert snap_compare(app, terminal_size=(140, 44), run_before=prepare)


@pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed")
def test_starts_in_a_real_terminal_with_no_stray_output(tmp_path):
    name = f"mentalist-test-{time.monotonic_ns()}"
    cmd = f"{sys.executable} -m tui.cli run --no-record --llm rules"
    subprocess.run(["tmux", "new-session", "-d", "-s", name, "-x", "140", "-y", "44", cmd], check=True)
    try:
        screen = ""
        for _ in range(60):
            time.sleep(0.25)
            screen = subprocess.run(["tmux", "capture-pane", "-p", "-t", name], capture_output=True, text=True).stdout
            if "Chat" in screen and "Frame:" in screen:
                break
        assert "Chat" in screen and "Frame:" in screen and "Beliefs" in screen, screen
        for stray in ("pybullet build time", "Traceback", "warning", "argv[0]"):
            assert stray not in screen
        subprocess.run(["tmux", "send-keys", "-t", name, "C-q"], check=True)
        for _ in range(40):
            time.sleep(0.25)
            alive = subprocess.run(["tmux", "has-session", "-t", name], capture_output=True).returncode == 0
            if not alive:
                break
        assert not alive, "the app did not quit on ctrl+q"
    finally:
        subprocess.run(["tmux", "kill-session", "-t", name], capture_output=True)


async def test_palette_actions_change_world_toggle_recording_and_camera(tmp_path):
    app = _app(tmp_path)
    async with app.run_test(size=(140, 44)) as pilot:
        first = app.recording
        app.change_world("small_house")
        await _wait_for(pilot, lambda: app.world.name == "small_house")
        await pilot.pause(0.3)
        assert inspect(first)["complete"]  # the old session's recording was finalized
        assert app.recording != first and "small_house" in app.recording.name
        app.action_toggle_recording()
        assert app.recording is None and app.session.core.recorder is None
        app.action_toggle_recording()
        assert app.recording is not None and app.session.core.recorder is not None
        await pilot.press("ctrl+o")
        await pilot.pause(0.8)
        camera = app.query_one("#camera")
        assert not camera.has_class("hidden") and camera.image is not None
        await pilot.press("ctrl+q")
    assert all(inspect(p)["complete"] for p in tmp_path.glob("*.mcap"))
    assert len(list(tmp_path.glob("*.mcap"))) == 3
