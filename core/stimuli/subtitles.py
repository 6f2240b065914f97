"""Subtitles for a task's videos: cues from chat lines, written as SubRip and WebVTT.

A cue names its speaker with the language's label (``USER``/``ROBOT`` in English, ``UTENTE``/``ROBOT``
in Italian): ``prompts/subtitles.toml`` holds one table per language (:func:`speaker_labels`).
"""

from __future__ import annotations

import functools
import math
import tomllib
from collections.abc import Mapping, Sequence
from importlib import resources
from typing import Any

from core.errors import MentalistError

CUE_MAX = 4.0  # s: the longest a subtitle stays up, unless its reading needs longer
CUE_GAP = 1.0  # s: a cue ends at the next line said at least this much later (same-moment lines overlap)
READING_WPM = 180.0  # words per minute: a subtitle stays up at least its reading time ...
EXPOSURE_MARGIN_S = 0.5  # ... plus this, up to the next line


LABELS_FILE = "subtitles.toml"  # in prompts/: the speaker labels per language


class SubtitleLabelsError(MentalistError, ValueError):
    """A language with no speaker labels in prompts/subtitles.toml (or a table that lacks one)."""


@functools.cache
def speaker_labels(language: str = "en") -> dict[str, str]:
    """The subtitles' speaker labels in ``language``: ``{"user": ..., "robot": ...}``; SubtitleLabelsError if none."""
    path = resources.files("prompts") / LABELS_FILE
    table = tomllib.loads(path.read_text(encoding="utf-8")).get(language)
    if not isinstance(table, dict) or not all(isinstance(table.get(k), str) and table[k] for k in ("user", "robot")):
        raise SubtitleLabelsError(
            f"prompts/{LABELS_FILE} has no [{language}] table with user and robot labels; add it "
            "(docs/languages.md: the files of a language)"
        )
    return {"user": table["user"], "robot": table["robot"]}


def _timestamp(t: float, sep: str) -> str:
    ms = max(0, round(t * 1000))
    h, rem = divmod(ms, 3_600_000)
    m, rem = divmod(rem, 60_000)
    s, ms = divmod(rem, 1000)
    return f"{h:02d}:{m:02d}:{s:02d}{sep}{ms:03d}"


def hold_s(text: str) -> float:
    """How long a line must stay up: its reading time at READING_WPM plus EXPOSURE_MARGIN_S."""
    return 60.0 * len(str(text).split()) / READING_WPM + EXPOSURE_MARGIN_S


def cues(
    lines: Sequence[dict[str, Any]], start: float, holds: Sequence[float] | None = None, language: str = "en"
) -> list[tuple[float, float, str]]:
    """Subtitle cues (start, end, text) in video time (0 = ``start``) for chat lines in order, each
    named by its speaker's label in ``language`` (:func:`speaker_labels`).

    A cue lasts until the next line said at least CUE_GAP later, and at most CUE_MAX or, when
    it is longer, its line's hold: ``holds[i]`` for line ``i`` (:func:`item_cues` gives every
    frame of an item the same, the longest frame's), else the line's own :func:`hold_s`. Lines
    said at the same moment (a command and its immediate reply) overlap and show together.
    """
    out = []
    labels = speaker_labels(language)
    times = [float(line.get("t", 0.0)) for line in lines]
    for i, line in enumerate(lines):
        t = times[i]
        nxt = next((u for u in times[i + 1 :] if u >= t + CUE_GAP), math.inf)
        who = labels["user"] if line.get("role") == "user" else labels["robot"]
        text = " ".join(str(line.get("text", "")).split())
        hold = holds[i] if holds is not None else hold_s(text)
        out.append((t - start, min(t + max(CUE_MAX, hold), nxt) - start, f"{who}: {text}"))
    return out


def item_holds(frames: Mapping[str, Sequence[dict[str, Any]]]) -> list[float] | None:
    """Each line's hold for every frame of one item: the longest frame's :func:`hold_s` of that line.

    The frames' lines align one to one (the same moments: only the words differ); None when
    they do not (different counts or times), and each frame then keeps its own holds.
    """
    columns = list(frames.values())
    if not columns or len({len(c) for c in columns}) != 1:
        return None
    holds = []
    for row in zip(*columns, strict=True):
        if len({round(float(line.get("t", 0.0)), 6) for line in row}) != 1:
            return None
        holds.append(max(hold_s(" ".join(str(line.get("text", "")).split())) for line in row))
    return holds


def item_cues(
    frames: Mapping[str, Sequence[dict[str, Any]]], start: float, language: str = "en"
) -> dict[str, list[tuple[float, float, str]]]:
    """The cues of every frame of one item ({frame: lines}), on screen for the same spans (equal
    exposure); ``language``: the item's (its speaker labels; its lines already say its words)."""
    holds = item_holds(frames)
    return {frame: cues(lines, start, holds, language) for frame, lines in frames.items()}


def srt(cue_list: Sequence[tuple[float, float, str]]) -> str:
    """SubRip text for the cues."""
    blocks = [
        f"{i}\n{_timestamp(a, ',')} --> {_timestamp(b, ',')}\n{text}\n" for i, (a, b, text) in enumerate(cue_list, 1)
    ]
    return "\n".join(blocks)


def vtt(cue_list: Sequence[tuple[float, float, str]]) -> str:
    """WebVTT text for the cues (cue text escaped as WebVTT requires)."""

    def esc(s: str) -> str:
        return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")

    blocks = [f"{_timestamp(a, '.')} --> {_timestamp(b, '.')}\n{esc(text)}\n" for a, b, text in cue_list]
    return "WEBVTT\n\n" + "\n".join(blocks)


__all__ = [
    "CUE_GAP",
    "CUE_MAX",
    "EXPOSURE_MARGIN_S",
    "READING_WPM",
    "cues",
    "hold_s",
    "item_cues",
    "item_holds",
    "speaker_labels",
    "srt",
    "vtt",
]
