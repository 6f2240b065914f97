"""A semantic differential row (Godspeed): two poles and a row of points, chosen with the keyboard."""

from __future__ import annotations

from typing import ClassVar

from rich.text import Text
from textual.binding import Binding
from textual.message import Message
from textual.widget import Widget


class Differential(Widget, can_focus=True):
    """``left ○ ○ ○ ○ ○ right``: left/right move the mark, digits 1..points choose a point."""

    DEFAULT_CSS = """
    Differential { height: 1; padding: 0 1; }
    Differential:focus { background: $boost; color: $accent; }
    """
    BINDINGS: ClassVar = [
        Binding("left", "step(-1)", show=False),
        Binding("right", "step(1)", show=False),
    ]

    class Marked(Message):
        """A point was chosen on this row."""

        def __init__(self, row: Differential) -> None:
            self.row = row
            """The row."""
            super().__init__()

    def __init__(self, left: str, right: str, points: int = 5, pole_width: int = 18, **kwargs) -> None:
        super().__init__(**kwargs)
        self.left, self.right, self.points, self.pole_width = left, right, points, pole_width
        self.mark: int | None = None  # 1..points from the left, None until chosen

    def choose(self, mark: int) -> None:
        self.mark = max(1, min(self.points, mark))
        self.refresh()
        self.post_message(self.Marked(self))

    def action_step(self, step: int) -> None:
        start = self.mark if self.mark is not None else (self.points + 1) // 2 - step
        self.choose(start + step)

    def on_key(self, event) -> None:
        if event.character and event.character.isdigit() and 1 <= int(event.character) <= self.points:
            event.stop()
            self.choose(int(event.character))

    def render(self) -> Text:
        points = " ".join("●" if self.mark == i else "○" for i in range(1, self.points + 1))
        return Text.assemble(
            (self.left.rjust(self.pole_width)[-self.pole_width :], ""), "  ", (points, "bold"), "  ", self.right
        )
