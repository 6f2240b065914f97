"""Replay mode in the app: the recorded panes, seeking, utterance jumps, speed, damaged files."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from core.recording.errors import RecordingError
from tui.replay_app import ReplayApp
from tui.widgets.bdi_tables import BDITables
from tui.widgets.chat import ChatPane
from tui.widgets.plan_view import PlanView

SAMPLE = Path(__file__).resolve().parents[1] / "recordings" / "sample_paper_bookstore.mcap"


async def test_replay_drives_the_same_panes(tmp_path):
    app = ReplayApp(SAMPLE)
    async with app.run_test(size=(140, 44)) as pilot:
        assert app.t == pytest.approx(app.replay.start)
        times = [t for t in app.replay.utterance_times() if t > app.t]
        await pilot.press("n")
        assert app.t == pytest.approx(times[0])
        await pilot.press("n")
        assert app.t == pytest.approx(times[1])
        chat = app.query_one(ChatPane)
        assert len(chat.lines) == len(app.replay.chat_until(app.t))
        await pilot.press("right")
        assert app.t == pytest.approx(times[1] + 5, abs=0.01)
        await pilot.pause(0.2)
        state = app.replay.state_at(app.t)
        intentions = app.query_one(BDITables).table_rows("intentions")
        assert intentions and intentions[0][0] == state.intention["action"]
        plan = app.query_one(PlanView).state
        assert plan.x == pytest.approx(state.belief[0], abs=0.05)
        before = max(t for t in app.replay.utterance_times() if t < app.t - 1e-6)
        await pilot.press("p")
        assert app.t == pytest.approx(before)
        await pilot.press("plus", "plus")
        assert app.speed == 4.0
        for _ in range(6):
            await pilot.press("minus")
        assert app.speed == 0.25
        await pilot.press("end")
        assert app.t == pytest.approx(app.replay.end)
        assert len(chat.lines) == len(app.replay.chat())


async def test_playback_advances_time(tmp_path):
    app = ReplayApp(SAMPLE, autoplay=True)
    async with app.run_test(size=(140, 44)) as pilot:
        await pilot.press("plus", "plus", "plus")  # 8x
        await pilot.pause(1.0)
        assert app.t > app.replay.start + 3
        await pilot.press("space")
        t = app.t
        await pilot.pause(0.3)
        assert app.t == t


async def test_a_truncated_recording_replays_as_far_as_the_damage(tmp_path):
    cut = tmp_path / "cut.mcap"
    data = SAMPLE.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    app = ReplayApp(cut)
    assert not app.replay.complete and app.replay.problem
    async with app.run_test(size=(140, 44)) as pilot:
        await pilot.press("end")
        assert 0 < app.t < 51.0
        await pilot.pause(0.1)


def test_a_file_that_is_not_a_recording_gets_a_clear_error(tmp_path):
    bad = tmp_path / "notes.mcap"
    bad.write_text("hello")
    with pytest.raises(RecordingError, match=r"notes\.mcap"):
        ReplayApp(bad)
    shutil.copy(SAMPLE, tmp_path / "ok.mcap")
    ReplayApp(tmp_path / "ok.mcap")
