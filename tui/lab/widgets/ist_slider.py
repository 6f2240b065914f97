"""The IST slider: a handle between two sentences, moved with the keyboard only."""

from __future__ import annotations

import time
from typing import ClassVar

from rich.text import Text
from textual.binding import Binding
from textual.message import Message
from textual.reactive import reactive
from textual.widget import Widget


class IstSlider(Widget, can_focus=True):
    """A 0-100 handle that starts in the middle and must be moved: left/right by 1, page up/down by 10."""

    DEFAULT_CSS = """
    IstSlider { height: 3; border: round $panel; padding: 0 1; }
    IstSlider:focus { border: round $accent; }
    """
    BINDINGS: ClassVar = [
        Binding("left", "move(-1)", "Left", show=False),
        Binding("right", "move(1)", "Right", show=False),
        Binding("pageup,shift+left", "move(-10)", show=False),
        Binding("pagedown,shift+right", "move(10)", show=False),
        Binding("home", "move(-1000)", show=False),
        Binding("end", "move(1000)", show=False),
    ]
    value: reactive[int] = reactive(50)

    class Moved(Message):
        """The handle moved."""

        def __init__(self, value: int) -> None:
            self.value = value
            """Where the handle is now (as shown: min at the left)."""
            super().__init__()

    def __init__(self, low: int = 0, high: int = 100, start: int = 50, **kwargs) -> None:
        super().__init__(**kwargs)
        self.low, self.high = low, high
        self.set_reactive(IstSlider.value, start)
        self.shown_at = time.monotonic()
        self.first_move_ms: int | None = None  # None until the participant moves the handle

    def action_move(self, step: int) -> None:
        new = max(self.low, min(self.high, self.value + step))
        if self.first_move_ms is None:
            self.first_move_ms = round((time.monotonic() - self.shown_at) * 1000)
        self.value = new
        self.post_message(self.Moved(new))

    def render(self) -> Text:
        width = max(10, self.size.width - 2)
        pos = round((self.value - self.low) / (self.high - self.low) * (width - 1))
        bar = "─" * pos + "●" + "─" * (width - 1 - pos)
        return Text(bar, style="bold" if self.first_move_ms is not None else "dim")
