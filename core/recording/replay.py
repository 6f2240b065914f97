"""Replaying a recording: the state at any time t, read lazily from the MCAP index.

Opening reads the summary only; :meth:`Replay.state_at` reads a window of
about one second before ``t`` (poses, scan, the latest ``/bdi/state``
keyframe and the transitions since), so seeking anywhere in a long recording
costs one short indexed read. The whole chat is read once, on demand.
A recording cut short (no summary) is read sequentially as far as the damage.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from core.geometry import yaw_from_quaternion
from core.recording.errors import RecordingError
from core.recording.reader import ReadReport, RecordingIndex, inspect, read_messages

WINDOW = 0.3  # s: a keyframe is written every 0.25 s of sim time
POSE_TOPICS = {"/ground_truth", "/odom", "/tf", "/cmd_vel", "/scan", "/bdi/state", "/bdi/transition", "/frame"}


@dataclass
class ReplayState:
    """What the live session showed at time t."""

    t: float
    truth: tuple[float, float, float] | None = None  # x, y, yaw (map)
    belief: tuple[float, float, float] | None = None  # map -> odom -> base_footprint
    odom: tuple[float, float, float] | None = None
    cmd_vel: tuple[float, float] = (0.0, 0.0)
    frame: str = "intentional"
    snapshot: dict[str, Any] | None = None
    beliefs: list[dict[str, Any]] = field(default_factory=list)
    desires: list[dict[str, Any]] = field(default_factory=list)
    intention: dict[str, Any] | None = None
    scan: list[float] | None = None
    plan: list[tuple[float, float]] = field(default_factory=list)
    chat_count: int = 0


def _compose(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, float, float]:
    import math

    c, s = math.cos(a[2]), math.sin(a[2])
    yaw = math.atan2(math.sin(a[2] + b[2]), math.cos(a[2] + b[2]))
    return a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], yaw


class Replay:
    """A recording opened for replay."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.info = inspect(self.path)  # raises RecordingError with a clear message
        self.metadata: dict[str, str] = self.info.get("metadata", {})
        self.start: float = self.info.get("start") or 0.0
        self.end: float = self.info.get("end") or 0.0
        self.complete: bool = bool(self.info.get("complete"))
        self.problem: str | None = self.info.get("truncated_reason")
        self.world = self.metadata.get("world", "")
        self._chat: list[dict[str, Any]] | None = None
        self._chat_times: list[float] = []
        self._map_msg: Any = None
        self._plans: dict[float, list[tuple[float, float]]] = {}
        self.report: ReadReport | None = None
        # A complete file is held open with its index; a cut-short one is read sequentially.
        self._index = RecordingIndex(self.path) if self.complete else None

    def _read(self, topics: set[str] | None = None, start: float | None = None, end: float | None = None):
        if self._index is not None:
            return self._index.messages(topics, start, end)
        return read_messages(self.path, topics=topics, start=start, end=end)

    def close(self) -> None:
        if self._index is not None:
            self._index.close()
            self._index = None

    @property
    def duration(self) -> float:
        return max(0.0, self.end - self.start)

    def chat(self) -> list[dict[str, Any]]:
        """Every /chat line (user and robot), in order; read once."""
        if self._chat is None:
            stream = self._read({"/chat"})
            self._chat = [m.payload for m in stream if m.payload is not None]
            self.report = stream.report
            self._chat_times = [float(line.get("t", 0.0)) for line in self._chat]
        return self._chat

    def chat_until(self, t: float) -> list[dict[str, Any]]:
        lines = self.chat()
        return lines[: bisect.bisect_right(self._chat_times, t + 1e-9)]

    def utterance_times(self) -> list[float]:
        """The distinct times at which someone spoke, in order (for jumps and timeline marks)."""
        self.chat()
        return sorted(set(self._chat_times))

    def occupancy_grid(self) -> Any:
        if self._map_msg is None:
            for m in self._read({"/map"}):
                self._map_msg = m.msg
                break
        return self._map_msg

    def _plan_at(self, plan_t: float | None) -> list[tuple[float, float]]:
        if plan_t is None:
            return []
        if plan_t not in self._plans:
            poses: list[tuple[float, float]] = []
            for m in self._read({"/plan"}, start=plan_t - 1e-6, end=plan_t + 1e-3):
                poses = [(p.pose.position.x, p.pose.position.y) for p in m.msg.poses]
            self._plans[plan_t] = poses
        return self._plans[plan_t]

    def state_at(self, t: float) -> ReplayState:
        """The state at time ``t`` (clamped to the recording): one indexed read of about 0.3 s."""
        t = min(max(t, self.start), self.end)
        state = ReplayState(t)
        applier = _Applier(self, state)
        for m in self._read(POSE_TOPICS, start=max(self.start, t - WINDOW), end=t + 1e-6):
            applier.apply(m)
        applier.finish()
        return state

    def cursor(self) -> ReplayCursor:
        return ReplayCursor(self)


class _Applier:
    """Folds recorded messages into a ReplayState, in time order."""

    def __init__(self, replay: Replay, state: ReplayState) -> None:
        self.replay = replay
        self.state = state
        self.map_to_odom = (0.0, 0.0, 0.0)

    def apply(self, m: Any) -> None:
        state, topic = self.state, m.topic
        if topic == "/ground_truth":
            p = m.msg.pose.pose
            state.truth = (p.position.x, p.position.y, yaw_from_quaternion(p.orientation))
        elif topic == "/odom":
            p = m.msg.pose.pose
            state.odom = (p.position.x, p.position.y, yaw_from_quaternion(p.orientation))
            state.belief = _compose(self.map_to_odom, state.odom)
        elif topic == "/tf":
            for tr in m.msg.transforms:
                if tr.header.frame_id == "map" and tr.child_frame_id == "odom":
                    q = tr.transform.rotation
                    self.map_to_odom = (tr.transform.translation.x, tr.transform.translation.y, yaw_from_quaternion(q))
        elif topic == "/cmd_vel":
            state.cmd_vel = (m.msg.linear.x, m.msg.angular.z)
        elif topic == "/scan":
            state.scan = list(m.msg.ranges)
        elif topic == "/bdi/state" and m.payload:
            k = m.payload
            state.frame = k.get("frame", state.frame)
            state.snapshot = k.get("snapshot")
            state.beliefs = k.get("beliefs", [])
            state.desires = k.get("desires", [])
            state.intention = k.get("intention")
            state.chat_count = k.get("chat_count", 0)
            if not k.get("active"):
                state.plan = []
            elif "plan" in k:
                state.plan = [(p[0], p[1]) for p in k["plan"]]
            else:  # recordings from before keyframes carried the plan
                state.plan = self.replay._plan_at(k.get("plan_t"))
        elif topic == "/bdi/transition" and m.payload:
            tr = m.payload
            state.beliefs = tr.get("beliefs", state.beliefs)
            state.desires = tr.get("desires", state.desires)
            state.intention = tr.get("intention")
            event = tr.get("event", {})
            if event.get("type") == "frame_changed":
                state.frame = event.get("payload", {}).get("frame", state.frame)
        elif topic == "/frame" and m.payload:
            state.frame = m.payload.get("frame", state.frame)
        state.t = max(state.t, m.t)

    def finish(self) -> None:
        if self.state.odom is not None:
            self.state.belief = _compose(self.map_to_odom, self.state.odom)


class ReplayCursor:
    """Playback: seek with one short read, then stream forward without re-reading."""

    def __init__(self, replay: Replay) -> None:
        self.replay = replay
        self.state = ReplayState(replay.start)
        self._stream: Any = None
        self._next: Any = None
        self._applier: _Applier | None = None
        self.seek(replay.start)

    def seek(self, t: float) -> ReplayState:
        r = self.replay
        t = min(max(t, r.start), r.end)
        if self._stream is not None:
            self._stream.close()
        self.state = r.state_at(t)
        self._applier = _Applier(r, self.state)
        self.state.t = t
        self._stream = r._read(POSE_TOPICS, start=t + 1e-6)
        self._next = None
        return self.state

    def advance(self, t: float) -> ReplayState:
        """Apply every message up to ``t`` (t must not go backwards; seek for that)."""
        assert self._applier is not None
        t = min(t, self.replay.end)
        while True:
            if self._next is None:
                self._next = next(self._stream, None)
                if self._next is None:
                    break
            if self._next.t > t:
                break
            self._applier.apply(self._next)
            self._next = None
        self.state.t = max(self.state.t, t)
        return self.state

    def close(self) -> None:
        if self._stream is not None:
            self._stream.close()
            self._stream = None


def open_replay(path: str | Path) -> Replay:
    """Open a recording for replay; RecordingError says what is wrong with a bad file."""
    replay = Replay(path)
    if not replay.info.get("message_count"):
        raise RecordingError(f"{path}: the recording holds no messages")
    return replay
