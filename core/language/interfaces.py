"""What a session needs of the language layers, declared: :class:`LanguageBackend` and its two layers.

:class:`core.language.backends.Backend` is the one implementation; the session calls these
members directly, so a backend without a capability keeps the member as a no-op (the rules
have nothing to warm, anticipate or cancel) instead of leaving it out.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from typing import Protocol

from core.language.types import Decision, Frame, Snapshot, Utterance
from core.world import World


class Interpreter(Protocol):
    """The command layer: the user's words to a :class:`Decision`, never knowing the frame."""

    wait_cold: bool  # True: wait for a prompt not evaluated yet rather than let the rules answer

    def interpret(
        self, text: str, world: World, snapshot: Snapshot | None = None, rng: random.Random | None = None
    ) -> Decision:
        """Decide what to do about one utterance. Never raises."""
        ...


class Narrator(Protocol):
    """The narration layer: a snapshot said in a frame."""

    wait_cold: bool  # as Interpreter.wait_cold

    def narrate(
        self,
        situation: str,
        frame: Frame | str,
        snapshot: Snapshot,
        decision: Decision | None = None,
        rng: random.Random | None = None,
        on_token: Callable[[str], None] | None = None,
        on_reset: Callable[[], None] | None = None,
    ) -> Utterance:
        """Say ``situation`` in ``frame``; ``on_token`` sees a model's text as it streams. Never raises."""
        ...


class LanguageBackend(Protocol):
    """The language layers of one session, as the session uses them (``core.language.backends.Backend``)."""

    name: str  # rules | embedded | gguf | openai
    model: str  # model file or name; empty for the rules
    model_hash: str  # sha256 of the model file; empty for the rules and a server
    interpreter: Interpreter
    narrator: Narrator
    notes: list[str]  # notices from building it (e.g. why auto chose rules)
    blocking: bool  # True: interpret/narrate may take seconds, call them from a worker thread

    def describe(self) -> str:
        """The backend as a session shows it."""
        ...

    def warm(self, world: World, frame: Frame | str, snapshot: Snapshot | None = None) -> None:
        """Evaluate the prompts' fixed prefixes in the background."""
        ...

    def anticipate(self, situation: str, frame: Frame | str, snapshot: Snapshot) -> None:
        """Let a model start on a line expected soon."""
        ...

    def pop_notices(self) -> list[str]:
        """Notices since the last call."""
        ...

    def cancel_narration(self) -> None:
        """Cancel the running narration only."""
        ...

    def close(self) -> None:
        """Stop the model threads and free the models; idempotent."""
        ...


__all__ = ["Interpreter", "LanguageBackend", "Narrator"]
