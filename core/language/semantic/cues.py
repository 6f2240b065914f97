"""What the words of a request say beyond their meaning: the places they name, whether they ask
for a place by a name, and the short follow-ups of a dialogue ("the first", "no, the other one").

Generic English from ``prompts/semantic.toml``; nothing here names a place of a particular world.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Iterable, Sequence
from functools import cache

from core.language.rules.clauses import has_cue, occurrences
from core.language.rules.text import find, load_prompt, stem, words
from core.language.semantic.grounder import content_words
from core.world import Waypoint, World


@cache
def _followups() -> dict[str, tuple[tuple[str, ...], ...]]:
    data = load_prompt("semantic.toml")["followups"]
    out = {}
    for name, phrases in data.items():
        seqs = {tuple(stem(w) for w in words(p)) for p in phrases}
        out[name] = tuple(sorted((s for s in seqs if s), key=len, reverse=True))
    return out


def _names(wp: Waypoint) -> tuple[str, ...]:
    """The names a waypoint goes by: its name, its id in words, its aliases."""
    return (wp.name, wp.id.replace("_", " "), *wp.aliases)


def _stems(text: str) -> list[str]:
    return [stem(w) for w in words(text)]


def names_said(text: str, world: World) -> dict[str, int]:
    """Each waypoint whose name, id or an alias the words contain, with the longest such one's length."""
    stems = _stems(text)
    out: dict[str, int] = {}
    for wp in world.waypoints:
        for phrase in _names(wp):
            cue = _stems(phrase)
            if len(cue) > out.get(wp.id, 0) and find(stems, cue) >= 0:
                out[wp.id] = len(cue)
    return out


def _uncovered(seq: list[str], cues: Iterable[Sequence[str]]) -> list[bool]:
    """For each item of ``seq``, whether no occurrence of one of ``cues`` covers it."""
    keep = [True] * len(seq)
    for i, n in occurrences(seq, cues):
        keep[i : i + n] = [False] * n
    return keep


def _phrase_in(cue: list[str], texts: tuple[str, ...]) -> bool:
    """Whether the stemmed words ``cue`` occur, in order, in one of ``texts``."""
    return any(find(_stems(t), cue) >= 0 for t in texts)


def shared_name(text: str, world: World, target: str) -> tuple[tuple[str, ...], str]:
    """The places a name said for ``target`` stands for, when it names more than ``target``, and the
    words left when it is taken out; ((), "") when an own name of ``target`` was said.

    "Take me to the bedroom to get changed": "bedroom" is an alias of the bed, and also in the
    names of the bedroom TV and the descriptions of the wardrobe and the desk: it names a room, and
    "to get changed" says which of its places. "Go to the bed" names the bed alone.
    """
    ws = words(text)
    stems = [stem(w) for w in ws]
    others = [o for o in world.waypoints if o.id != target]
    said: list[list[str]] = []
    for phrase in _names(world.waypoint(target)):
        cue = _stems(phrase)
        if find(stems, cue) < 0:
            continue
        if not any(_phrase_in(cue, _names(o)) for o in others):
            return (), ""  # a name of the target's own ("bed", "double bed")
        said.append(cue)
    if not said:
        return (), ""
    room = tuple(
        p.id for p in world.waypoints if p.id == target or any(_phrase_in(c, (*_names(p), p.description)) for c in said)
    )
    return room, " ".join(w for w, k in zip(ws, _uncovered(stems, said), strict=True) if k)


_CLAUSE = re.compile(r"[,;:.!?]+|\s(?:but|rather|instead)\s", re.IGNORECASE)


@cache
def _denials() -> tuple[tuple[str, ...], ...]:
    return tuple(tuple(words(d)) for d in load_prompt("semantic.toml")["content"]["denials"])


def _denied(part: str) -> bool:
    ws = words(part)
    return ws[:1] == ["not"] or has_cue(ws, _denials())


def affirmed(text: str) -> str:
    """The words without the parts that turn a place or a wish down, when something is left to go
    by: "I don't want to sit on the sofa, I want to lie in bed" is about the bed, "not the sofa, the
    bed" too. A need said with a negation stays ("I can't sleep", "I don't remember its title"), and
    so does the text as said when nothing, or everything, is turned down."""
    parts = [p for p in _CLAUSE.split(text) if p.strip()]
    kept = [p for p in parts if not _denied(p)]
    if len(kept) == len(parts) or not content_words(" ".join(kept)):
        return text
    return ", ".join(p.strip() for p in kept)


@cache
def _repairs() -> re.Pattern[str]:
    phrases = sorted(load_prompt("semantic.toml")["content"]["repairs"], key=len, reverse=True)
    body = "|".join(r"[\s,.]+".join(map(re.escape, p.split())) for p in phrases)
    return re.compile(rf"\b(?:{body})\b", re.IGNORECASE)


def repaired(text: str) -> str:
    """The request as corrected while it was said: what follows the last correction ("go to the sink,
    no wait, the fridge": "the fridge"), when that says something; else the words as said ("no, wait
    here" is a stop)."""
    cuts = [m.end() for m in _repairs().finditer(text.replace("\u2019", "'"))]
    if not cuts:
        return text
    rest = text[cuts[-1] :].strip(" ,.;:!-\u2026")
    return rest if content_words(rest) else text


@cache
def _destination_cues() -> tuple[frozenset[str], frozenset[str]]:
    data = load_prompt("semantic.toml")["content"]
    return frozenset(data["destination_words"]), frozenset(data["determiners"])


def a_kind_here(mentioned: str, world: World) -> bool:
    """Whether the place the words ask for starts with a word of the world's own places ("the books
    about quantum mechanics", "the shelf with Game of Thrones"): a place here, described by what is
    found there, not one the world lacks ("the garage")."""
    head = words(mentioned)[:1]
    if not head:
        return False
    own = (w for wp in world.waypoints for w in words(" ".join([wp.name, *wp.aliases, wp.description])))
    return stem(head[0]) in {stem(w) for w in own}


@cache
def _robot_cues() -> tuple[frozenset[str], tuple[tuple[str, ...], ...]]:
    data = load_prompt("semantic.toml")["content"]
    return frozenset(data["robot_words"]), tuple(tuple(words(f)) for f in data["request_forms"])


def addresses_the_robot(text: str) -> bool:
    """Whether the words speak of the robot ("where are YOU going?"), a polite request form aside
    ("someone rang the bell, can you see who it is?" asks for something done, not about the robot)."""
    robot, forms = _robot_cues()
    ws = words(text)
    return any(k and w in robot for w, k in zip(ws, _uncovered(ws, forms), strict=True))


def names_a_destination(text: str) -> bool:
    """Whether the words ask for a place by a name ("... to the garage"), not only for what is done there."""
    to, det = _destination_cues()
    ws = words(text)
    return any(a in to and b in det for a, b in itertools.pairwise(ws))


def said_alone(text: str, kind: str) -> tuple[str, ...] | None:
    """The cue of ``kind`` the utterance consists of (fillers aside), or None."""
    stems = [stem(w) for w in words(text)]
    for cue in _followups()[kind]:
        n = len(cue)
        for i in range(len(stems) - n + 1):
            if tuple(stems[i : i + n]) == cue:
                rest = [w for j, w in enumerate(words(text)) if not i <= j < i + n]
                if not content_words(" ".join(rest)):
                    return cue
    return None
