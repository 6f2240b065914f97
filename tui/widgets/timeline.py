"""The replay timeline: where we are, where the utterances are; click to seek."""

from __future__ import annotations

from rich.text import Text
from textual import events
from textual.message import Message
from textual.widget import Widget


class Timeline(Widget):
    DEFAULT_CSS = """
    Timeline { height: 1; background: $panel; }
    """

    class Seek(Message):
        """The user clicked the timeline."""

        def __init__(self, t: float) -> None:
            self.t = t
            """The time clicked, in seconds of the recording."""
            super().__init__()

    def __init__(self, start: float, end: float, marks: list[float] | None = None, **kwargs) -> None:
        super().__init__(**kwargs)
        self.start, self.end = start, max(end, start + 1e-6)
        self.marks = marks or []
        self.t = start

    def set_position(self, t: float) -> None:
        self.t = t
        self.refresh()

    def set_marks(self, marks: list[float]) -> None:
        self.marks = marks
        self.refresh()

    def _col(self, t: float, width: int) -> int:
        return int((t - self.start) / (self.end - self.start) * (width - 1))

    def render(self) -> Text:
        width = max(self.size.width, 2)
        cells = ["─"] * width
        for m in self.marks:
            c = self._col(m, width)
            if 0 <= c < width:
                cells[c] = "┼"
        pos = min(max(self._col(self.t, width), 0), width - 1)
        text = Text()
        text.append("".join(cells[:pos]), "bold green")
        text.append("●", "bold yellow")
        text.append("".join(cells[pos + 1 :]), "grey50")
        return text

    def on_click(self, event: events.Click) -> None:
        width = max(self.size.width, 2)
        t = self.start + event.x / (width - 1) * (self.end - self.start)
        self.post_message(self.Seek(min(max(t, self.start), self.end)))
