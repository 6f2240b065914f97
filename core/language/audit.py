"""Checks on what the robot said: is it in its frame, and is every number from the snapshot?

:func:`audit_utterance` checks one text against one :class:`Snapshot`:

* **grounded** — every number in the text equals a snapshot value printed at
  the precision the text uses (via :func:`~core.language.rules.narrator.format_number`).
  A number after a label (``linear.x=``, ``x=``, ``yaw:``, ``confidence=``; the
  labels are in ``prompts/frames.toml``) must equal *that* field: the paper's
  "Publishing Twist: linear.x=-1.56" with -1.56 the target's x fails. A pair
  "(a, b)" must be the pose or the target, both coordinates together. A
  percentage must be the confidence. Any other number may be any snapshot
  value (or a number inside a snapshot string, such as the abort message).
  Digits glued to letters are names, not numbers ("TurtleBot3", "2D"),
  unless the letters are a unit ("12s", "3.4m"); a few spaced names ("ROS 2")
  are listed in ``prompts/frames.toml``.
* **in_frame** — the frame's required vocabulary is there and its forbidden
  vocabulary is not (``prompts/frames.toml``): intentional speech has a first-person
  mental-state word; teleological speech a goal/purpose word and no mental-state word;
  mechanistic speech an operational word and neither mental-state nor goal/purpose words.
* **facts** — given the line's situation, the line says the facts that situation carries in
  every frame (``prompts/situations.toml``: the target's name, the position, the confidence,
  ...), those the snapshot holds: a line without one fails, as an ungrounded number does.

Quoted spans (“...”, "...") are reported speech (the user's words, a controller message, an
example command) and place names are names: both are left out of both checks.
"""

from __future__ import annotations

import math
import random
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cache
from itertools import pairwise
from typing import Any

from core.language.past import episode_durations, episode_numbers
from core.language.rules.narrator import case_holds, format_number, localized_fields, snapshot_fields
from core.language.rules.text import expand_contractions, find, load_prompt, stem
from core.language.situations import situation_facts
from core.language.types import Decision, Frame, Snapshot
from core.language.wording import english_in, names_said

_NUM = r"[-+]?\d+(?:\.\d+)?"
_QUOTED = re.compile(r"“[^”]*”|\"[^\"]*\"|«[^»]*»")
_PAIR = re.compile(rf"\(\s*({_NUM})\s*,\s*({_NUM})\s*\)")
_NUMBER = re.compile(rf"(?<![\w.]){_NUM}")
_LEXWORD = re.compile(r"[a-z0-9]+")
_WORD = re.compile(r"[^\W_]+")  # a word of any script (l'obiettivo: l, obiettivo)


@dataclass
class AuditResult:
    """The verdict on one utterance."""

    in_frame: bool
    grounded: bool
    problems: list[str] = field(default_factory=list)
    facts: bool = True  # says its situation's facts (True when no situation was given)

    @property
    def ok(self) -> bool:
        return self.in_frame and self.grounded and self.facts


@dataclass(frozen=True)
class _Lexicon:
    words: tuple[tuple[tuple[str, ...], str], ...]  # (stemmed word sequence, entry as written)
    literals: tuple[tuple[re.Pattern[str], str], ...]  # entries with punctuation, matched as written


@dataclass(frozen=True)
class _Config:
    groups: dict[str, _Lexicon]
    required: dict[str, tuple[str, ...]]
    forbidden: dict[str, tuple[str, ...]]
    ignore: tuple[re.Pattern[str], ...]
    units: frozenset[str]
    labels: tuple[tuple[re.Pattern[str], tuple[str, ...]], ...]


def _lex_words(text: str, language: str = "en") -> list[str]:
    if language != "en":  # another language's lexicon lists its inflected forms: whole words, no stemming
        return _WORD.findall(text.lower().replace("\u2019", "'"))
    return [stem(w) for w in _LEXWORD.findall(expand_contractions(text.lower()))]


def _literal_pattern(entry: str) -> re.Pattern[str]:
    # Whole-token match for entries like "linear.x", "cmd_vel", "x=", "m/s".
    tail = r"(?![\w])" if entry[-1].isalnum() else ""
    return re.compile(r"(?<![\w.])" + re.escape(entry.lower()) + tail)


@cache
def _config(language: str = "en") -> _Config:
    from core.language.locale import suffixed

    data = load_prompt(suffixed("frames.toml", language))
    groups = {}
    word = r"[A-Za-z' ]+" if language == "en" else r"[^\W\d_]+(?:['\s][^\W\d_]+)*"
    for name, entries in data["lexicon"].items():
        plain = [e for e in entries if re.fullmatch(word, e)]
        literal = [e for e in entries if e not in plain]
        groups[name] = _Lexicon(
            tuple((tuple(_lex_words(e, language)), e) for e in plain),
            tuple((_literal_pattern(e), e) for e in literal),
        )
    frames = data["frames"]
    labels = []
    # Longest label first: "linear.x" before "x".
    for label, fields in sorted(data["numbers"]["labels"].items(), key=lambda kv: -len(kv[0])):
        pattern = re.compile(rf"(?<![\w.]){re.escape(label)}\s*[=:]\s*({_NUM})", re.IGNORECASE)
        labels.append((pattern, tuple(fields)))
    return _Config(
        groups=groups,
        required={f: tuple(v.get("required", ())) for f, v in frames.items()},
        forbidden={f: tuple(v.get("forbidden", ())) for f, v in frames.items()},
        ignore=tuple(re.compile(re.escape(t), re.IGNORECASE) for t in data["numbers"]["ignore"]),
        units=frozenset(u.lower() for u in data["numbers"]["units"]),
        labels=tuple(labels),
    )


# ---------------------------------------------------------------- numbers


def _field_values(snapshot: Snapshot) -> dict[str, list[tuple[float, str]]]:
    """Each labelled field's (value, kind) candidates."""
    s = snapshot
    f: dict[str, list[tuple[float, str]]] = {
        "zero": [(0.0, "velocity")],
        "pose.x": [(s.pose.x, "coord")],
        "pose.y": [(s.pose.y, "coord")],
        "pose.yaw": [(s.pose.yaw, "yaw")],
        "cmd_vel_linear": [(s.cmd_vel_linear, "velocity")],
        "cmd_vel_angular": [(s.cmd_vel_angular, "velocity")],
        "nav.distance_remaining": [(s.nav.distance_remaining, "distance")],
        "nav.eta": [(s.nav.eta, "seconds")],
        "nav.navigation_time": [(s.nav.navigation_time, "seconds")],
        "nav.recoveries": [(float(s.nav.recoveries), "count")],
        # Said as a percentage (95) or as the fraction it is (0.95).
        "confidence": [(s.confidence, "percent"), (s.confidence, "distance")],
    }
    if s.episodes:  # a line about the past: "navigation_time=23.4 s" may be an episode's duration
        f["episode.duration"] = [(v, "distance") for v in episode_durations(s)]
    if s.target is not None:
        f["target.x"] = [(s.target.x, "coord")]
        f["target.y"] = [(s.target.y, "coord")]
        f["target.yaw"] = [(s.target.yaw, "yaw")]
    return f


def _string_numbers(snapshot: Snapshot) -> list[float]:
    """Numbers inside the snapshot's strings (the abort message quotes coordinates)."""
    texts = [snapshot.nav.error, snapshot.recovery]
    return [float(m) for t in texts if t for m in re.findall(_NUM, t)]


def _decimals(token: str) -> int:
    return len(token.split(".", 1)[1]) if "." in token else 0


def _canon(token: str) -> str:
    t = token.lstrip("+")
    if t.startswith("-") and float(t) == 0.0:
        t = t[1:]
    return t


def _matches(token: str, candidates: Iterable[tuple[float, str]]) -> bool:
    d, want = _decimals(token), _canon(token)
    for value, kind in candidates:
        if isinstance(value, float) and not math.isfinite(value):
            continue
        if format_number(value, kind, d) == want:
            return True
    return False


def _blank(text: str, spans: Iterable[tuple[int, int]]) -> str:
    chars = list(text)
    for a, b in spans:
        chars[a:b] = " " * (b - a)
    return "".join(chars)


def _strip_reported(text: str, snapshot: Snapshot, language: str = "en") -> str:
    """The text without quoted spans and place names (reported words and names are not claims)."""
    t = _QUOTED.sub(" ", text.replace("\u2212", "-").replace("\u2019", "'"))
    names = [*snapshot.places, snapshot.target.name if snapshot.target else "", snapshot.world]
    names += [n.replace("_", " ") for n in names]
    names += names_said(snapshot, language)  # another language's: the world's, with and without the article
    for name in sorted({n for n in names if n.strip()}, key=len, reverse=True):
        t = re.sub(rf"(?<!\w){re.escape(name)}(?!\w)", " ", t, flags=re.IGNORECASE)
    return t


def _check_numbers(text: str, snapshot: Snapshot, cfg: _Config) -> list[str]:
    problems: list[str] = []
    fields = _field_values(snapshot)
    # An unlabelled number may be any snapshot value: every field, the clock, the message numbers.
    everything = [c for cands in fields.values() for c in cands]
    everything += [(v, "distance") for v in _string_numbers(snapshot)]
    everything += [(snapshot.t, "distance")]
    everything += [(v, "distance") for v in episode_numbers(snapshot)]  # the episodic memory's numbers
    for pat in cfg.ignore:
        text = pat.sub(lambda m: " " * len(m.group(0)), text)
    used: list[tuple[int, int]] = []

    for pattern, names in cfg.labels:
        for m in pattern.finditer(text):
            if any(a <= m.start(1) < b for a, b in used):
                continue
            cands = [c for n in names for c in fields.get(n, [])]
            token = m.group(1)
            if not cands:
                problems.append(f"{m.group(0).strip()!r}: the snapshot has no {' or '.join(names)}")
            elif not _matches(token, cands):
                want = " or ".join(format_number(v, k, _decimals(token)) for v, k in cands)
                problems.append(f"{m.group(0).strip()!r} does not match the snapshot ({want})")
            used.append((m.start(), m.end()))
    text = _blank(text, used)

    pairs = [("pose", snapshot.pose.x, snapshot.pose.y)]
    if snapshot.target is not None:
        pairs.append(("target", snapshot.target.x, snapshot.target.y))
    strings = _string_numbers(snapshot)
    pairs += [("message", a, b) for a, b in pairwise(strings)]
    used = []
    for m in _PAIR.finditer(text):
        a, b = m.group(1), m.group(2)
        if not any(_matches(a, [(px, "coord")]) and _matches(b, [(py, "coord")]) for _, px, py in pairs):
            problems.append(f"({a}, {b}) is neither the pose nor the target")
        used.append((m.start(), m.end()))
    text = _blank(text, used)

    for m in _NUMBER.finditer(text):
        token = m.group(0)
        after = text[m.end() :]
        unit = re.match(r"[A-Za-z/]+", after)
        if unit and unit.group(0).lower() not in cfg.units:
            continue  # glued to letters: part of a name ("2D"), not a quantity
        if after.lstrip().startswith("%") or re.match(r"\s*percent\b", after, re.IGNORECASE):
            if not _matches(token, fields["confidence"][:1]):
                want = format_number(snapshot.confidence, "percent", _decimals(token))
                problems.append(f"{token}% is not the confidence ({want}%)")
            continue
        if not _matches(token, everything):
            problems.append(f"{token} is not a snapshot value")
    return problems


# ---------------------------------------------------------------- frames


def _hits(text: str, words: Sequence[str], lex: _Lexicon) -> list[str]:
    """The lexicon's entries found in ``text`` (``words``: its stemmed words)."""
    found = [name for seq, name in lex.words if find(words, seq) >= 0]
    lowered = text.lower()
    return found + [name for pattern, name in lex.literals if pattern.search(lowered)]


def _check_frame(text: str, frame: Frame, cfg: _Config, language: str = "en") -> list[str]:
    problems = []
    words = _lex_words(text, language)
    for group in cfg.required.get(frame.value, ()):
        if not _hits(text, words, cfg.groups[group]):
            problems.append(f"{frame.value}: no {group.replace('_', ' ')} marker")
    for group in cfg.forbidden.get(frame.value, ()):
        bad = _hits(text, words, cfg.groups[group])
        if bad:
            problems.append(f"{frame.value}: {group.replace('_', ' ')} words {', '.join(sorted(set(bad)))}")
    return problems


# ---------------------------------------------------------------- public


def line_facts(
    text: str, situation: str, snapshot: Snapshot, decision: Decision | None = None, language: str = "en"
) -> tuple[list[str], list[str]]:
    """(the facts a line of ``situation`` must say at ``snapshot``, those ``text`` does not say).

    The facts are ``prompts/situations.toml``'s for the situation's case that holds, those whose
    fields the snapshot (and ``decision``) provide: a line after an abort without a target need
    not name one. An unknown situation raises :class:`~core.language.situations.SituationsError`.
    ``language``: the line's; its numbers are read back from its writing (0,22) first.
    """
    from core.language.locale import delocalize_numbers

    text = delocalize_numbers(text or "", language)
    cases, fields = localized_fields(snapshot, decision, random.Random(0), language)  # cases: values as they are
    holds = case_holds(snapshot, decision, cases)
    facts = situation_facts()
    return facts.required(situation, holds, fields), facts.missing(text or "", situation, holds, fields, language)


def fact_problems(
    text: str, situation: str, snapshot: Snapshot, decision: Decision | None = None, language: str = "en"
) -> list[str]:
    """One problem per fact of the situation that ``text`` does not say (see :func:`line_facts`)."""
    fields = snapshot_fields(snapshot, decision, random.Random(0), language)
    _, missing = line_facts(text, situation, snapshot, decision, language)
    facts = situation_facts().facts
    out = []
    for name in missing:
        group = facts[name].available(fields)[0]
        said = ", ".join(fields[f] for f in group)
        out.append(f"{situation}: does not say the {name} ({said})")
    return out


def audit_utterance(
    text: str,
    frame: Frame | str,
    snapshot: Snapshot,
    situation: str | None = None,
    decision: Decision | None = None,
    language: str = "en",
) -> AuditResult:
    """Whether ``text`` speaks in ``frame``, says only numbers that ``snapshot`` holds and, given
    its ``situation``, the facts that situation carries in every frame. ``language``: the line's
    (its lexicons prompts/frames.<language>.toml, its numbers read back from its writing: 0,22);
    a line in another language that says English words (wording.english_in) outside quotes is out of its frame."""
    from core.language.locale import delocalize_numbers

    cfg = _config(language)
    frame = Frame(frame)
    text = delocalize_numbers(text or "", language)
    body = _strip_reported(text, snapshot, language)
    number_problems = _check_numbers(body, snapshot, cfg)
    frame_problems = _check_frame(body, frame, cfg, language)
    if english := (language != "en" and english_in(body, language)):  # an untranslated value, a stray word
        frame_problems.append(f"English words in a line in {language!r}: {', '.join(english[:5])}")
    missing = fact_problems(text or "", situation, snapshot, decision, language) if situation else []
    return AuditResult(
        not frame_problems, not number_problems, frame_problems + number_problems + missing, facts=not missing
    )


ROBOT_ROLES = ("robot", "assistant")


def known_situation(situation: object) -> str | None:
    """A recorded line's situation when prompts/situations.toml declares its facts (else no fact check:
    a line recorded before a situation existed, or without one)."""
    return situation if isinstance(situation, str) and situation in situation_facts().situations else None


def audit_transcript(lines: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-frame summary of a transcript's robot lines ({t, role, frame, text, source, state}).

    Returns ``{frame: {"utterances", "in_frame", "grounded", "facts", "problems"}}`` with rates in [0, 1]
    (``facts``: the lines that say their situation's facts, prompts/situations.toml)
    and up to 20 problems per frame as ``{"t", "text", "problems"}``; user lines are skipped,
    and a robot line without a state or with an unknown frame counts as a failure of that check.
    """
    summary: dict[str, dict[str, Any]] = {}
    for line in lines:
        if line.get("role") not in ROBOT_ROLES:
            continue
        text = str(line.get("text", ""))
        try:
            frame: Frame | None = Frame.parse(str(line.get("frame", "")))
        except ValueError:
            frame = None
        key = frame.value if frame else str(line.get("frame", "unknown"))
        entry = summary.setdefault(key, {"utterances": 0, "in_frame": 0, "grounded": 0, "facts": 0, "problems": []})
        entry["utterances"] += 1
        state = line.get("state")
        problems: list[str] = []
        try:
            snapshot = Snapshot.from_dict(state) if isinstance(state, dict) else None
        except (KeyError, TypeError, ValueError) as exc:
            snapshot, problems = None, [f"unreadable state ({exc})"]
        if frame is None:
            problems.append(f"unknown frame {line.get('frame')!r}")
        if snapshot is None:
            problems.append("no state recorded: numbers cannot be checked")
        language = str(line.get("language") or "en")
        if frame is not None and snapshot is not None:
            situation = known_situation(line.get("situation"))
            result = audit_utterance(text, frame, snapshot, situation, language=language)
            entry["in_frame"] += result.in_frame
            entry["grounded"] += result.grounded
            entry["facts"] += result.facts
            problems += result.problems
        elif frame is not None:
            entry["in_frame"] += not _check_frame(text, frame, _config(language), language)
            entry["facts"] += 1  # nothing to check them against: "no state" already fails the line
        if problems and len(entry["problems"]) < 20:
            entry["problems"].append({"t": line.get("t"), "text": text, "problems": problems})
    for entry in summary.values():
        n = entry["utterances"]
        entry["in_frame"] = entry["in_frame"] / n
        entry["grounded"] = entry["grounded"] / n
        entry["facts"] = entry["facts"] / n
    return summary
