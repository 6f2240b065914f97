"""The ``burn_in`` videos of a task: each framed item's plan and front views with its subtitles drawn in.

For survey tools that cannot load a VTT track. Per frame of explanation the task folder gets
``<frame>/plan_view.mp4`` (and ``<frame>/front_view.mp4`` when there is a front view), written
frame by frame beside the bare videos; the captions are the cues of the same lines the
frame's subtitle files hold (:func:`core.stimuli.tasks.task_lines`, :func:`core.stimuli.subtitles.cues`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from core.language.types import Frame
from core.stimuli.captions import Captions
from core.stimuli.subtitles import cues
from core.stimuli.tasks import Task, task_lines


class BurnIn:
    """The burned-in writers of one task: per frame, its captions and its videos' writers."""

    def __init__(
        self,
        folder: Path,
        want: list[Frame],
        chats: dict[str, list[dict[str, Any]]],
        task: Task,
        fps: int,
        size: tuple[int, int],
        with_front: bool,
    ) -> None:
        from core.stimuli.video import VideoWriter

        self.items: list[tuple[Captions, Any, Any]] = []
        try:
            for frame in want:
                (folder / frame.value).mkdir(parents=True, exist_ok=True)
                captions = Captions(cues(task_lines(chats[frame.value], task), task.start), size)
                plan = VideoWriter(folder / frame.value / "plan_view.mp4", fps, size)
                front = VideoWriter(folder / frame.value / "front_view.mp4", fps, size) if with_front else None
                self.items.append((captions, plan, front))
        except BaseException:
            self.close()  # the writers opened so far
            raise

    def write(self, t: float, plan_rgb: np.ndarray, front_rgb: np.ndarray | None) -> None:
        """Write the frame at video time ``t`` of each view, its captions drawn in."""
        for captions, plan, front in self.items:
            plan.write(captions.burn(plan_rgb, t))
            if front is not None and front_rgb is not None:
                front.write(captions.burn(front_rgb, t))

    def close(self) -> None:
        """Finish every video (each writer once)."""
        items, self.items = self.items, []
        for _, plan, front in items:
            plan.close()
            if front is not None:
                front.close()


__all__ = ["BurnIn"]
