"""The participant's chat: the robot's turns without frame tags or source markers, in the study's language."""

from __future__ import annotations

from rich.text import Text
from textual import events
from textual.widgets import Input

from tui.widgets.chat import ChatLine, ChatPane


class LabChatPane(ChatPane):
    """As the app's chat, but a robot turn is only "robot" and its words: nothing that cues the frame.

    Its title, input hint and the speakers' names are ``texts`` (the catalogue's ``[lab]``)."""

    def __init__(self, texts: dict[str, str], **kwargs) -> None:
        super().__init__(**kwargs)
        self.texts = texts

    def on_mount(self, event: events.Mount) -> None:
        super().on_mount()
        event.prevent_default()  # ChatPane's handler would run after this one and name the pane in English
        self.border_title = self.texts["chat"]
        self.query_one("#chat-input", Input).placeholder = self.texts["chat_placeholder"]

    def add_user(self, text: str) -> None:
        shown = text if len(text) <= 300 else text[:300] + f"… ({len(text)})"
        self._append(ChatLine(Text.assemble((self.texts["you"], "bold"), shown), classes="user"))

    def _robot_text(self, frame: str, text: str, source: str) -> Text:
        return Text.assemble((self.texts["robot"], "bold"), text)
