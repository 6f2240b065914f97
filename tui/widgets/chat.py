"""The chat: the conversation, each robot turn tagged with its frame, and an input line with history."""

from __future__ import annotations

from rich.text import Text
from textual import events
from textual.app import ComposeResult
from textual.containers import Vertical, VerticalScroll
from textual.message import Message
from textual.widgets import Input, Static

FRAME_STYLES = {"intentional": "magenta", "teleological": "blue", "mechanistic": "green"}
MAX_INPUT = 2000


class ChatLine(Static):
    """One turn of the conversation."""

    DEFAULT_CSS = """
    ChatLine { padding: 0 1; }
    ChatLine.user { color: $text; }
    ChatLine.robot { color: $text-muted; }
    ChatLine.notice { color: $warning; }
    """


class HistoryInput(Input):
    """An input line that recalls earlier entries with up and down."""

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.history: list[str] = []
        self._index = 0

    def remember(self, text: str) -> None:
        if text and (not self.history or self.history[-1] != text):
            self.history.append(text)
        self._index = len(self.history)

    def on_key(self, event: events.Key) -> None:
        if event.key not in ("up", "down") or not self.history:
            return
        event.stop()
        step = -1 if event.key == "up" else 1
        self._index = max(0, min(len(self.history), self._index + step))
        self.value = self.history[self._index] if self._index < len(self.history) else ""
        self.cursor_position = len(self.value)


class ChatPane(Vertical):
    """The conversation and the input line."""

    DEFAULT_CSS = """
    ChatPane { height: 1fr; border: round $primary; border-title-color: $primary; }
    ChatPane > VerticalScroll { height: 1fr; }
    ChatPane > HistoryInput { dock: bottom; }
    """

    class Submitted(Message):
        """The user sent a line."""

        def __init__(self, text: str) -> None:
            self.text = text
            """What the user typed."""
            super().__init__()

    def compose(self) -> ComposeResult:
        yield VerticalScroll(id="chat-log")
        yield HistoryInput(
            placeholder="Talk to the robot: 'Go to the wellness bookshelf', 'What is your state?'",
            id="chat-input",
            max_length=MAX_INPUT,
        )

    def on_mount(self) -> None:
        self.border_title = "Chat"
        self.lines: list[ChatLine] = []
        self._streaming: ChatLine | None = None
        self._stream_text = ""

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        text = event.value
        inp = self.query_one(HistoryInput)
        inp.remember(text)
        inp.value = ""
        if text.strip():
            self.post_message(self.Submitted(text))

    def _append(self, line: ChatLine) -> ChatLine:
        log = self.query_one("#chat-log", VerticalScroll)
        self.lines.append(line)
        log.mount(line)
        if len(self.lines) > 500:  # keep the DOM small on long demos; the transcript keeps everything
            self.lines.pop(0).remove()
        log.scroll_end(animate=False)
        return line

    def add_user(self, text: str) -> None:
        shown = text if len(text) <= 300 else text[:300] + f"… ({len(text)} characters)"
        self._append(ChatLine(Text.assemble(("you: ", "bold"), shown), classes="user"))

    def _robot_text(self, frame: str, text: str, source: str) -> Text:
        tag = Text(f"[{frame}] ", style=f"bold {FRAME_STYLES.get(frame, 'white')}")
        note = Text(f"  ({source})", style="dim") if source not in ("rules", "llm", "") else Text("")
        return Text.assemble(("robot ", "bold"), tag, text, note)

    def add_robot(self, frame: str, text: str, source: str = "rules") -> None:
        if self._streaming is not None:
            self._streaming.update(self._robot_text(frame, text, source))
            self._streaming = None
            return
        self._append(ChatLine(self._robot_text(frame, text, source), classes="robot"))

    def stream_token(self, frame: str, token: str) -> None:
        """Show a robot turn growing token by token; add_robot finishes it."""
        if self._streaming is None:
            self._stream_text = ""
            self._streaming = self._append(ChatLine("", classes="robot"))
        self._stream_text += token
        self._streaming.update(self._robot_text(frame, self._stream_text + "▌", ""))
        self.query_one("#chat-log", VerticalScroll).scroll_end(animate=False)

    def clear(self) -> None:
        for line in self.lines:
            line.remove()
        self.lines = []
        self._streaming = None

    def show_line(self, line: dict) -> None:
        """A transcript line (user or robot) as recorded."""
        if line.get("role") == "user":
            self.add_user(str(line.get("text", "")))
        else:
            self.add_robot(str(line.get("frame", "")), str(line.get("text", "")), str(line.get("source", "")))

    def reset_stream(self) -> None:
        """The streamed attempt was refused: start the turn again from nothing."""
        if self._streaming is not None:
            self._stream_text = ""
            self._streaming.update(Text("…", style="dim"))

    def add_notice(self, text: str) -> None:
        self._append(ChatLine(Text(f"! {text}"), classes="notice"))
