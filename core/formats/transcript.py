"""A transcript: the chat of a task in one frame, one JSON object per line (``transcript.jsonl``).

A line is what the session recorded on ``/chat`` (:func:`core.session.events.robot_line` for the
robot's), re-narrated in the item's frame: its time from the session's start, who spoke, the
words, and for a robot line the frame, the source, the situation and the state it was said from.
Wall-clock fields (latencies) stay in the build's log, never in a transcript.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, ValidationError

from core.formats import FormatError, describe

WALL_CLOCK_FIELDS = ("latency",)


class EpisodeSpan(BaseModel):
    """The stretch of the session a robot line about the past talks about (``core.language.past.episode_span``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    id: int
    goal: str
    start: float
    end: float | None = None  # None: the errand was still running


class TranscriptLine(BaseModel):
    """One line of a transcript; fields beyond these (``rejected``, ...) are kept as they are."""

    model_config = ConfigDict(extra="allow", frozen=True)

    t: float
    role: Literal["user", "robot", "system"]
    text: str
    frame: str | None = None  # robot lines: the frame it was said in
    language: str | None = None  # robot lines of a study in another language than English: its code (it)
    source: str | None = None  # robot lines: rules, embedded, fallback, ...
    situation: str | None = None
    state: dict[str, Any] | None = None
    decision: dict[str, Any] | None = None  # user lines: what the command layer made of the words
    # user lines of an item in another language than English: ``text`` is the study file's text in
    # that language (what the subtitles show), ``command`` the English words the command layer read
    command: str | None = None
    episode: EpisodeSpan | None = None  # robot lines about the past: the episode they talk about

    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json", exclude_none=True)


def transcript_bytes(lines: Iterable[dict[str, Any] | TranscriptLine]) -> bytes:
    """``transcript.jsonl``'s bytes: each line checked against the model, in the order given."""
    out = []
    for line in lines:
        data = line if isinstance(line, dict) else line.to_dict()
        TranscriptLine.model_validate(data)
        out.append(json.dumps(data, ensure_ascii=False, allow_nan=False) + "\n")
    return "".join(out).encode()


def read_transcript(path: Path | str) -> list[dict[str, Any]]:
    """The lines of the transcript at ``path`` as plain dicts, each checked; FormatError otherwise."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise FormatError(f"{path}: cannot read it ({exc})") from None
    lines = []
    for n, raw in enumerate(text.splitlines(), 1):
        if not raw.strip():
            continue
        try:
            data = json.loads(raw)
            TranscriptLine.model_validate(data)
        except ValueError as exc:
            if isinstance(exc, ValidationError):
                raise describe(f"{path} line {n}", exc, "rebuild the set") from None
            raise FormatError(f"{path} line {n}: not JSON ({exc}); rebuild the set") from None
        lines.append(data)
    return lines


__all__ = ["WALL_CLOCK_FIELDS", "EpisodeSpan", "TranscriptLine", "read_transcript", "transcript_bytes"]
