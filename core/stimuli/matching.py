"""Whether an item's frames are matched: the same facts, about the same length, shown as long.

The frames differ in stance only. :func:`match_table` measures a built set's robot lines, item by
item and frame by frame: words (whitespace-separated, as a reader counts them), characters,
numbers, the situation's facts said (``prompts/situations.toml``), and the reading time at
:data:`READING_WPM` words per minute against the time each subtitle is on screen. It also aligns
the frames line by line (the same snapshot) and counts the lines whose frames name the target
alike. :func:`match_problems` says, item and line, where a set is not matched (the study's
``matching = "strict"`` fails the build on them).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from statistics import fmean
from typing import Any

from core.formats.stimulus_set import MatchTable
from core.language.audit import ROBOT_ROLES, line_facts
from core.language.types import Snapshot
from core.stimuli.subtitles import EXPOSURE_MARGIN_S, READING_WPM

LINE_RATIO_MAX = 1.5  # an aligned line's longest frame / shortest, in words (the +-20% band: 1.2 / 0.8)
SET_RATIO_MAX = 1.2  # a frame's mean words per robot line / another's, over the set
_NUMBER = re.compile(r"(?<![\w.])[-+]?\d+(?:\.\d+)?")


def words(text: str) -> int:
    """Words as a reader counts them: whitespace-separated tokens."""
    return len(str(text).split())


def numbers(text: str) -> int:
    return len(_NUMBER.findall(str(text)))


def reading_s(text: str) -> float:
    """Seconds to read ``text`` at :data:`READING_WPM`."""
    return 60.0 * words(text) / READING_WPM


def names_target(text: str, state: Mapping[str, Any] | None) -> bool | None:
    """Whether ``text`` names the snapshot's target (None: the snapshot has no target)."""
    target = (state or {}).get("target") if isinstance(state, Mapping) else None
    if not isinstance(target, Mapping) or not target.get("name"):
        return None
    names = {str(target["name"]), str(target.get("id", "")).replace("_", " ")}
    return any(n.strip() and re.search(rf"(?<!\w){re.escape(n)}(?!\w)", text, re.IGNORECASE) for n in names)


def _robot(lines: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    return [line for line in lines if line.get("role") in ROBOT_ROLES]


def _line_row(line: Mapping[str, Any], shown_s: float | None) -> dict[str, Any]:
    text = str(line.get("text", ""))
    state = line.get("state")
    facts_required: list[str] = []
    facts_missing: list[str] = []
    if isinstance(state, Mapping) and line.get("situation"):
        try:
            snapshot = Snapshot.from_dict(dict(state))
        except (KeyError, TypeError, ValueError, AttributeError):
            snapshot = None
        if snapshot is not None:
            language = str(line.get("language") or "en")  # an Italian line's numbers are read back (0,22)
            facts_required, facts_missing = line_facts(text, str(line["situation"]), snapshot, language=language)
    return {
        "words": words(text),
        "chars": len(text),
        "numbers": numbers(text),
        "facts": len(facts_required) - len(facts_missing),
        "facts_required": len(facts_required),
        "reading_s": round(reading_s(text), 3),
        "shown_s": None if shown_s is None else round(shown_s, 3),
        "names_target": names_target(text, state if isinstance(state, Mapping) else None),
    }


def _summary(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    if not rows:
        return {"lines": 0, "words": 0.0, "chars": 0.0, "numbers": 0.0, "facts": 0.0, "reading_s": 0.0}
    shown = [r["shown_s"] for r in rows if r["shown_s"] is not None]
    short = [r for r in rows if r["shown_s"] is not None and r["shown_s"] + 1e-6 < r["reading_s"]]
    return {
        "lines": len(rows),
        "words": round(fmean(r["words"] for r in rows), 3),
        "chars": round(fmean(r["chars"] for r in rows), 3),
        "numbers": round(fmean(r["numbers"] for r in rows), 3),
        "facts": round(fmean(r["facts"] for r in rows), 3),
        "reading_s": round(fmean(r["reading_s"] for r in rows), 3),
        "shown_s": round(fmean(shown), 3) if shown else None,
        "shown_shorter_than_reading": len(short),
    }


def _ratio(means: Mapping[str, float]) -> float:
    vals = [v for v in means.values() if v > 0]
    return round(max(vals) / min(vals), 4) if len(vals) >= 2 else 1.0


def match_table(
    items: Mapping[str, Mapping[str, Sequence[Mapping[str, Any]]]],
    cues: Mapping[str, Mapping[str, Sequence[tuple[float, float, str]]]] | None = None,
) -> dict[str, Any]:
    """The match table of a set: ``items`` is {task: {frame: its transcript's lines}}, ``cues`` the
    subtitle cues of each (task, frame) (their robot cues give each line's time on screen).

    Returns ``{"items": {task: {"frames": {frame: summary}, "ratio", "target_agreement",
    "aligned"}}, "overall": {"frames": ..., "ratio", "target_agreement", "aligned", "lines_named_alike"}}``
    (the fields of :class:`core.formats.stimulus_set.MatchTable`)
    (a frame's summary: mean words, characters, numbers, facts said, reading and on-screen seconds
    per robot line).
    """
    table: dict[str, Any] = {"items": {}, "reading_wpm": READING_WPM}
    set_rows: dict[str, list[dict[str, Any]]] = {}
    total_aligned = total_alike = 0
    for task, frames in items.items():
        rows: dict[str, list[dict[str, Any]]] = {}
        for frame, lines in frames.items():
            # the cues of the lines not the user's (one cue per line, in order: whatever the language's labels)
            frame_cues = (cues or {}).get(task, {}).get(frame) or []
            robot_cues = [c for c, line in zip(frame_cues, lines, strict=False) if line.get("role") != "user"]
            robot = _robot(lines)
            shown = [c[1] - c[0] for c in robot_cues] if len(robot_cues) == len(robot) else [None] * len(robot)
            rows[frame] = [_line_row(line, s) for line, s in zip(robot, shown, strict=True)]
            set_rows.setdefault(frame, []).extend(rows[frame])
        aligned, alike = _agreement(rows)
        total_aligned += aligned
        total_alike += alike
        summaries = {f: _summary(r) for f, r in rows.items()}
        table["items"][task] = {
            "frames": summaries,
            "ratio": _ratio({f: s["words"] for f, s in summaries.items()}),
            "aligned": aligned,
            "target_agreement": round(alike / aligned, 4) if aligned else 1.0,
        }
    set_frames = {f: _summary(r) for f, r in set_rows.items()}
    table["overall"] = {
        "frames": set_frames,
        "ratio": _ratio({f: s["words"] for f, s in set_frames.items()}),
        "aligned": total_aligned,
        "lines_named_alike": total_alike,
        "target_agreement": round(total_alike / total_aligned, 4) if total_aligned else 1.0,
    }
    return table


def _agreement(rows: Mapping[str, Sequence[Mapping[str, Any]]]) -> tuple[int, int]:
    """(aligned lines, lines whose frames all name the target or all do not)."""
    columns = list(rows.values())
    if not columns:
        return 0, 0
    n = min(len(c) for c in columns)
    alike = sum(1 for i in range(n) if len({bool(c[i]["names_target"]) for c in columns}) == 1)
    return n, alike


def match_set(out: Path, study: Any) -> MatchTable:
    """A built set's match table (``study``: its :class:`~core.stimuli.study.design.Study`), with its
    subtitles written first: every frame of an item shows its lines for the same spans, each at least
    the longest frame's reading time plus :data:`EXPOSURE_MARGIN_S` (up to the next line)."""
    from core.formats.stimulus_set import TRANSCRIPT, item_name
    from core.formats.transcript import read_transcript
    from core.stimuli.subtitles import item_cues

    items: dict[str, dict[str, list[dict[str, Any]]]] = {}
    cues: dict[str, dict[str, list[tuple[float, float, str]]]] = {}
    languages = getattr(study, "languages", ("en",))
    for task in study.tasks:
        for lang in languages:
            # one language: items by task; several: by <task>/<language> (each language's items matched apart)
            folder_lang = lang if len(languages) > 1 else None
            key = item_name(task.id, lang) if folder_lang else task.id
            frames = {f: read_transcript(out / item_name(task.id, f, folder_lang) / TRANSCRIPT) for f in study.frames}
            items[key], cues[key] = frames, item_cues(frames, 0.0, lang)  # the videos start at the session's start
            for frame, cue_list in cues[key].items():
                _write_subtitles(out / item_name(task.id, frame, folder_lang), cue_list)
    table = match_table(items, cues)
    return MatchTable(mode=study.matching, **table, problems=match_problems(items, table))


def _write_subtitles(folder: Path, cue_list: list[tuple[float, float, str]]) -> None:
    """An item's subtitle files (WebVTT and SubRip), each only when its bytes change."""
    from core.formats.stimulus_set import SUBTITLES
    from core.stimuli.study.items import write_atomic
    from core.stimuli.subtitles import srt, vtt

    write_atomic(folder / SUBTITLES["vtt"], vtt(cue_list).encode())
    write_atomic(folder / SUBTITLES["srt"], srt(cue_list).encode())


def match_problems(
    items: Mapping[str, Mapping[str, Sequence[Mapping[str, Any]]]], table: Mapping[str, Any]
) -> list[str]:
    """Where the set is not matched, one line each naming the item and the line: an aligned line
    whose frames differ by more than :data:`LINE_RATIO_MAX` in words or say different facts,
    or name the target unalike; and the set's frames more than :data:`SET_RATIO_MAX` apart."""
    problems: list[str] = []
    for task, frames in items.items():
        robot = {f: _robot(lines) for f, lines in frames.items()}
        if len({len(v) for v in robot.values()}) > 1:
            counts = ", ".join(f"{f} {len(v)}" for f, v in robot.items())
            problems.append(f"item {task}: the frames have different numbers of robot lines ({counts})")
            continue
        n = min((len(v) for v in robot.values()), default=0)
        for i in range(n):
            row = {f: _line_row(v[i], None) for f, v in robot.items()}
            t = robot[next(iter(robot))][i].get("t")
            where = f"item {task}, robot line {i + 1} (t={t}, {robot[next(iter(robot))][i].get('situation')})"
            counts = {f: r["words"] for f, r in row.items()}
            if min(counts.values()) and max(counts.values()) / min(counts.values()) > LINE_RATIO_MAX:
                said = "; ".join(f"{f} {c} words: {str(robot[f][i].get('text'))!r}" for f, c in counts.items())
                problems.append(f"{where}: lengths differ more than {LINE_RATIO_MAX}x ({said})")
            short = [f for f, r in row.items() if r["facts"] < r["facts_required"]]
            if short:
                problems.append(f"{where}: {', '.join(short)} miss(es) a fact of the situation")
            if len({bool(r["names_target"]) for r in row.values()}) > 1:
                named = ", ".join(f for f, r in row.items() if r["names_target"])
                problems.append(f"{where}: only {named} name(s) the target")
    ratio = table["overall"]["ratio"]
    if ratio > SET_RATIO_MAX:
        means = ", ".join(f"{f} {s['words']:.1f}" for f, s in table["overall"]["frames"].items())
        problems.append(f"the set: mean words per robot line differ {ratio:.2f}x > {SET_RATIO_MAX} ({means})")
    return problems


__all__ = [
    "EXPOSURE_MARGIN_S",
    "LINE_RATIO_MAX",
    "READING_WPM",
    "SET_RATIO_MAX",
    "match_problems",
    "match_set",
    "match_table",
    "names_target",
    "reading_s",
    "words",
]
