"""Subtitles for a task's videos: cues from chat lines, written as SubRip and WebVTT."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

CUE_MAX = 4.0  # s: the longest a subtitle stays up
CUE_GAP = 1.0  # s: a cue ends at the next line said at least this much later (same-moment lines overlap)


def _timestamp(t: float, sep: str) -> str:
    ms = max(0, round(t * 1000))
    h, rem = divmod(ms, 3_600_000)
    m, rem = divmod(rem, 60_000)
    s, ms = divmod(rem, 1000)
    return f"{h:02d}:{m:02d}:{s:02d}{sep}{ms:03d}"


def cues(lines: Sequence[dict[str, Any]], start: float) -> list[tuple[float, float, str]]:
    """Subtitle cues (start, end, text) in video time (0 = ``start``) for chat lines in order.

    A cue lasts until the next line said at least CUE_GAP later, and at most CUE_MAX; lines said
    at the same moment (a command and its immediate reply) overlap and show together.
    """
    out = []
    times = [float(line.get("t", 0.0)) for line in lines]
    for i, line in enumerate(lines):
        t = times[i]
        nxt = next((u for u in times[i + 1 :] if u >= t + CUE_GAP), math.inf)
        who = "USER" if line.get("role") == "user" else "ROBOT"
        text = " ".join(str(line.get("text", "")).split())
        out.append((t - start, min(t + CUE_MAX, nxt) - start, f"{who}: {text}"))
    return out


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


__all__ = ["CUE_GAP", "CUE_MAX", "cues", "srt", "vtt"]
