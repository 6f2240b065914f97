"""Choosing the language layers: ``--llm rules`` (and, later, model backends)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


class BackendError(ValueError):
    """An unknown or unusable backend spec; the message says what to use instead."""


@dataclass
class Backend:
    """The command interpreter and the narrator of one session, and what to record about them."""

    name: str  # rules | embedded | gguf | openai
    interpreter: Any
    narrator: Any
    model: str = ""  # model file or name
    model_hash: str = ""
    notes: list[str] = field(default_factory=list)

    def describe(self) -> str:
        return self.name if not self.model else f"{self.name} ({self.model})"


def make_backend(spec: str = "rules") -> Backend:
    """Build the language layers for ``spec``."""
    from core.language.narrator import RulesNarrator
    from core.language.rules import RulesInterpreter

    spec = (spec or "rules").strip()
    if spec in ("rules", "auto"):
        return Backend("rules", RulesInterpreter(), RulesNarrator())
    raise BackendError(f"unknown language backend {spec!r}; use rules")
