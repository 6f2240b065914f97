"""What each language part must provide: the engine, the interpreter, the narrator, the backend.

These are the declared interfaces between the language layers and the rest: a
session talks to a :class:`LanguageBackend` (``core.language.backends.Backend``)
and its :class:`Interpreter` and :class:`Narrator`; the model layers
(``core.language.llm``) talk to an :class:`Engine` (``LocalEngine`` in process,
``ServerEngine`` over HTTP). Every member is always there: a part that lacks a
capability says so in a typed field (``Engine.capabilities``) and keeps the method
as a no-op, so that nobody probes with ``hasattr``.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from core.language.llm.generation import Choice, Generation, Messages, TokenSink
from core.language.types import Decision, Frame, Snapshot, Utterance
from core.world import World


@dataclass(frozen=True)
class EngineCapabilities:
    """What an engine can do beyond :meth:`Engine.generate`."""

    prefill: bool  # generate(prefill=...) starts the reply with given words (the model continues them)
    prefetch: bool  # prompts are evaluated ahead (prefetch) and is_cached says whether one is
    choose: bool  # choose() picks among options by the model's probabilities
    grammar: bool  # compile_gbnf() gives a grammar generate() honours; else only a JSON schema is
    avoid: bool = False  # generate(avoid=...) keeps the reply from saying again runs of words of given texts


@runtime_checkable
class Engine(Protocol):
    """A model the language layers call: generation under a deadline that never raises."""

    capabilities: EngineCapabilities

    def generate(
        self,
        messages: Messages,
        *,
        schema: dict[str, object] | None = None,
        grammar: object = None,
        max_tokens: int = 60,
        temperature: float = 0.0,
        stop: Sequence[str] = (),
        on_token: TokenSink | None = None,
        timeout: float = 10.0,
        first_token_timeout: float | None = None,
        repeat_penalty: float = 1.1,
        seed: int = 0,
        prefill: str = "",
        tag: str = "",
        avoid: Sequence[str] = (),
        keep: Sequence[str] = (),
    ) -> Generation:
        """One chat completion; a failure is a Generation with ``error`` set."""
        ...

    def choose(self, messages: Messages, options: Sequence[str], *, timeout: float = 10.0, tag: str = "") -> Choice:
        """The option the model finds likeliest (``capabilities.choose``; else an error Choice)."""
        ...

    def is_cached(self, messages: Messages) -> bool:
        """Whether the fixed prefix of ``messages`` is evaluated (always True without ``capabilities.prefetch``)."""
        ...

    def prefetch(self, messages: Messages, head: str | None = None) -> None:
        """Evaluate the fixed prefix (and ``head``) in the background (``capabilities.prefetch``; else nothing)."""
        ...

    def compile_gbnf(self, gbnf: str) -> object:
        """A reusable grammar for generate() (``capabilities.grammar``; else None)."""
        ...

    def wait_idle(self, timeout: float = 120.0) -> bool:
        """Wait until the work queued ahead is done; False on timeout."""
        ...

    def cancel(self, tag: str | None = None) -> None:
        """Stop the running calls (only ``tag``'s if given)."""
        ...

    def close(self) -> None:
        """Free the model; idempotent."""
        ...


@runtime_checkable
class Interpreter(Protocol):
    """The command layer: the user's words to a :class:`Decision`, never knowing the frame."""

    wait_cold: bool  # True: wait for a prompt not evaluated yet rather than let the rules answer

    def interpret(
        self, text: str, world: World, snapshot: Snapshot | None = None, rng: random.Random | None = None
    ) -> Decision:
        """Decide what to do about one utterance. Never raises."""
        ...

    def warm(self, world: World) -> None:
        """Evaluate ``world``'s prompt in the background (nothing to do for the rules)."""
        ...

    def cancel(self) -> None:
        """Cancel the running decision (it falls back to the rules)."""
        ...


@runtime_checkable
class Narrator(Protocol):
    """The narration layer: a snapshot said in a frame."""

    wait_cold: bool  # as Interpreter.wait_cold
    language: str  # the code of the language it speaks (core.language.locale)

    def in_language(self, language: str) -> Narrator:
        """The same narrator speaking ``language`` (its prompts, phrasings and lexicons)."""
        ...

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

    def warm(self, frame: Frame | str, snapshot: Snapshot) -> None:
        """Evaluate the frame's prompt in the background (nothing to do for the rules)."""
        ...

    def anticipate(
        self, situation: str, frame: Frame | str, snapshot: Snapshot, decision: Decision | None = None
    ) -> bool:
        """Start on a line expected soon; whether anything was queued."""
        ...

    def cancel(self) -> None:
        """Cancel the running narration (it returns the rules' line)."""
        ...


@runtime_checkable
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

    def cancel(self) -> None:
        """Cancel every running generation."""
        ...

    def cancel_narration(self) -> None:
        """Cancel the running narration only."""
        ...

    def close(self) -> None:
        """Stop the model threads and free the models; idempotent."""
        ...
