"""The participant's status line: the world and the time left, nothing about the model or the frame."""

from __future__ import annotations

import math

from rich.text import Text
from textual.widgets import Static


class LabStatusBar(Static):
    DEFAULT_CSS = """
    LabStatusBar { height: 1; background: $panel; color: $text; padding: 0 1; }
    """

    def show_time(self, place: str, seconds_left: float) -> None:
        s = max(0, math.ceil(seconds_left))
        self.update(Text.assemble((f"{place}  ", "bold cyan"), f"time left {s // 60:d}:{s % 60:02d}  ",
                                  ("ctrl+q: I am finished", "dim")))  # fmt: skip
