"""Questions about the robot's past: which episode of its memory a question is about, and its fields.

The episodes are the snapshot's (:attr:`~core.language.types.Snapshot.episodes`, built by
``core.agent.episodes``). :func:`episode_about` picks the episode a past question is about
(the previous errand, the first, the one to a named place, the one a contrastive question
asks about); the command layer uses it to answer "past_unknown" when the memory holds no such
episode, and the narrators to say it. :func:`past_fields` gives the template fields of that
episode, every number formatted by the rules narrator's ``format_number``, so that the rules'
phrasings, the model's facts and the audit say and check the same digits.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping

from core.language.types import PAST_QUERIES, Alternatives, Decision, EpisodeState, Snapshot

WORDS_SAID_MAX = 60  # characters of the user's request quoted back
# The word each outcome is said with ("it was aborted"), and its status name (mechanistic).
OUTCOME_WORDS = {
    "active": "still under way",
    "succeeded": "completed",
    "aborted": "aborted",
    "canceled": "canceled",
    "preempted": "replaced by a new request",
    "rejected": "rejected at once",
}
# The episode fields a line about the past may say (the audit's candidates come from them).
EPISODE_NUMBER_FIELDS = ("ep_duration", "ep_duration1", "ep_start", "ep_end", "ep_path", "ep_recoveries")


def _goal_episodes(episodes: tuple[EpisodeState, ...], goal: str | None) -> list[int]:
    return [i for i, e in enumerate(episodes) if goal and e.goal == goal]


def contrast_places(decision: Decision | None) -> tuple[str, str]:
    """(the place gone to, the foil) of a contrastive question: either may be empty."""
    if isinstance(decision, Alternatives) and decision.query == "past_contrast" and len(decision.options) == 2:
        return decision.options[0], decision.options[1]
    return "", ""


def episode_about(snapshot: Snapshot | None, decision: Decision | None) -> EpisodeState | None:
    """The episode a past question is about, or None when the memory holds none such.

    * past_first: the first episode; past_places: the latest;
    * past_previous: the episode before the latest one (before the latest one to the named place);
    * past_why, past_duration, past_arrival, past_problems: the latest episode to the named place,
      without a place the latest (for an arrival or a duration, the latest that ended);
    * past_contrast: the latest episode to the place gone to (the latest, if none is named);
    * past_unknown: none.
    """
    if snapshot is None or decision is None or decision.query not in PAST_QUERIES:
        return None
    eps = snapshot.episodes
    q = decision.query
    if not eps or q == "past_unknown":
        return None
    if q == "past_first":
        return eps[0]
    if q == "past_places":
        return eps[-1]
    if q == "past_previous":
        named = _goal_episodes(eps, decision.target)
        last = named[-1] if named else len(eps) - 1
        return eps[last - 1] if last >= 1 else None
    if q == "past_contrast":
        fact, _ = contrast_places(decision)
        named = _goal_episodes(eps, fact) if fact else [len(eps) - 1]
        return eps[named[-1]] if named else None
    if decision.target:
        named = _goal_episodes(eps, decision.target)
        return eps[named[-1]] if named else None
    if q in ("past_arrival", "past_duration"):
        ended = [e for e in eps if e.end is not None]
        return ended[-1] if ended else eps[-1]
    return eps[-1]


def quotable(text: str) -> str:
    """The user's words, safe inside “ ”: one line, no quotes or braces, short."""
    t = " ".join(re.sub(r"[\x00-\x1f\x7f\"“”{}]", " ", text or "").split()).rstrip(".!?")
    return t if len(t) <= WORDS_SAID_MAX else t[: WORDS_SAID_MAX - 1].rstrip() + "…"


def past_fields(
    snapshot: Snapshot,
    decision: Decision | None,
    fmt: Callable[[float, str, int | None], str],
    place: Callable[[str], str] | None = None,
    say: Callable[[str, str], str] | None = None,
) -> dict[str, str]:
    """The template fields of a past question's episode (``fmt`` is the narrator's ``format_number``).

    ``ep_goal`` (the place), ``ep_words`` (the request, quotable), ``ep_duration`` /
    ``ep_duration1`` (s, 0 and 1 decimals), ``ep_start`` / ``ep_end`` (s since the session
    began), ``ep_path`` (m), ``ep_recoveries``, ``ep_status`` (SUCCEEDED ...), ``ep_outcome``
    (in words), ``ep_reason`` (an abort's message), ``ep_by`` (user | random); and, whatever
    the episode, ``visited`` (every episode's place, in order), ``ep_count``, ``session_s``
    (the session's age) and ``foil`` (a contrastive question's other place). ``place`` names a
    waypoint id and ``say`` gives a value's word in another language (core.language.wording).
    """
    if decision is None or decision.query not in PAST_QUERIES:
        return {}
    f: dict[str, str] = {"session_s": fmt(snapshot.t, "seconds", None)}
    eps = snapshot.episodes
    if eps:
        names = [e.goal_name for e in eps]
        then = ", then " if say is None else f", {say('words', 'then')} "
        f["visited"] = names[0] if len(names) == 1 else then.join([", ".join(names[:-1]), names[-1]])
        f["ep_count"] = fmt(len(eps), "count", None)
    _, foil = contrast_places(decision)
    if foil:
        names = decision.option_names if isinstance(decision, Alternatives) else ()
        f["foil"] = quotable(
            names[1] if len(names) == 2 and names[1] else foil.replace("_", " ") if place is None else place(foil)
        )
    ep = episode_about(snapshot, decision)
    if ep is None:
        return f
    end = ep.end if ep.end is not None else snapshot.t
    duration = ep.duration if ep.end is not None else max(0.0, snapshot.t - ep.start)
    f.update(
        ep_goal=ep.goal_name,
        ep_duration=fmt(duration, "seconds", None),
        ep_duration1=fmt(duration, "seconds", 1),
        ep_start=fmt(ep.start, "seconds", None),
        ep_end=fmt(end, "seconds", None),
        ep_path=fmt(ep.path_length, "distance", None),
        ep_recoveries=fmt(ep.recoveries, "count", None),
        ep_status=ep.outcome.upper() if say is None else say("status", ep.outcome.upper()),
        ep_outcome=OUTCOME_WORDS.get(ep.outcome, ep.outcome) if say is None else say("outcome", ep.outcome),
        ep_by=ep.requested_by,
        ep_meaning=ep.meaning,
    )
    if ep.words and quotable(ep.words):
        f["ep_words"] = quotable(ep.words)
    if ep.reason:
        f["ep_reason"] = quotable(ep.reason if say is None else say("error", ep.reason))
    return f


def _outcome(f: Mapping[str, str]) -> str:
    return {v: k for k, v in OUTCOME_WORDS.items()}.get(f.get("ep_outcome", ""), "")


# The phrasings' cases for past questions (prompts/phrasings.toml), tried in the order written there.
PAST_CASES: dict[str, Callable[[Snapshot, Decision | None, Mapping[str, str]], bool]] = {
    "ep_random": lambda s, d, f: f.get("ep_by") == "random",
    "ep_smooth": lambda s, d, f: _outcome(f) == "succeeded" and f.get("ep_recoveries") == "0",
    "ep_succeeded": lambda s, d, f: _outcome(f) == "succeeded",
    "ep_active": lambda s, d, f: _outcome(f) == "active",
    "ep_ended": lambda s, d, f: _outcome(f) not in ("", "succeeded", "active"),
    "foil": lambda s, d, f: "foil" in f,
}


def episode_numbers(snapshot: Snapshot) -> list[float]:
    """Every number the snapshot's episodes hold (the audit's candidates for a line about the past)."""
    out: list[float] = [float(len(snapshot.episodes))]
    for e in snapshot.episodes:
        end = e.end if e.end is not None else snapshot.t
        duration = e.duration if e.end is not None else max(0.0, snapshot.t - e.start)
        out += [e.start, end, duration, e.path_length, float(e.recoveries)]
    return out


def episode_durations(snapshot: Snapshot) -> list[float]:
    """The episodes' durations (a labelled "duration=" or "navigation_time=" must be one of them)."""
    return [e.duration if e.end is not None else max(0.0, snapshot.t - e.start) for e in snapshot.episodes]


def episode_span(situation: str, snapshot: Snapshot, decision: Decision | None) -> dict[str, object] | None:
    """The stretch of the session a line about the past talks about: its episode's id, place, start
    and end (s; None while it runs); for "which places", from the first start to the last end. None
    for any other line (the transcript's and the recording's ``episode`` field; replay jumps there)."""
    if not situation.startswith("answer_past_"):
        return None
    ep = episode_about(snapshot, decision)
    if ep is None:
        return None
    start, end = ep.start, ep.end
    if decision is not None and decision.query == "past_places":
        start, end = snapshot.episodes[0].start, snapshot.episodes[-1].end
    return {"id": ep.id, "goal": ep.goal, "start": start, "end": end}


_QUOTED = re.compile(r"“[^”]*”|\"[^\"]*\"")
_REACHED = re.compile(r"\b(reached|arrived|made it|got to|got there)\b", re.IGNORECASE)
_NEGATED = re.compile(r"\b(not|never|no)\b|n't\b", re.IGNORECASE)
# An errand that succeeded said to have gone wrong ("Failed to pay for book"), or memories said lost.
_FAILURE = re.compile(r"\b(fail\w*|abort\w*|cancel\w*|lost|forgot\w*|couldn't|could not|unable)\b", re.IGNORECASE)
# Motion now, in a line about the past, while the robot stands still ("I'm going to the cash desk now").
_MOVING_NOW = re.compile(
    r"\b(i'm going|i am going|i'm heading|heading to|on my way|going home|is moving|i'm moving)\b", re.I
)
# A status name as a model spells it: only the episode's own, whole.
_STATUS = re.compile(r"[A-Za-z_]*(?:SUCC|ABOR|CANC|PREEMP|REJEC|EXECUT)[A-Za-z_]*")  # "statusSUCCEEDED" too


def _named(text: str, name: str, forms: Callable[[str], list[str]] | None = None) -> bool:
    return bool(name.strip()) and any(
        re.search(rf"(?<!\w){re.escape(f)}(?!\w)", text, re.IGNORECASE) is not None for f in (forms or _as_is)(name)
    )


def _as_is(name: str) -> list[str]:
    return [name]


def past_claim_problem(
    text: str,
    snapshot: Snapshot,
    decision: Decision | None,
    fields: Mapping[str, str],
    forms: Callable[[str], list[str]] | None = None,
) -> str | None:
    """Why a model's line about the past claims what the memory does not hold, or None.

    The line must name the episode's place (and every place, for "which places"), say the
    duration or the time it is asked about, name no place the memory has no episode of (the
    foil of a contrastive question aside), and claim no arrival at a place it never reached.
    The numbers themselves are the audit's to check (each one an episode's). ``forms``: the ways a
    line in another language says a name ("la cassa", "cassa"); the English claims' words do not apply there.
    """
    said = _QUOTED.sub(" ", text)  # the user's words quoted back are not a claim
    q = decision.query if decision is not None else None
    ep = episode_about(snapshot, decision)
    allowed = {e.goal_name.lower() for e in snapshot.episodes}
    if fields.get("foil"):
        allowed.add(fields["foil"].lower())
    for place in sorted(snapshot.places, key=len, reverse=True):
        if place.lower() not in allowed and _named(said, place, forms):
            return f"claims a past the memory does not hold: names the {place}"
    if (
        q == "past_unknown"
        and "session_s" in fields
        and not re.search(rf"(?<![\w.]){re.escape(fields['session_s'])}(?!\d)", said)
    ):
        return f"does not say the memory covers this session only ({fields['session_s']} s)"
    if ep is None:
        if q == "past_unknown" and (m := re.search(r"\b(lost|forgot\w*|erased|deleted)\b", said, re.I)):
            return f"says its memory of this session is gone ({m.group(0)!r})"
        return None
    if q == "past_places":
        missing = [e.goal_name for e in snapshot.episodes if not _named(said, e.goal_name, forms)]
        if missing:
            return f"does not name every errand ({', '.join(missing)})"
    elif not _named(said, ep.goal_name, forms):
        return f"does not name the place of the episode ({ep.goal_name})"
    numbers = {"past_duration": ("ep_duration", "ep_duration1"), "past_arrival": ("ep_end",)}.get(q or "", ())
    if numbers and not any(re.search(rf"(?<![\w.]){re.escape(fields[n])}(?!\d)", said) for n in numbers if n in fields):
        what = "duration" if q == "past_duration" else "time"
        return f"does not say the {what} the memory holds ({fields[numbers[0]]} s)"
    if forms is not None:
        return None  # the claims below are English words
    moving = snapshot.target is not None and snapshot.nav.status in ("ACCEPTED", "EXECUTING")
    if not moving and (m := _MOVING_NOW.search(said)):
        return f"claims motion now ({m.group(0)!r}) while the robot stands still"
    for m in _STATUS.finditer(said):
        if m.group(0) not in (ep.outcome.upper(), snapshot.nav.status):
            return f"says the status {m.group(0)}, not the episode's ({ep.outcome.upper()})"
    if ep.outcome == "succeeded" and (m := _FAILURE.search(said)):
        return f"says {m.group(0)!r} of an errand that succeeded"
    if ep.outcome != "succeeded":
        for m in _REACHED.finditer(said):
            if not _NEGATED.search(said[max(0, m.start() - 16) : m.start()]):
                return f"claims it {m.group(0)} the {ep.goal_name}, but that errand was {ep.outcome}"
    return None


__all__ = [
    "EPISODE_NUMBER_FIELDS",
    "OUTCOME_WORDS",
    "PAST_CASES",
    "contrast_places",
    "episode_about",
    "episode_durations",
    "episode_numbers",
    "episode_span",
    "past_claim_problem",
    "past_fields",
    "quotable",
]
