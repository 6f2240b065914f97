"""The participant's chat: the robot's turns without frame tags or source markers."""

from __future__ import annotations

from rich.text import Text

from tui.widgets.chat import ChatPane


class LabChatPane(ChatPane):
    """As the app's chat, but a robot turn is only "robot" and its words: nothing that cues the frame."""

    def _robot_text(self, frame: str, text: str, source: str) -> Text:
        return Text.assemble(("robot: ", "bold"), text)
