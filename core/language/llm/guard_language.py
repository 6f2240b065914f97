"""The narration guard's content checks for a line in another language than English (see :mod:`guard`).

The English checks read English claims ("I've reached", "heading to the"); here the claims' words
are the language's data (``[guard]`` of ``prompts/frames.<code>.toml``: sure, arrival, motion,
denial, negation), the places are the world's names in the language (with or without their
article), and a line with an English word of the phrasings is refused
(:func:`core.language.wording.english_in`): the model wrote English, or copied a fact's label.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from functools import cache

from core.language.llm.guard import (
    _PERCENT,
    _QUOTED,
    LISTING_SITUATIONS,
    PERCENT_SPAN_CHARS,
    _example_names,
    _mentions,
    _pair_problem,
    _target_names,
)
from core.language.llm.prompts import llm_settings
from core.language.past import past_claim_problem
from core.language.types import PAST_QUERIES, Decision, Snapshot
from core.language.wording import english_in, wording
from core.nav.status import ACTIVE_STATUSES, SUCCEEDED


@cache
def _claims(language: str) -> dict[str, re.Pattern[str]]:
    """Another language's words of the claims the snapshot must back (``[guard]`` of prompts/frames.<code>.toml:
    sure, arrival, motion, denial, negation); a kind the file lacks is not checked in that language."""
    from core.language.locale import suffixed
    from core.language.rules.text import load_prompt

    table = load_prompt(suffixed("frames.toml", language)).get("guard", {})
    return {k: re.compile(rf"(?<!\w)(?:{'|'.join(v)})(?!\w)", re.IGNORECASE) for k, v in table.items() if v}


@cache
def _cue_words(language: str) -> tuple[tuple[str, ...], tuple[str, ...], str] | None:
    """(pose cues, target cues, the word for "at") of ``[guard]`` in frames.<code>.toml, or None."""
    from core.language.locale import suffixed
    from core.language.rules.text import load_prompt

    table = load_prompt(suffixed("frames.toml", language)).get("guard", {})
    if not table.get("pose_cues") or not table.get("target_cues"):
        return None
    return tuple(table["pose_cues"]), tuple(table["target_cues"]), str(table.get("at", "at"))


def content_problem_in(
    text: str, situation: str, snapshot: Snapshot, decision: Decision | None, fields: Mapping[str, str], language: str
) -> str | None:
    """:func:`_content_problem` for a line in another language than English: no English word of the
    phrasings (core.language.wording.english_in), no place copied from the examples or other than the
    target (the world's names in the language), a percentage only as the confidence, an arrival only
    once NavigateToPose succeeded, motion only while it runs (the claims' words: frames.<code>.toml [guard])."""
    w = wording(language, snapshot.world)
    snap = w.snapshot(snapshot)
    sit = llm_settings()["situations"][situation]
    said, text = text, _QUOTED.sub(" ", text)
    english = english_in(text, language)
    if english:
        return f"English words ({', '.join(english[:3])})"
    claims = _claims(language)
    if not sit.get("denial_ok", False) and "denial" in claims and (m := claims["denial"].search(text)):
        return f"says it does not know or cannot ({m.group(0)!r})"
    targets = {f for n in _target_names(snap, w.decision(decision)) for f in w.forms(n)}
    if decision is not None and decision.target and snap.target is None:
        targets |= set(w.forms(w.place(decision.target)))
    known = {f.lower() for p in snap.places for f in w.forms(p)} | {n.lower() for n in targets}
    if "mentioned" in fields:
        known.add(fields["mentioned"].lower())
    for name in _example_names(language):
        if name.lower() not in known and not any(name.lower() in k for k in known) and _mentions(text, name):
            return f"names {name}, copied from the examples"
    if situation.removeprefix("answer_") in PAST_QUERIES:
        from core.language.locale import delocalize_numbers

        return past_claim_problem(delocalize_numbers(said, language), snap, decision, fields, w.forms)
    if targets and situation not in LISTING_SITUATIONS:
        rest = text
        for n in sorted(targets, key=len, reverse=True):
            rest = re.sub(rf"(?<!\w){re.escape(n)}(?!\w)", " ", rest, flags=re.IGNORECASE)
        for place in sorted(snap.places, key=len, reverse=True):
            if place.lower() not in {t.lower() for t in targets} and any(_mentions(rest, f) for f in w.forms(place)):
                return f"names {place}, not the target"
    if "sure" in claims:
        for m in _PERCENT.finditer(text):
            near = text[max(0, m.start() - PERCENT_SPAN_CHARS) : m.end() + PERCENT_SPAN_CHARS]
            if not claims["sure"].search(near):
                return f"says a percentage ({m.group(0)}) that is not a confidence"
    words = _cue_words(language)
    if words:
        from core.language.locale import delocalize_numbers

        pair = _pair_problem(delocalize_numbers(text, language), snapshot, targets, *words)
        if pair:
            return pair
    negation = claims.get("negation")
    arrived = snapshot.nav.status == SUCCEEDED
    moving = snapshot.target is not None and snapshot.nav.status in ACTIVE_STATUSES
    still = not moving or situation in ("stop", "stop_idle", "arrived")
    for kind, wrong in (("arrival", not arrived), ("motion", still)):
        for m in claims[kind].finditer(text) if kind in claims and wrong else ():
            if negation is None or not negation.search(text[max(0, m.start() - 16) : m.start()]):
                return f"claims {kind} ({m.group(0)!r}) the snapshot does not back"
    return None
