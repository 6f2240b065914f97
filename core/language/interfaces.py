"""What a session needs of the language layers, declared: :class:`LanguageBackend` and its two layers.

:class:`core.language.backends.Backend` is the one implementation; the session calls these
members directly, so a backend without a capability provides the member as a no-op (the
rules backend has nothing to warm, anticipate or cancel) instead of leaving it out.
"""

from __future__ import annotations

import random
from typing import Protocol

from core.language.types import Decision, Frame, Snapshot, Utterance
from core.world import World


class Interpreter(Protocol):
    """The command layer: the user's words to a decision."""

    def interpret(
        self, text: str, world: World, snapshot: Snapshot | None = None, rng: random.Random | None = None
    ) -> Decision:
        """Decide what ``text`` asks for; never raises on bad input (the decision says so)."""
        ...


class Narrator(Protocol):
    """The narration layer: a situation and a belief snapshot to a line in a frame.

    A model narrator also takes ``on_token`` (the text as it streams) and ``on_reset`` (a
    streamed attempt was refused and a retry follows) as keywords; the session passes them
    only to the narrations it runs off the event loop, that is only to a blocking backend's.
    """

    def narrate(
        self,
        situation: str,
        frame: Frame,
        snapshot: Snapshot,
        decision: Decision | None = None,
        rng: random.Random | None = None,
    ) -> Utterance:
        """The line for ``situation`` in ``frame``, its numbers taken from ``snapshot`` only."""
        ...


class LanguageBackend(Protocol):
    """The command interpreter and the narrator of one session, and what to record about them."""

    name: str
    """rules | embedded | gguf | openai: recorded as the session's ``language_backend``."""
    model: str
    """The model file or name; empty for the rules."""
    model_hash: str
    """The sha256 of the model file; empty for the rules and for a server."""
    interpreter: Interpreter
    narrator: Narrator
    notes: list[str]
    """Notices from building the backend (e.g. why ``auto`` chose the rules), shown at the start."""
    blocking: bool
    """True: a call may take seconds, so the session makes it from a worker thread."""
    wait_cold: bool
    """True: a prompt not yet evaluated is waited for instead of answered by the rules (fast scripted runs)."""

    def describe(self) -> str:
        """The backend as a session shows it: its name, and the model when there is one."""
        ...

    def warm(self, world: World, frame: Frame | str, snapshot: Snapshot | None = None) -> None:
        """Start evaluating the prompts of ``world`` and ``frame`` in the background."""
        ...

    def anticipate(self, situation: str, frame: Frame | str, snapshot: Snapshot) -> None:
        """Start on a line expected soon (the arrival while the robot drives), in the background."""
        ...

    def pop_notices(self) -> list[str]:
        """What went wrong (a timeout, a server gone) since the last call."""
        ...

    def cancel_narration(self) -> None:
        """Cancel the narration in progress (a new command came in); a decision in progress goes on."""
        ...

    def close(self) -> None:
        """Stop the model threads and free the models; idempotent."""
        ...


__all__ = ["Interpreter", "LanguageBackend", "Narrator"]
