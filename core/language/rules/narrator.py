"""The rules backend's narrator: a snapshot said in the active frame, from phrasings kept as data.

Every phrasing lives in ``prompts/phrasings.toml``: several variants per
situation per frame, grouped in cases (moving or idle, a place named or
not) and picked with the caller's random generator. Templates only name
fields; every number goes through :func:`format_number` with one fixed
precision per kind, so that what the robot says is the snapshot's value to
the digit — and so that the audit can check it with the same function.
"""

from __future__ import annotations

import math
import random
import re
import string
from collections.abc import Callable, Mapping
from functools import cache
from typing import Any

from core.language.past import PAST_CASES, past_fields
from core.language.rules.text import load_prompt
from core.language.types import SITUATIONS, Alternatives, Decision, Frame, Snapshot, Utterance
from core.nav.status import ACTIVE_STATUSES, IDLE

# Decimal places of each kind of number said aloud.
PRECISION: dict[str, int] = {
    "coord": 2,  # m
    "yaw": 2,  # rad
    "velocity": 2,  # m/s, rad/s
    "distance": 2,  # m
    "percent": 0,  # confidence, from a fraction in [0, 1]
    "seconds": 0,  # eta, navigation time
    "count": 0,  # recoveries
}
MENTIONED_MAX = 40  # characters of the user's words repeated back


def format_number(value: float, kind: str, decimals: int | None = None) -> str:
    """``value`` as the robot says it: fixed precision per ``kind`` (see PRECISION), no "-0.00".

    ``percent`` takes a fraction (0.95 -> "95"). ``decimals`` overrides the kind's precision;
    the audit uses it to compare a number with the precision the text printed it at.
    Non-finite values read "n/a": they are never said as numbers.
    """
    if kind not in PRECISION:
        raise ValueError(f"unknown number kind {kind!r}; use one of {', '.join(PRECISION)}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "n/a"
    if not math.isfinite(v):
        return "n/a"
    if kind == "percent":
        v = min(max(v, 0.0), 1.0) * 100.0
    d = PRECISION[kind] if decimals is None else max(0, int(decimals))
    text = f"{v:.{d}f}"
    if text.startswith("-") and float(text) == 0.0:
        text = text[1:]  # a value that rounds to zero is said without a sign
    return text


def _is_active(snapshot: Snapshot) -> bool:
    return snapshot.target is not None and snapshot.nav.status in ACTIVE_STATUSES


def _sanitise(text: str) -> str:
    """The user's words, safe to repeat inside quotes: one line, no quotes or braces, short."""
    t = re.sub(r"[\x00-\x1f\x7f\"“”{}]", " ", text or "")
    t = " ".join(t.split())
    if len(t) > MENTIONED_MAX:
        t = t[: MENTIONED_MAX - 1].rstrip() + "…"
    return t


def snapshot_fields(
    snapshot: Snapshot, decision: Decision | None = None, rng: random.Random | None = None, language: str = "en"
) -> dict[str, str]:
    """The template fields available for this snapshot, every number formatted by :func:`format_number`.

    A field that would be meaningless (no target, no distance yet, no error) is absent, so the
    templates that need it are skipped. ``language``: the names and values in its words
    (:mod:`core.language.wording`: the world's [names.<language>], the phrasings' [values]).
    """
    if language == "en":
        return _fields(snapshot, decision, rng)
    return localized_fields(snapshot, decision, rng, language)[1]


def localized_fields(
    snapshot: Snapshot, decision: Decision | None, rng: random.Random | None, language: str
) -> tuple[dict[str, str], dict[str, str]]:
    """(the fields with the places named in ``language`` and the values as they are, the fields all in
    ``language``): the phrasings' cases are tried on the first, the templates filled with the second."""
    if language == "en":
        f = _fields(snapshot, decision, rng)
        return f, f
    from core.language.wording import wording

    w = wording(language, snapshot.world)
    s, d = w.snapshot(snapshot), w.decision(decision)
    rng = rng or random.Random(0)
    probe = random.Random()
    probe.setstate(rng.getstate())  # both passes pick the same example
    return _fields(s, d, probe, w.place), _fields(s, d, rng, w.place, w.say)


def _fields(
    snapshot: Snapshot,
    decision: Decision | None = None,
    rng: random.Random | None = None,
    place: Callable[[str], str] | None = None,
    say: Callable[[str, str], str] | None = None,
) -> dict[str, str]:
    """The fields (see :func:`snapshot_fields`); ``place`` names a waypoint id, ``say`` gives the
    language's word for a value (status, source, recovery, error, outcome): English when None."""
    s = snapshot
    f: dict[str, str] = {
        "x": format_number(s.pose.x, "coord"),
        "y": format_number(s.pose.y, "coord"),
        "yaw": format_number(s.pose.yaw, "yaw"),
        "confidence_pct": format_number(s.confidence, "percent"),
        "source": s.position_source or "odometry",
        "status": s.nav.status or IDLE,
        "linear_x": format_number(s.cmd_vel_linear, "velocity"),
        "angular_z": format_number(s.cmd_vel_angular, "velocity"),
        "recoveries": format_number(s.nav.recoveries, "count"),
        "nav_time": format_number(s.nav.navigation_time, "seconds"),
        "world": (s.world or "map").replace("_", " "),
    }
    if say is not None:
        f.update(source=say("source", f["source"]), status=say("status", f["status"]), world=say("world", s.world))
    if s.target is not None:
        f.update(
            target_name=s.target.name,
            tx=format_number(s.target.x, "coord"),
            ty=format_number(s.target.y, "coord"),
            tyaw=format_number(s.target.yaw, "yaw"),
        )
        # Only while they mean something: "0.00 m away" before the planner ran is not news.
        if math.isfinite(s.nav.distance_remaining) and s.nav.distance_remaining >= 0.005:
            f["distance"] = format_number(s.nav.distance_remaining, "distance")
        if math.isfinite(s.nav.eta) and s.nav.eta >= 0.5:
            f["eta"] = format_number(s.nav.eta, "seconds")
    elif decision is not None and decision.target:
        f["target_name"] = decision.target.replace("_", " ") if place is None else place(decision.target)
    if s.nav.error:
        f["error"] = _sanitise(s.nav.error if say is None else say("error", s.nav.error))
    if s.recovery:
        f["recovery"] = s.recovery if say is None else say("recovery", s.recovery)
    if s.places:
        f["places"] = ", ".join(s.places)
        f["example"] = (rng or random.Random(0)).choice(s.places)
    elif "target_name" in f:
        f["example"] = f["target_name"]
    if decision is not None and decision.mentioned and _sanitise(decision.mentioned):
        f["mentioned"] = _sanitise(decision.mentioned)
    if isinstance(decision, Alternatives) and len(decision.option_names) >= 2:  # a question's two places
        f["option_a"], f["option_b"] = (_sanitise(n) for n in decision.option_names[:2])
    f.update(past_fields(s, decision, format_number, place, say))  # a question about the past: its episode
    return {k: v for k, v in f.items() if v != "n/a"}


_CASES: dict[str, Callable[[Snapshot, Decision | None, Mapping[str, str]], bool]] = {
    "active": lambda s, d, f: _is_active(s),
    "idle": lambda s, d, f: not _is_active(s),
    "named": lambda s, d, f: "mentioned" in f,
    "options": lambda s, d, f: "option_a" in f,
    "places": lambda s, d, f: "places" in f,
    "target": lambda s, d, f: "target_name" in f,
    **PAST_CASES,
    "any": lambda s, d, f: True,
}
_FORMATTER = string.Formatter()


def case_names() -> tuple[str, ...]:
    """The phrasings' case names, in the order the narrator knows them."""
    return tuple(_CASES)


def case_holds(snapshot: Snapshot, decision: Decision | None, fields: Mapping[str, str]) -> dict[str, bool]:
    """Which of the phrasings' cases hold now ({case: bool}; prompts/situations.toml uses them too)."""
    return {case: test(snapshot, decision, fields) for case, test in _CASES.items()}


def template_fields(template: str) -> set[str]:
    """The field names a template uses."""
    return {name for _, name, _, _ in _FORMATTER.parse(template) if name}


@cache
def _default_phrasings(language: str = "en") -> dict[str, Any]:
    from core.language.locale import suffixed

    return load_prompt(suffixed("phrasings.toml", language))


class RulesNarrator:
    """Snapshot + situation + frame -> :class:`Utterance`, from ``prompts/phrasings.toml``.

    A line is picked at once: :meth:`warm`, :meth:`anticipate` and :meth:`cancel` are
    no-ops, there for the :class:`~core.language.interfaces.Narrator` interface.
    """

    wait_cold = False  # nothing is ever cold here (see LLMNarrator)

    def __init__(self, phrasings: Mapping[str, Any] | None = None, language: str = "en") -> None:
        # ``language``: the phrasings of prompts/phrasings.<language>.toml, numbers in its writing (0,22)
        self.language = language
        self.phrasings = dict(phrasings) if phrasings is not None else _default_phrasings(language)
        missing = [
            f"{frame.value}.{sit}"
            for frame in Frame
            for sit in SITUATIONS
            if sit not in self.phrasings.get(frame.value, {})
        ]
        if missing:
            raise ValueError(f"phrasings lack situations: {', '.join(missing)}")
        unknown_cases = [
            f"{frame.value}.{sit}.{case}"
            for frame in Frame
            for sit, table in self.phrasings[frame.value].items()
            for case in table
            if case not in _CASES
        ]
        if unknown_cases:
            raise ValueError(f"unknown cases {', '.join(unknown_cases)}; use {', '.join(_CASES)}")

    def in_language(self, language: str) -> RulesNarrator:
        """The narrator of ``language``'s phrasings."""
        return RulesNarrator(language=language)

    def variants(
        self,
        situation: str,
        frame: Frame | str,
        snapshot: Snapshot,
        decision: Decision | None = None,
        rng: random.Random | None = None,
    ) -> list[str]:
        """Every text the narrator may say for this situation, frame and snapshot (one case's variants)."""
        frame = Frame(frame)
        if situation not in SITUATIONS:
            raise ValueError(f"unknown situation {situation!r}; use one of {', '.join(SITUATIONS)}")
        cases, fields = localized_fields(snapshot, decision, rng, self.language)
        table: Mapping[str, list[str]] = self.phrasings[frame.value][situation]
        for case, templates in table.items():
            if not _CASES[case](snapshot, decision, cases):
                continue
            usable = [t for t in templates if template_fields(t) <= fields.keys()]
            if usable:
                return [self._written(t.format_map(fields)) for t in usable]
        fallback = self.phrasings.get("fallback", {}).get(frame.value, "{x}, {y}")
        return [self._written(fallback.format_map(fields))]

    def _written(self, text: str) -> str:
        """``text`` with its numbers in the language's writing (the fields hold them with a point)."""
        if self.language == "en":
            return text
        from core.language.wording import written

        return written(text, self.language)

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
        """Say ``situation`` in ``frame`` about ``snapshot``; a variant is picked with ``rng``.

        ``on_token`` and ``on_reset`` are accepted for the Narrator interface and never
        called: a rules line is whole at once, nothing streams.
        """
        rng = rng or random.Random()
        options = self.variants(situation, frame, snapshot, decision, rng)
        return Utterance(rng.choice(options), Frame(frame), situation, "rules", snapshot, language=self.language)

    def warm(self, frame: Frame | str, snapshot: Snapshot) -> None:
        """Nothing to evaluate ahead."""

    def anticipate(
        self, situation: str, frame: Frame | str, snapshot: Snapshot, decision: Decision | None = None
    ) -> bool:
        """Nothing to start on ahead: False (nothing queued)."""
        return False

    def cancel(self) -> None:
        """Nothing runs in the background to cancel."""
