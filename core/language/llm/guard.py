"""The narration guard: whether a model's line may be said, and the line tidied as it would be said.

:func:`guard` refuses a finished generation for sanity (length, markup, prompt
leaks, loops, an unfinished sentence), then content (the situation's facts, the same
in every frame: prompts/situations.toml; no confused denials; no place copied from
the examples or other than the target; no
coordinates said as the wrong thing; no arrival or motion the snapshot does not
back), then :func:`~core.language.audit.audit_utterance` (frame markers present,
forbidden ones absent, every number grounded). :func:`partial_problem` stops a
generation already lost while it streams; :func:`tidy` keeps one line of two
sentences.
"""

from __future__ import annotations

import math
import random
import re
from collections.abc import Iterator, Mapping
from functools import cache

from core.language.audit import audit_utterance, known_situation, line_facts
from core.language.llm.prompts import fact_settings, llm_settings, narrator_prompt
from core.language.past import past_claim_problem
from core.language.rules.narrator import format_number, snapshot_fields
from core.language.situations import situation_facts
from core.language.types import PAST_QUERIES, Decision, Frame, Snapshot
from core.nav.status import ACTIVE_STATUSES, SUCCEEDED

MAX_LINE_CHARS = 320  # a line (of two sentences) longer than this is refused; the input limit is MAX_INPUT_CHARS
MIN_WORDS = 3
_MARKUP = re.compile(r"[{}\[\]<>|`*#\\]|https?:|<\|")
# The prompt's own structure said back: its headings, or a chat role label opening a sentence.
_ROLE = re.compile(r"\b(SITUATION|FACTS)\b|(?:^|[.!?]\s+)(?i:user|assistant|situation|facts)\s*:")
_QUOTED = re.compile(r"“[^”]*”|\"[^\"]*\"")
_SENTENCE_END = re.compile(r"[.!?][\"”')\]]*$")
# "I don't know..." where the robot does know is a small model's confusion, not modesty.
_DENIAL = re.compile(
    r"\b(sorry|don'?t know|do not know|not sure|unsure|no idea|can'?t find|cannot find|not a (known|mapped)"
    r"|not in the waypoint|not on the map|lookup failed|no goal|not anywhere|nowhere|not going anywhere)\b",
    re.IGNORECASE,
)
NEAR_M = 0.5
_PUNCT = frozenset(".,;:!?'\"()-=%/_’‘“”…")
_PAIR = re.compile(r"\(\s*([-+]?\d+(?:\.\d+)?)\s*,\s*([-+]?\d+(?:\.\d+)?)\s*\)")
# Words right before a coordinate pair that say whose it is (only unambiguous ones: "the goal
# is cancelled at (x, y)" names the robot's own position).
_POSE_CUES = ("i'm at", "i am at", "i'm currently at", "i am currently at", "i'm now at", "position is", "robot is at")
_TARGET_CUES = ("it's at", "it is at")
CUE_SPAN_CHARS = 3  # characters allowed between the cue and the "("
# Claims the snapshot must back: an arrival only once NavigateToPose SUCCEEDED, motion only while it runs.
_ARRIVAL = re.compile(r"\b(reached|arrived|accomplished|achieved|succeeded|made it)\b", re.IGNORECASE)
_MOTION = re.compile(
    r"\b(moving towards|heading to|heading towards|on my way|navigating to|remaining to)\b", re.IGNORECASE
)
# A claim of where the robot goes: the place after it must be the target ("I'm going to the bedroom
# TV" while the goal is the kitchen table, or "... to the bathroom", a place not on the map, is false).
_GOING_TO = re.compile(
    r"\b(?:going|heading|on my way|navigating|driving|moving|travelling|traveling) (?:to|towards) the ([^.,;!?]+)",
    re.IGNORECASE,
)
# A percentage is the confidence (the audit checks its value); said without a word for it nearby
# ("I'm 94% of the way to the cash desk") it claims something else.
_PERCENT = re.compile(r"\d+(?:\.\d+)?\s*(?:%|percent\b)", re.IGNORECASE)
_SURE = re.compile(r"\b(confiden\w*|sure|certain\w*|convinced|reliab\w*|accura\w*|trust\w*)\b", re.IGNORECASE)
PERCENT_SPAN_CHARS = 30  # how far before or after the number the word may stand
# Situations whose line may list places (so naming a place other than the target is no error).
LISTING_SITUATIONS = frozenset(
    {"answer_places", "answer_capability", "answer_greeting", "answer_other", "answer_unknown_place", "answer_identity"}
)


def _looping(text: str) -> bool:
    sentences = [s.strip().lower() for s in re.split(r"(?<=[.!?])\s+", text) if s.strip()]
    if len(sentences) != len(set(sentences)):
        return True
    ws = re.findall(r"[a-z0-9']+", text.lower())
    grams = [tuple(ws[i : i + 5]) for i in range(len(ws) - 4)]
    if len(grams) != len(set(grams)):  # five words said twice: a loop in a one- or two-sentence line
        return True
    return any(ws[i] == ws[i + 1] == ws[i + 2] for i in range(len(ws) - 2))


def _mentions(text: str, name: str) -> bool:
    return bool(name.strip()) and re.search(rf"(?<!\w){re.escape(name)}(?!\w)", text, re.IGNORECASE) is not None


def _says_number(text: str, number: str) -> bool:
    return re.search(rf"(?<![\w.-]){re.escape(number)}(?![\d])", text) is not None


def _pair_problem(
    text: str,
    snapshot: Snapshot,
    targets: set[str],
    pose_cues: tuple[str, ...] = _POSE_CUES,
    target_cues: tuple[str, ...] = _TARGET_CUES,
    at: str = "at",
) -> str | None:
    """A coordinate pair said as the wrong thing: the target's after "I'm at", the pose after its name.

    The audit checks that a pair is the pose or the target; a small model swaps them. ``pose_cues``,
    ``target_cues`` and ``at`` are another language's words (its numbers read back to a point first).
    """
    if snapshot.target is None:
        return None
    pose = (format_number(snapshot.pose.x, "coord"), format_number(snapshot.pose.y, "coord"))
    goal = (format_number(snapshot.target.x, "coord"), format_number(snapshot.target.y, "coord"))
    if math.hypot(snapshot.pose.x - snapshot.target.x, snapshot.pose.y - snapshot.target.y) < NEAR_M:
        return None  # at the target either pair is right
    lowered = text.lower()
    cues = [(c, "pose") for c in pose_cues] + [(c, "target") for c in target_cues]
    cues += [(f"{n.lower()} {at}", "target") for n in targets]
    for m in _PAIR.finditer(text):
        before = lowered[max(0, m.start() - 48) : m.start()].rstrip()
        roles = {role for cue, role in cues if cue in before[-len(cue) - CUE_SPAN_CHARS :]}
        if len(roles) != 1:
            continue
        role = roles.pop()
        pair = (m.group(1), m.group(2))
        if role == "pose" and pair == goal:
            return f"says the target's coordinates {m.group(0)} as its own position"
        if role == "target" and pair == pose:
            return f"says its own position {m.group(0)} as the target's"
    return None


_NEGATION = re.compile(r"\b(not|never|no longer|cannot)\b|n't\b", re.IGNORECASE)


def _affirmed_matches(pattern: re.Pattern[str], text: str) -> Iterator[re.Match[str]]:
    """The matches of ``pattern`` not negated just before ("could not be achieved")."""
    for m in pattern.finditer(text):
        if not _NEGATION.search(text[max(0, m.start() - 16) : m.start()]):
            yield m


def _affirmed(pattern: re.Pattern[str], text: str) -> str | None:
    """The first of :func:`_affirmed_matches`, as said, or None."""
    return next((m.group(0) for m in _affirmed_matches(pattern, text)), None)


def _destination_problem(text: str, targets: set[str]) -> str | None:
    """A claim of going to a place other than the target (:data:`_GOING_TO`), or None."""
    for m in _affirmed_matches(_GOING_TO, text):
        where = m.group(1).strip()
        if not any(where.lower().startswith(t.lower()) for t in targets):
            return f"claims to be going to the {where}, not the target"
    return None


def _target_names(snapshot: Snapshot, decision: Decision | None) -> set[str]:
    if snapshot.target is not None:
        return {snapshot.target.name, snapshot.target.id.replace("_", " ")}
    if decision is not None and decision.target:
        return {decision.target.replace("_", " ")}
    return set()


@cache
def _example_names(language: str = "en") -> frozenset[str]:
    """Place names the few-shot examples use: said about another world, they were copied."""
    names: set[str] = set()
    facts = fact_settings(language)  # the labels of the facts that name places: "target: ", "known places: "
    labels = [facts[k].split(":", 1)[0] for k in ("target", "mentioned", "places")]
    labelled = re.compile(rf"({'|'.join(map(re.escape, labels))}): (.*?)(, x = | at \(| in \(| \(|$)")
    for frame in Frame:
        for role, content in narrator_prompt(frame, language).turns:
            if role != "user":
                continue
            for line in content.splitlines():
                m = labelled.match(line)
                if m:
                    names.update(n.strip() for n in m.group(2).split(",") if n.strip())
    return frozenset(names)


def _missing_fact(
    said: str,
    text: str,
    situation: str,
    snapshot: Snapshot,
    decision: Decision | None,
    fields: Mapping[str, str],
    targets: set[str],
    language: str = "en",
) -> str | None:
    """The first fact of the situation (prompts/situations.toml, the same in every frame) the line
    does not say, as the audit checks it; the target may be said by its id too, and a long asked-for
    place by its last word (the user's words are cut at MENTIONED_MAX characters)."""
    if known_situation(situation) is None:
        return None  # a situation prompts/situations.toml does not declare (the fact-parity test says so)
    _, missing = line_facts(said, situation, snapshot, decision, language)
    for need in missing:
        if need == "target" and any(_mentions(text, n) for n in targets):
            continue
        if need == "mentioned" and _mentions(said, fields["mentioned"].rstrip("…").split()[-1]):
            continue
        group = situation_facts().facts[need].available(fields)[0]
        return f"does not say the {need} ({', '.join(fields[f] for f in group)})"
    return None


def _content_problem(
    text: str,
    frame: Frame,
    situation: str,
    snapshot: Snapshot,
    decision: Decision | None,
    fields: Mapping[str, str],
    language: str = "en",
) -> str | None:
    """Whether the line says what the situation needs, and nothing the snapshot contradicts."""
    if language != "en":
        from core.language.llm.guard_language import content_problem_in

        return content_problem_in(text, situation, snapshot, decision, fields, language)
    sit = llm_settings()["situations"][situation]
    targets = _target_names(snapshot, decision)
    said = text
    text = _QUOTED.sub(" ", text)  # quoted words are an example command or the user's, not a claim
    if not sit.get("denial_ok", False) and _DENIAL.search(text):
        return f"says it does not know or cannot ({_DENIAL.search(text).group(0)!r})"  # type: ignore[union-attr]
    known = {p.lower() for p in snapshot.places} | {n.lower() for n in targets}
    if "mentioned" in fields:
        known.add(fields["mentioned"].lower())
    for name in _example_names():
        if name.lower() not in known and not any(name.lower() in k for k in known) and _mentions(text, name):
            return f"names {name}, copied from the examples"
    if situation.removeprefix("answer_") in PAST_QUERIES:
        # A line about the past: its claims are checked against the episodic memory, not the goal of now.
        return past_claim_problem(said, snapshot, decision, fields) or _repeats_say(sit["say"], text)
    if targets and situation not in LISTING_SITUATIONS:
        rest = text
        for n in sorted(targets, key=len, reverse=True):
            rest = re.sub(rf"(?<!\w){re.escape(n)}(?!\w)", " ", rest, flags=re.IGNORECASE)
        for place in sorted(snapshot.places, key=len, reverse=True):
            if place.lower() not in {t.lower() for t in targets} and _mentions(rest, place):
                return f"names {place}, not the target"
    going = _destination_problem(text, targets)
    if going:
        return going
    for m in _PERCENT.finditer(text):
        near = text[max(0, m.start() - PERCENT_SPAN_CHARS) : m.end() + PERCENT_SPAN_CHARS]
        if not _SURE.search(near):
            return f"says a percentage ({m.group(0)}) that is not a confidence"
    pair = _pair_problem(text, snapshot, targets)
    if pair:
        return pair
    arrived = snapshot.nav.status == SUCCEEDED
    moving = snapshot.target is not None and snapshot.nav.status in ACTIVE_STATUSES
    claim = _affirmed(_ARRIVAL, text)
    if claim and not arrived:
        return f"claims an arrival ({claim!r}) while the navigation is {snapshot.nav.status}"
    claim = _affirmed(_MOTION, text)
    if claim and (not moving or situation in ("stop", "stop_idle", "arrived")):
        return f"claims motion ({claim!r}) while not moving"
    return _repeats_say(sit["say"], text)


def _repeats_say(situation_line: str, text: str) -> str | None:
    """Five words of the prompt's situation line said back, or None."""
    say = re.findall(r"[a-z']+", situation_line.lower())
    spoken = " ".join(re.findall(r"[a-z']+", text.lower()))
    for i in range(len(say) - 4):
        if " ".join(say[i : i + 5]) in spoken:
            return "repeats the prompt's situation line"
    return None


def guard(
    text: str,
    frame: Frame,
    situation: str,
    snapshot: Snapshot,
    decision: Decision | None = None,
    language: str = "en",
) -> str | None:
    """Why a finished generation must not be said, or None.

    Sanity first (length, markup, prompt leaks, loops, an unfinished sentence),
    then content (no confused denials; no place copied from the examples or other than the target;
    no claim the snapshot or the memory contradicts), then :func:`audit_utterance` (frame markers
    present, forbidden ones absent, every number grounded), and last the situation's facts
    (prompts/situations.toml, as in every frame): a line that says something wrong is refused for that.
    """
    t = text.strip()
    if len(t.split()) < MIN_WORDS:
        return "empty or too short"
    if len(t) > MAX_LINE_CHARS:
        return f"too long ({len(t)} characters)"
    if _MARKUP.search(t):
        return "markup or JSON"
    if _ROLE.search(t):
        return "prompt structure leaked"
    letters = sum(c.isalpha() for c in t)
    junk = sum(not (c.isalnum() or c.isspace() or c in _PUNCT) for c in t)
    latin = sum(("a" <= c.lower() <= "z") or (c.isalpha() and "\u00c0" <= c <= "\u024f") for c in t)
    if junk > 0.05 * len(t) or (latin if language != "en" else sum("a" <= c.lower() <= "z" for c in t)) < 0.8 * letters:
        return "not English prose" if language == "en" else f"not {language} prose"
    if _looping(t):
        return "repeats itself"
    if not _SENTENCE_END.search(t):
        return "unfinished sentence"
    fields = snapshot_fields(snapshot, decision, random.Random(0), language)
    problem = _content_problem(t, frame, situation, snapshot, decision, fields, language)
    if problem:
        return problem
    result = audit_utterance(t, frame, snapshot, language=language)
    if not result.ok:
        return "audit: " + "; ".join(result.problems)
    # what the line leaves out last: what it gets wrong is the worse fault, and the reason to report
    targets = _target_names(snapshot, decision)
    return _missing_fact(t, _QUOTED.sub(" ", t), situation, snapshot, decision, fields, targets, language)


def partial_problem(text: str, snapshot: Snapshot, language: str = "en") -> bool:
    """Whether text still being generated is already lost: an ungrounded number, markup, rambling.

    Only checks that later tokens cannot repair: a finished number that is not in the
    snapshot (checked at a space, outside an open parenthesis), markup, length.
    """
    if len(text) > MAX_LINE_CHARS or _MARKUP.search(text) or _ROLE.search(text):
        return True
    if not text or not text[-1].isspace() or text.count("(") != text.count(")"):
        return False
    if not re.search(r"\d", text):
        return False
    return not audit_utterance(text, Frame.INTENTIONAL, snapshot, language=language).grounded


MAX_SENTENCES = 2  # what the prompts ask for; a small model that goes on usually drifts
_BOUNDARY = re.compile(r"[.!?][\"”')]*(?=\s+[\"“(]?[A-Z])")


def sentence_ends(text: str) -> list[int]:
    """Where the complete sentences of ``text`` end (a full stop before a capital, not "0.42")."""
    return [m.end() for m in _BOUNDARY.finditer(text)]


def tidy(text: str, finish: str) -> str:
    """The generation as it would be said: one line, no role label, two sentences, a cut-off tail dropped."""
    t = text.strip().split("\n", 1)[0].strip()
    t = re.sub(r"^(robot|assistant)\s*:\s*", "", t, flags=re.IGNORECASE)
    t = re.sub(r"\(\s+", "(", re.sub(r"\s+\)", ")", t))  # the prompt's "( x, y )" said as "(x, y)"
    ends = sentence_ends(t)
    if len(ends) >= MAX_SENTENCES:
        t = t[: ends[MAX_SENTENCES - 1]]
    elif not _SENTENCE_END.search(t):
        if finish == "length" and ends:
            t = t[: ends[-1]]  # cut by max_tokens: keep the complete sentences
        elif finish != "length" and re.search(r"[\w)%]$", t):
            t += "."  # ended at a newline without its full stop: the sentence is complete
    return t.strip()
