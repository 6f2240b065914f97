"""The participant's status line: the world and the time left, nothing about the model or the frame."""

from __future__ import annotations

import math

from rich.text import Text
from textual.widgets import Static


class LabStatusBar(Static):
    """``<place>  time left m:ss  ctrl+q: I am finished``, in the language of ``texts`` (the catalogue's ``[lab]``)."""

    DEFAULT_CSS = """
    LabStatusBar { height: 1; background: $panel; color: $text; padding: 0 1; }
    """

    def __init__(self, texts: dict[str, str], **kwargs) -> None:
        super().__init__(**kwargs)
        self.texts = texts

    def show_time(self, place: str, seconds_left: float) -> None:
        s = max(0, math.ceil(seconds_left))
        left = self.texts["time_left"].format(time=f"{s // 60:d}:{s % 60:02d}")
        self.update(Text.assemble((f"{place}  ", "bold cyan"), f"{left}  ", (self.texts["finish_hint"], "dim")))
