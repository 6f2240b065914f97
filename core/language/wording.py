"""A line's words in the study's language: the world's place names, the snapshot's values, the grammar.

A snapshot carries what the robot knows as it knows it: the places by their English display names
(and waypoint ids), the navigation status by its GoalStatus name (``EXECUTING``), the position
source (``odometry``), the recovery's name (``spin``), the controller's message ("the goal (1.50,
2.00) is inside an obstacle"). English says them so. Another language says them from data:

* the place and world names from the world file's ``[names.<code>]`` table (``core.world``): a
  world without a name for one of its places in the language is refused (:class:`WorldError`);
* the values from ``[values]`` of ``prompts/phrasings.<code>.toml``: ``status``, ``outcome``,
  ``source``, ``recovery`` (a word for every value the simulator and the agent produce, checked
  when the file is read), ``words`` (``then``: the join of a list of places in order) and
  ``error`` (each controller message of ``core/nav`` as a pattern, ``{name}`` standing for the
  numbers it quotes, and ``"*"`` for a message none of them matches);
* the ``[grammar]``: ``articles`` that a name may begin with ("la cassa": the fact check also
  finds "cassa" in "alla cassa") and ``contractions`` ("a la" = "alla"), applied to the line.

ROS names in code style (``NavigateToPose``, ``Twist``, ``linear.x``, ``navigation_time``,
``cmd_vel``) are the mechanistic frame's vocabulary in every language: the phrasings write them,
no value table changes them.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import cache
from typing import Any

from core.language.types import Alternatives, Decision, Snapshot
from core.nav.status import IDLE, GoalStatus

# Every value a snapshot's fields carry that a language must have a word for (the status of a goal,
# of an episode, how an episode ended, where the position comes from, which recovery runs).
OUTCOMES = ("active", "succeeded", "aborted", "canceled", "preempted", "rejected")
REQUIRED_VALUES: dict[str, tuple[str, ...]] = {
    "status": (IDLE, *(s.name for s in GoalStatus), *(o.upper() for o in OUTCOMES)),
    "outcome": OUTCOMES,
    "source": ("odometry",),
    "recovery": ("spin", "backup", "wait"),
    "words": ("then",),
}


def _language_error(message: str) -> Exception:
    from core.language.locale import LanguageError

    return LanguageError(message)


def _pattern(english: str) -> re.Pattern[str]:
    """An English message with ``{name}`` holes as a regex matching the whole message."""
    parts = re.split(r"\{(\w+)\}", english)
    out = []
    for i, part in enumerate(parts):
        out.append(re.escape(part) if i % 2 == 0 else rf"(?P<{part}>.+?)")
    return re.compile("".join(out) + r"\Z", re.DOTALL)


def _joinable(pair: str) -> re.Pattern[str]:
    """A preposition + article ("a la", "a l'") as whole words, any case."""
    tail = r"(?=\w)" if pair.endswith("'") else r"(?!\w)"
    return re.compile(rf"(?<![\w']){re.escape(pair)}{tail}", re.IGNORECASE)


@dataclass(frozen=True)
class Values:
    """A language's ``[values]`` and ``[grammar]`` (see the module's docstring)."""

    language: str
    words: dict[str, dict[str, str]]
    errors: tuple[tuple[re.Pattern[str], str], ...]
    other_error: str
    articles: tuple[str, ...]
    contractions: tuple[tuple[re.Pattern[str], str], ...]

    def word(self, kind: str, value: str) -> str:
        """The word for ``value`` of ``kind`` (status, outcome, source, recovery, words, error)."""
        if kind == "error":
            return self.error(value)
        table = self.words.get(kind, {})
        if value in table:
            return table[value]
        raise _language_error(
            f'prompts/phrasings.{self.language}.toml: [values.{kind}] has no word for {value!r}; add {value} = "..."'
        )

    def error(self, message: str) -> str:
        """A controller's message in the language: the first pattern it matches, filled with its numbers."""
        for pattern, said in self.errors:
            m = pattern.match(message)
            if m:
                return said.format_map(m.groupdict())
        return self.other_error

    def contract(self, text: str) -> str:
        """``text`` with each preposition + article joined as the language writes it ("a la" -> "alla")."""
        for pattern, joined in self.contractions:
            text = pattern.sub(lambda m, j=joined: j[0].upper() + j[1:] if m.group(0)[0].isupper() else j, text)
        return text

    def forms(self, name: str) -> list[str]:
        """The ways a line says ``name``: as given, and without its article ("la cassa", "cassa")."""
        out = [name]
        lowered = name.lower()
        for article in self.articles:
            if lowered.startswith(article) and len(name) > len(article):
                out.append(name[len(article) :])
                break
        return out


@cache
def values(language: str) -> Values:
    """The ``[values]`` and ``[grammar]`` of ``prompts/phrasings.<language>.toml``; LanguageError where incomplete."""
    from core.language.locale import suffixed
    from core.language.rules.text import load_prompt

    name = suffixed("phrasings.toml", language)
    data: dict[str, Any] = load_prompt(name)
    table = data.get("values", {})
    words = {kind: dict(table.get(kind, {})) for kind in REQUIRED_VALUES}
    for kind, needed in REQUIRED_VALUES.items():
        lacking = [v for v in needed if not str(words[kind].get(v, "")).strip()]
        if lacking:
            raise _language_error(f"prompts/{name}: [values.{kind}] lacks {', '.join(lacking)}; add a word for each")
    errors = dict(table.get("error", {}))
    other = errors.pop("*", "")
    if not str(other).strip():
        raise _language_error(f'prompts/{name}: [values.error] lacks "*", the words for a message no pattern matches')
    grammar = data.get("grammar", {})
    pairs = sorted(dict(grammar.get("contractions", {})).items(), key=lambda kv: -len(kv[0]))
    contractions = tuple((_joinable(pair), str(joined)) for pair, joined in pairs)
    return Values(
        language=language,
        words=words,
        errors=tuple((_pattern(en), str(said)) for en, said in errors.items()),
        other_error=str(other),
        articles=tuple(str(a).lower() for a in grammar.get("articles", ())),
        contractions=contractions,
    )


@dataclass(frozen=True)
class Wording:
    """One language's words for one world: its names and the language's values."""

    language: str
    names: dict[str, str]  # waypoint id (and "world") -> name in the language
    by_english: dict[str, str]  # English display name -> name in the language
    values: Values

    def place(self, waypoint_id: str) -> str:
        """A waypoint's name in the language (an id the world lacks: said as it is written)."""
        return self.names.get(waypoint_id, waypoint_id.replace("_", " "))

    def say(self, kind: str, value: str) -> str:
        """The word for ``value``: a place id, the world, a status, outcome, source, recovery or error."""
        if kind == "place":
            return self.place(value)
        if kind == "world":
            return self.names["world"]
        return self.values.word(kind, value)

    def snapshot(self, s: Snapshot) -> Snapshot:
        """``s`` with its place names in the language (its ids, statuses and numbers as they are)."""
        target = replace(s.target, name=self.place(s.target.id)) if s.target is not None else None
        places = tuple(self.by_english.get(p, p) for p in s.places)
        episodes = tuple(replace(e, goal_name=self.place(e.goal)) for e in s.episodes)
        return replace(s, target=target, places=places, episodes=episodes)

    def decision(self, d: Decision | None) -> Decision | None:
        """``d`` with the names of the places it weighs in the language."""
        if isinstance(d, Alternatives) and d.options:
            return replace(d, option_names=tuple(self.place(o) for o in d.options))
        return d

    def forms(self, name: str) -> list[str]:
        return self.values.forms(name)

    def names_said(self, s: Snapshot) -> list[str]:
        """Every form of every name the (localized) snapshot holds: the audit leaves them out of its checks."""
        names = [*s.places, s.target.name if s.target else "", self.names["world"], *(e.goal_name for e in s.episodes)]
        return [f for n in names if n.strip() for f in self.forms(n)]


@cache
def wording(language: str, world: str) -> Wording:
    """The words of ``language`` for the world called ``world`` (its [names.<language>] table)."""
    from core.world import world_named

    w = world_named(world)
    names = w.check_names(language)
    by_english = {wp.name: names[wp.id] for wp in w.waypoints}
    return Wording(language, names, by_english, values(language))


# A token of a line: letters and digits, joined by "." or "_" into one identifier (linear.x, cmd_vel).
_TOKEN = re.compile(r"[^\W_]+(?:[._][^\W_]+)*")


def tokens(text: str) -> set[str]:
    """The lower-case tokens of ``text`` that hold a letter (``{fields}`` left out)."""
    text = re.sub(r"\{\w+\}", " ", text)
    return {t.lower() for t in _TOKEN.findall(text) if any(c.isalpha() for c in t)}


def strings(data: Any) -> list[str]:
    """Every string in a loaded TOML table, nested tables and lists included, in order."""
    if isinstance(data, str):
        return [data]
    if isinstance(data, dict):
        return [s for v in data.values() for s in strings(v)]
    if isinstance(data, list):
        return [s for v in data for s in strings(v)]
    return []


@cache
def english_words(language: str) -> frozenset[str]:
    """The English words a line in ``language`` must not say: the words of ``phrasings.toml`` and of the
    values English says as they are (statuses, the position source, the recoveries, the controller's
    messages of [values.error]), less the words the language's phrasings write too (a word of both
    languages, "robot", or an identifier) and the identifiers of its ``[terms] kept``."""
    from core.language.locale import suffixed
    from core.language.past import OUTCOME_WORDS
    from core.language.rules.text import load_prompt

    if language == "en":
        return frozenset()
    own = load_prompt(suffixed("phrasings.toml", language))
    english = set().union(*(tokens(t) for t in strings(load_prompt("phrasings.toml"))))
    for kind in ("status", "source", "recovery"):
        english |= {v.lower() for v in REQUIRED_VALUES[kind]}
    english |= set().union(*(tokens(t) for t in OUTCOME_WORDS.values()))
    english |= set().union(*(tokens(t) for t in own.get("values", {}).get("error", {})))
    kept = {t.lower() for t in own.get("terms", {}).get("kept", ())}
    theirs = set().union(*(tokens(t) for t in strings({k: v for k, v in own.items() if k not in ("values", "terms")})))
    theirs -= {v.lower() for v in REQUIRED_VALUES["status"]}  # never a word of the language, even where written
    return frozenset(english - theirs - kept)


def english_in(text: str, language: str) -> list[str]:
    """The English words (:func:`english_words`) ``text`` says, sorted; none for English."""
    return sorted(tokens(text) & english_words(language))


def written(text: str, language: str) -> str:
    """A line (numbers written with a point) as ``language`` writes it: its decimal symbol (0,22), a
    preposition joined to a name's article ("alla cassa"). English: as it is."""
    if language == "en":
        return text
    from core.language.locale import localize_numbers

    return values(language).contract(localize_numbers(text, language))


def names_said(snapshot: Snapshot, language: str) -> list[str]:
    """Every form of every name a line in ``language`` may say of ``snapshot`` (none for English: the
    snapshot's own names are those, nor for a snapshot that names no world: it holds no place)."""
    if language == "en" or not snapshot.world:
        return []
    w = wording(language, snapshot.world)
    return w.names_said(w.snapshot(snapshot))


Say = Callable[[str, str], str]

__all__ = [
    "OUTCOMES",
    "REQUIRED_VALUES",
    "Say",
    "Values",
    "Wording",
    "english_in",
    "english_words",
    "names_said",
    "strings",
    "tokens",
    "values",
    "wording",
    "written",
]
