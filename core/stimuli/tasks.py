"""The tasks of a recorded session: from a command that started a goal to that goal's end.

A *task* runs from a user command that started a goal (a ``/chat`` user line whose decision is
``move``, followed by ``goal_accepted``) to the end of that goal (``goal_reached``,
``goal_aborted``, ``goal_canceled``), or to the next command that started a goal, or to the end
of the recording.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any


@dataclass
class Task:
    """One task of a session: a command, the goal it started, and how that ended."""

    index: int
    command: str
    target: str | None
    start: float
    end: float = math.inf
    outcome: str = "open"  # reached | aborted | canceled | superseded | truncated | recording_ended
    detail: str = ""
    goal_ids: list[int] = field(default_factory=list)
    chat_start: int = 0  # index in the chat of the command line
    chat_end: int = 0  # one past the task's last chat line
    video_end: float = 0.0

    @property
    def folder(self) -> str:
        """The task folder's name: index and target (made safe for a path: it comes from the file)."""
        safe = re.sub(r"[^A-Za-z0-9_-]+", "_", self.target or "none")[:40]
        return f"task_{self.index:02d}_{safe}"


def find_tasks(chat: Sequence[dict[str, Any]], events: Sequence[dict[str, Any]], end: float) -> list[Task]:
    """The tasks of a session from its ``/events`` (goals) and ``/chat`` (the command lines).

    ``end`` is the recording's last time: a task still open then ends there.
    """
    tasks: list[Task] = []
    pending: dict[str, Any] | None = None
    current: Task | None = None
    seen_goals: set[int] = set()
    for ev in events:
        kind, payload, t = ev.get("type"), ev.get("payload") or {}, float(ev.get("t", 0.0))
        if kind == "user_input":
            decision = payload.get("decision") or {}
            pending = {"t": t, "text": str(payload.get("text", "")), "target": decision.get("target")}
            if decision.get("action") != "move":
                pending = None
        elif kind == "goal_accepted":
            goal_id = payload.get("goal_id")
            if goal_id in seen_goals:
                continue  # "accepted" then "executing": one goal
            seen_goals.add(goal_id)
            if current is not None and pending is None and current.target == payload.get("target"):
                current.goal_ids.append(goal_id)  # the same task's goal sent again
                continue
            start = pending["t"] if pending else t
            if current is not None and current.outcome == "open":
                current.end, current.outcome = start, "superseded"
            current = Task(
                len(tasks) + 1,
                pending["text"] if pending else "",
                payload.get("target") or (pending or {}).get("target"),
                start,
                goal_ids=[goal_id],
            )
            tasks.append(current)
            pending = None
        elif kind == "goal_rejected":
            pending = None
        elif kind in ("goal_reached", "goal_aborted", "goal_canceled"):
            if current is None or current.outcome != "open" or payload.get("goal_id") not in current.goal_ids:
                continue
            current.end = t
            current.outcome = {"goal_reached": "reached", "goal_aborted": "aborted", "goal_canceled": "canceled"}[kind]
            if payload.get("preempted"):
                current.outcome = "superseded"
            code = payload.get("error_code")
            current.detail = str(payload.get("detail") or (code if code not in (None, "NONE") else ""))
    for task in tasks:
        if task.outcome == "open":
            task.end, task.outcome = end, "recording_ended"
    # The chat lines of each task: from its command line to the next task's command line.
    starts = []
    for task in tasks:
        idx = next(
            (
                i
                for i, line in enumerate(chat)
                if line.get("role") == "user"
                and abs(float(line.get("t", 0.0)) - task.start) < 1e-6
                and line.get("text") == task.command
            ),
            None,
        )
        if idx is None:  # no command line (a goal the robot started itself): from the first line at start
            idx = next((i for i, line in enumerate(chat) if float(line.get("t", 0.0)) >= task.start - 1e-6), len(chat))
        starts.append(idx)
    for i, task in enumerate(tasks):
        task.chat_start = starts[i]
        task.chat_end = starts[i + 1] if i + 1 < len(tasks) else len(chat)
    return tasks


__all__ = ["Task", "find_tasks"]
