"""Replay shows at time t what the live session showed; seeking and playback agree."""

from __future__ import annotations

import math
from dataclasses import asdict

from core.language.backends import make_backend
from core.recording.replay import Replay
from core.session.builder import build_core


def _record(path, world="small_house", say="Go to the kitchen table", ticks=300):
    core = build_core(world, seed=0, frame="intentional", backend=make_backend("rules"), out=path)
    live = {}
    core.say(say)
    for _ in range(ticks):
        core.tick()
        if core.robot.sim.tick % 60 == 0:  # keyframe instants
            truth, pose = core.robot.truth, core.robot.pose
            live[core.time] = {
                "truth": (truth.x, truth.y, truth.yaw),
                "belief": (pose.x, pose.y, pose.yaw),
                "beliefs": [asdict(b) for b in core.agent.beliefs.all()],
                "desires": [asdict(d) for d in core.agent.desires],
                "intention": asdict(core.agent.intention) if core.agent.intention else None,
                "frame": core.frame.value,
                "chat": len(core.transcript),
            }
    for _ in range(5):
        core.tick()
    core.set_frame("teleological")
    core.say("What is your position?")
    for _ in range(30):
        core.tick()
    core.close()
    return live


def _close(a, b, tol=1e-6):
    return all(math.isclose(x, y, abs_tol=tol) for x, y in zip(a, b, strict=True))


def test_replay_shows_the_live_pose_and_tables_at_time_t(tmp_path):
    path = tmp_path / "s.mcap"
    live = _record(path)
    replay = Replay(path)
    assert replay.complete and replay.world == "small_house"
    checked = 0
    for t, want in live.items():
        got = replay.state_at(t)
        assert _close(got.truth, want["truth"]), t
        assert _close(got.belief, want["belief"], 1e-6), t
        assert got.beliefs == want["beliefs"], t
        assert got.desires == want["desires"], t
        assert got.intention == want["intention"], t
        assert got.frame == want["frame"]
        assert len(replay.chat_until(t)) == want["chat"]
        checked += 1
    assert checked >= 15
    last = replay.state_at(replay.end)
    assert last.frame == "teleological"
    assert replay.chat()[-1]["frame"] == "teleological"


def test_playback_cursor_matches_seeking(tmp_path):
    path = tmp_path / "s.mcap"
    live = _record(path, ticks=200)
    replay = Replay(path)
    cursor = replay.cursor()
    for t in sorted(live):
        streamed = cursor.advance(t)
        assert _close(streamed.truth, live[t]["truth"]), t
        assert streamed.intention == live[t]["intention"]
    cursor.seek(min(live))
    assert _close(cursor.state.truth, live[min(live)]["truth"])
    cursor.close()
