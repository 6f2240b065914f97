"""What an export reads of a recording, in one pass, and the poses and plans it shows from it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from core.geometry import wrap_angle, yaw_from_quaternion
from core.recording.reader import read_messages, read_metadata
from core.stimuli.tasks import Task

TOPICS = {"/ground_truth", "/plan", "/chat", "/events", "/map", "/bdi/transition"}

Plans = list[tuple[float, list[tuple[float, float]]]]


@dataclass
class Recorded:
    """What an export needs from a recording, read in one pass."""

    metadata: dict[str, str]
    times: np.ndarray  # /ground_truth log times
    poses: np.ndarray  # N x 3: x, y, yaw (map)
    plans: Plans
    chat: list[dict[str, Any]]
    events: list[dict[str, Any]]
    transitions: list[dict[str, Any]]
    grid: Any
    end: float
    truncated: str | None

    @classmethod
    def read(cls, src: Path) -> Recorded:
        """The topics an export uses, as far as the recording is readable.

        Raises:
            RecordingError: ``src`` is missing, empty or not an MCAP file.
        """
        metadata = read_metadata(src)  # raises RecordingError for a file that is not MCAP at all
        times: list[float] = []
        poses: list[tuple[float, float, float]] = []
        plans: Plans = []
        chat: list[dict[str, Any]] = []
        events: list[dict[str, Any]] = []
        transitions: list[dict[str, Any]] = []
        grid = None
        last = 0.0
        stream = read_messages(src, topics=TOPICS)
        for m in stream:
            last = max(last, m.t)
            if m.topic == "/ground_truth":
                p = m.msg.pose.pose
                times.append(m.t)
                poses.append((p.position.x, p.position.y, yaw_from_quaternion(p.orientation)))
            elif m.topic == "/plan":
                plans.append((m.t, [(q.pose.position.x, q.pose.position.y) for q in m.msg.poses]))
            elif m.topic == "/map":
                grid = grid if grid is not None else m.msg
            elif m.payload is not None:
                {"/chat": chat, "/events": events, "/bdi/transition": transitions}[m.topic].append(m.payload)
        report = stream.report
        truncated = (report.reason or "cut short") if report.truncated else None
        if report.truncated and report.last_t is not None:
            last = max(last, report.last_t)
        arr = np.asarray(poses, dtype=float).reshape(-1, 3)
        if len(arr):
            arr[:, 2] = np.unwrap(arr[:, 2])  # so that interpolation turns the short way
        return cls(metadata, np.asarray(times), arr, plans, chat, events, transitions, grid, last, truncated)

    def sample(self, times: np.ndarray) -> np.ndarray:
        """Ground-truth poses at ``times`` (linear interpolation, clamped to the recorded span)."""
        out = np.empty((len(times), 3))
        for k in range(3):
            out[:, k] = np.interp(times, self.times, self.poses[:, k])
        out[:, 2] = wrap_angle(out[:, 2])  # elementwise: the same arithmetic on the array
        return out

    def extent(self) -> tuple[float, float, float, float] | None:
        """The (x0, x1, y0, y1) the robot drove in, with a 2 m margin; None without poses."""
        if not len(self.poses):
            return None
        xs, ys = self.poses[:, 0], self.poses[:, 1]
        return float(xs.min()) - 2, float(xs.max()) + 2, float(ys.min()) - 2, float(ys.max()) + 2

    def plan_lookup(self, task: Task) -> Callable[[float], list[tuple[float, float]] | None]:
        """The plan shown at time t: the latest made for this task so far (the first one from the start:
        the planner runs in the tick after the command)."""
        mine = [(t, poses) for t, poses in self.plans if task.start - 1e-6 <= t <= task.end + 1e-6]

        def at(t: float) -> list[tuple[float, float]] | None:
            current = mine[0][1] if mine else None
            for tp, poses in mine:
                if tp <= t + 1e-9:
                    current = poses
                else:
                    break
            return current

        return at


__all__ = ["TOPICS", "Recorded"]
