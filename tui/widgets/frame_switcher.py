"""The frame switcher: the three explanation frames, clickable."""

from __future__ import annotations

from textual.app import ComposeResult
from textual.containers import Horizontal
from textual.message import Message
from textual.widgets import Button, Label

from core.language.types import Frame


class FrameSwitcher(Horizontal):
    """Three buttons; the active frame is highlighted. ctrl+t cycles (bound by the app)."""

    DEFAULT_CSS = """
    FrameSwitcher { height: 1; }
    FrameSwitcher > Label { padding: 0 1; }
    FrameSwitcher > Button { min-width: 14; margin: 0 1 0 0; }
    """

    class Chosen(Message):
        """The user picked a frame."""

        def __init__(self, frame: Frame) -> None:
            self.frame = frame
            """The frame chosen."""
            super().__init__()

    def __init__(self, frame: Frame = Frame.INTENTIONAL, **kwargs) -> None:
        super().__init__(**kwargs)
        self.frame = frame

    def compose(self) -> ComposeResult:
        yield Label("Frame:")
        for f in Frame:
            yield Button(f.value, id=f"frame-{f.value}", compact=True)

    def on_mount(self) -> None:
        self.show(self.frame)

    def show(self, frame: Frame) -> None:
        self.frame = frame
        for f in Frame:
            button = self.query_one(f"#frame-{f.value}", Button)
            button.variant = "primary" if f == frame else "default"

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        frame = Frame.parse(str(event.button.id).removeprefix("frame-"))
        self.post_message(self.Chosen(frame))
