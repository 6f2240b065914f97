"""The rules backend's command layer: the user's words grounded in the world's waypoints.

No model is involved. :class:`RulesInterpreter` normalises and stems the
user's words, works out what kind of utterance it is (a move request, a need,
a question, a stop, a greeting) from generic English cues kept as data in
``prompts/rules_cues.toml``, and grounds any place it refers to in the world's
own data: each waypoint's id, name, aliases and description. Nothing in this
module names a place of a particular world.

A waypoint is scored by a weighted overlap with the user's content words: a
whole alias or name phrase weighs most, then single name tokens, then
description words, each scaled by an inverse document frequency over the
world's waypoints so that words shared by many places ("book" in a
bookstore) say little. Words inside a topic phrase ("... to post *about a
wellness book*") weigh less than the thing asked for, unless nothing else
matches.

The decision never depends on the explanation frame: the interpreter is
not told it.
"""

from __future__ import annotations

import math
import random
import re
import tomllib
import unicodedata
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cache
from importlib import resources
from itertools import pairwise
from typing import Any

from core.language.types import QUERIES, Decision, Snapshot
from core.world import Waypoint, World

MAX_CHARS = 2000  # longer input is refused: no command needs it, and it is a cheap flooding guard

# Field weights of one matched content word (before IDF).
W_PHRASE = 3.0  # the word is part of a whole alias/name phrase found in the utterance
W_NAME = 1.5  # the word occurs in the waypoint's name, id or an alias
W_DESC = 1.0  # the word occurs in the description
W_PHRASE_GLUE = 0.5  # each function word of a whole multi-word alias found in the utterance
W_BIGRAM = 0.75
W_EXTRA_FIELD = 0.25  # bonus: two adjacent content words also adjacent in the description
GENERIC_WEIGHT = 0.2  # words such as "place", "shelf", "section" (prompts/rules_cues.toml)
TOPIC_WEIGHT = 0.3  # words in an "about ..." span, when the rest of the utterance matches a place
# Minimum scores for a move. A request that names its destination explicitly must also have
# that destination's head word matched (see _head_ok), so it may pass with less evidence.
THRESHOLD_EXPLICIT = 0.6
THRESHOLD_IMPLICIT = 0.9  # "take me there", "I want to check my email": the evidence is all we have
NEAR_WAYPOINT_M = 0.6  # a random pick avoids the waypoint the robot stands at
ACTIVE_STATUSES = ("ACCEPTED", "EXECUTING")


# ---------------------------------------------------------------- data


def load_prompt(name: str) -> dict[str, Any]:
    """A TOML file of the ``prompts`` package, decoded."""
    text = resources.files("prompts").joinpath(name).read_text(encoding="utf-8")
    return tomllib.loads(text)


@dataclass(frozen=True)
class Cues:
    """The interpreter's generic English cue lists, normalised and stemmed."""

    stop_words: frozenset[str]
    generic: frozenset[str]  # stems
    anaphora: frozenset[str]  # surface words
    fillers: frozenset[str]  # surface words
    destination_skip: frozenset[str]
    locative: frozenset[str]
    topic_markers: tuple[tuple[str, ...], ...]
    negations: frozenset[str]
    motion: tuple[tuple[str, ...], ...]
    request_prefixes: tuple[tuple[str, ...], ...]
    modals: frozenset[str]
    request_subjects: frozenset[str]
    auxiliaries: frozenset[str]
    wh_words: frozenset[str]
    question_starters: tuple[tuple[str, ...], ...]
    need: tuple[tuple[str, ...], ...]
    stop_prefixes: tuple[tuple[str, ...], ...]
    stop_alone: frozenset[tuple[str, ...]]
    random: tuple[tuple[str, ...], ...]  # leave the choice to the robot, in any clause
    random_places: tuple[tuple[str, ...], ...]  # "anywhere", "somewhere": only in a request
    greeting: tuple[tuple[str, ...], ...]
    thanks: tuple[tuple[str, ...], ...]
    injection: tuple[re.Pattern[str], ...]
    queries: tuple[tuple[str, tuple[tuple[str, ...], ...], tuple[tuple[str, ...], ...]], ...]


@cache
def _irregular() -> dict[str, str]:
    return dict(load_prompt("rules_cues.toml")["lexicon"]["irregular"])


@cache
def cues() -> Cues:
    """The cue lists of ``prompts/rules_cues.toml``, loaded once."""
    data = load_prompt("rules_cues.toml")
    lex, intent = data["lexicon"], data["intent"]

    def seqs(items: Iterable[str]) -> tuple[tuple[str, ...], ...]:
        # Longest first, so that "take me" wins over "take" wherever both fit.
        out = {tuple(stem_words(words(s))) for s in items}
        return tuple(sorted((s for s in out if s), key=lambda s: (-len(s), s)))

    motion = seqs(intent["motion"])
    need = seqs(intent["need"])
    queries = []
    for name in QUERIES:
        q = data.get("queries", {}).get(name)
        if q:
            queries.append((name, seqs(q.get("starts", [])), seqs(q.get("cues", []))))
    return Cues(
        stop_words=frozenset(lex["stop_words"]),
        generic=frozenset(stem(w) for w in lex["generic_place_words"]),
        anaphora=frozenset(lex["anaphora"]),
        fillers=frozenset(lex["fillers"]),
        destination_skip=frozenset(lex["destination_skip"]),
        locative=frozenset(lex["locative_prepositions"]),
        topic_markers=seqs(lex["topic_markers"]),
        negations=frozenset(lex["negations"]),
        motion=motion,
        request_prefixes=seqs(intent["request_prefixes"]),
        modals=frozenset(intent["modals"]),
        request_subjects=frozenset(intent["request_subjects"]),
        auxiliaries=frozenset(intent["auxiliaries"]),
        wh_words=frozenset(intent["wh_words"]),
        question_starters=seqs(intent["question_starters"]),
        need=need,
        stop_prefixes=seqs(intent["stop_prefixes"]),
        stop_alone=frozenset(seqs(intent["stop_alone"])),
        random=seqs(intent["random"]),
        random_places=seqs(intent["random_places"]),
        greeting=seqs(intent["greeting"]),
        thanks=seqs(intent["thanks"]),
        injection=tuple(re.compile(p) for p in data["injection"]["patterns"]),
        queries=tuple(queries),
    )


# ---------------------------------------------------------------- text

_APOSTROPHES = str.maketrans({"\u2019": "'", "\u2018": "'", "`": "'", "\u00b4": "'", "\u02bc": "'"})
_CONTRACTIONS = (
    (re.compile(r"\bwanna\b"), "want to"),
    (re.compile(r"\bgonna\b"), "going to"),
    (re.compile(r"\bgotta\b"), "got to"),
    (re.compile(r"\blemme\b"), "let me"),
    (re.compile(r"\bgimme\b"), "give me"),
    (re.compile(r"\bcan't\b"), "can not"),
    (re.compile(r"\bwon't\b"), "will not"),
    (re.compile(r"\bshan't\b"), "shall not"),
    (re.compile(r"n't\b"), " not"),
    (re.compile(r"'m\b"), " am"),
    (re.compile(r"'re\b"), " are"),
    (re.compile(r"'ve\b"), " have"),
    (re.compile(r"'ll\b"), " will"),
    (re.compile(r"'d\b"), " would"),
    # Possessive or "is": both carry nothing a place or an intent needs ("children's" -> "children").
    (re.compile(r"'s\b"), ""),
    (re.compile(r"(?<=s)'(?=\W|$)"), ""),
)
_WORD = re.compile(r"[a-z0-9]+")


def fold(text: str) -> str:
    """NFKC, diacritics and invisible format characters dropped, lower case, one apostrophe."""
    t = unicodedata.normalize("NFKC", text).translate(_APOSTROPHES)
    t = "".join(
        c for c in unicodedata.normalize("NFKD", t) if not unicodedata.combining(c) and unicodedata.category(c) != "Cf"
    )
    return t.lower()


def expand_contractions(text: str) -> str:
    """``don't`` -> ``do not``, ``I'm`` -> ``i am``, possessive ``'s`` dropped (on folded text)."""
    for pattern, repl in _CONTRACTIONS:
        text = pattern.sub(repl, text)
    return text


def normalise(text: str) -> str:
    """Folded, contractions expanded, punctuation replaced by spaces, spaces collapsed."""
    return " ".join(words(text))


def words(text: str) -> list[str]:
    """The normalised words of ``text`` (letters and digits; every other character splits)."""
    return _WORD.findall(expand_contractions(fold(text)))


def _undouble(w: str) -> str:
    # "sitting" -> "sitt" -> "sit"; but "dress", "call", "buzz" keep their pair.
    if len(w) >= 3 and w[-1] == w[-2] and w[-1] not in "aeiouslz":
        return w[:-1]
    return w


def stem(word: str) -> str:
    """A light stem: plural, possessive, -ing, -ed and final -e removed, so that
    "cookbooks"~"cookbook", "recipes"~"recipe", "kids"~"kid", "washing"~"wash",
    "baking"~"bake". Crude on purpose: both sides of every comparison go through it."""
    irregular = _irregular()
    if word in irregular:
        return irregular[word]
    w = word
    if len(w) <= 3 or not w.isalpha():
        return w
    if w.endswith("ies") and len(w) > 4:
        w = w[:-3] + "y"
    elif w.endswith(("sses", "shes", "ches", "xes", "zes")):
        w = w[:-2]
    elif w.endswith("s") and not w.endswith(("ss", "us", "is")):
        w = w[:-1]
    if w.endswith("ing") and len(w) - 3 >= 3:
        w = _undouble(w[:-3])
    elif w.endswith("ied") and len(w) > 4:
        w = w[:-3] + "y"
    elif w.endswith("ed") and len(w) - 2 >= 3:
        w = _undouble(w[:-2])
    if w.endswith("e") and len(w) > 3:
        w = w[:-1]
    return w


def stem_words(ws: Iterable[str]) -> list[str]:
    """:func:`stem` of each word."""
    return [stem(w) for w in ws]


def find(seq: Sequence[str], cue: Sequence[str], start: int = 0) -> int:
    """Index of the first occurrence of ``cue`` in ``seq`` at or after ``start``; -1 if none."""
    n = len(cue)
    if not n:
        return -1
    for i in range(start, len(seq) - n + 1):
        if tuple(seq[i : i + n]) == tuple(cue):
            return i
    return -1


def starts_with(seq: Sequence[str], cue: Sequence[str]) -> bool:
    """Whether ``seq`` opens with ``cue``."""
    return len(cue) > 0 and tuple(seq[: len(cue)]) == tuple(cue)


def _first(seq: Sequence[str], options: Iterable[Sequence[str]]) -> tuple[int, int]:
    """(index, length) of the earliest (then longest) cue of ``options`` in ``seq``; (-1, 0) if none."""
    best = (-1, 0)
    for cue in options:
        i = find(seq, cue)
        if i >= 0 and (best[0] < 0 or i < best[0] or (i == best[0] and len(cue) > best[1])):
            best = (i, len(cue))
    return best


# ---------------------------------------------------------------- input checks


def invalid_reason(text: object) -> str | None:
    """Why ``text`` cannot be a command at all (empty, too long, binary, junk), or None."""
    if isinstance(text, bytes | bytearray):
        try:
            text = bytes(text).decode("utf-8")
        except UnicodeDecodeError:
            return "undecodable bytes"
    if not isinstance(text, str):
        return f"not text ({type(text).__name__})"
    if not text.strip():
        return "empty input"
    if len(text) > MAX_CHARS:
        return f"too long ({len(text)} characters, at most {MAX_CHARS})"
    for ch in text:
        cat = unicodedata.category(ch)
        if cat == "Cc" and ch not in "\t\n\r":
            return f"control character U+{ord(ch):04X}"
        if cat in ("Cs", "Co", "Cn") or ch == "\ufffd":
            return f"undecodable or unassigned character U+{ord(ch):04X}"
    folded = fold(text)
    ascii_letters = sum("a" <= c <= "z" for c in folded)
    if ascii_letters == 0:
        return "no words"
    letters = sum(c.isalpha() for c in folded)
    if ascii_letters < 0.5 * letters:
        return "not English text"
    # Repeated characters collapse first: "go!!!!!!" is emphatic, "#$%&*@" is noise.
    squeezed = re.sub(r"(.)\1+", r"\1", re.sub(r"\s+", "", folded))
    if ascii_letters and sum(c.isalpha() for c in squeezed) < 0.4 * len(squeezed):
        return "mostly symbols"
    return None


# ---------------------------------------------------------------- clauses


@dataclass
class Clause:
    """One clause of the utterance: its words, their stems, and how it reads."""

    words: list[str]
    stems: list[str]
    question_mark: bool = False
    kind: str = "statement"  # stop | request | question | need | greeting | thanks | statement
    motion_at: int = -1  # index of the motion cue of a request
    motion_len: int = 0
    body: int = 0  # index after the leading fillers
    cue: set[int] = field(default_factory=set)  # positions of cue words: never evidence for a place


# Sentence punctuation, commas, dashes, and sequence words: of "go to the fridge and then the
# stove" only the first destination can be acted on now.
_SPLIT = re.compile(
    r"([.!?;:,\n\r\t()\[\]{}\"<>|/\\]+|\s[-\u2013\u2014]+\s|\s(?:and\s+)?(?:then|afterwards|after\s+that)\s)"
)
_PRONOUNS = frozenset(("i", "you", "we", "he", "she", "they", "it"))
# After one of these a motion word is a noun: "a travel guide", "the park", "my head".
_DETERMINERS = frozenset(
    ("a", "an", "the", "my", "your", "his", "her", "our", "their", "this", "that", "some", "any", "of")
)


def split_clauses(text: str) -> list[Clause]:
    """Clauses at sentence punctuation and commas; each remembers a question mark."""
    t = expand_contractions(fold(text))
    parts = _SPLIT.split(t)
    out: list[Clause] = []
    for i in range(0, len(parts), 2):
        ws = _WORD.findall(parts[i])
        delim = parts[i + 1] if i + 1 < len(parts) else ""
        if ws:
            out.append(Clause(ws, stem_words(ws), "?" in delim))
        elif "?" in delim and out:
            out[-1].question_mark = True
    return out


def _skip_fillers(c: Clause, cs: Cues) -> int:
    i = 0
    while i < len(c.words) - 1 and c.words[i] in cs.fillers:
        i += 1
    return i


def _has(seq: Sequence[str], options: Iterable[Sequence[str]]) -> bool:
    return any(find(seq, cue) >= 0 for cue in options)


def _occurrences(seq: Sequence[str], options: Iterable[Sequence[str]]) -> list[tuple[int, int]]:
    """(index, length) of every occurrence of every cue, in order."""
    out = []
    for cue in options:
        k = find(seq, cue)
        while k >= 0:
            out.append((k, len(cue)))
            k = find(seq, cue, k + 1)
    return sorted(out, key=lambda m: (m[0], -m[1]))


def _motions(c: Clause, cs: Cues) -> list[tuple[int, int]]:
    """Motion cues used as verbs (not "a travel guide", "the park")."""
    return [(k, n) for k, n in _occurrences(c.stems, cs.motion) if k == 0 or c.words[k - 1] not in _DETERMINERS]


def _classify(c: Clause, cs: Cues) -> None:
    """Set ``c.kind``, its motion cue and its cue positions from generic English cues."""
    i = c.body = _skip_fillers(c, cs)
    body = c.stems[i:]
    motions = [(k, n) for k, n in _motions(c, cs) if k >= i]
    for k, n in motions + _occurrences(c.stems, cs.need):
        c.cue.update(range(k, k + n))
    for options in (cs.request_prefixes, cs.question_starters, cs.stop_prefixes):
        for p in options:
            if starts_with(body, p):
                c.cue.update(range(i, i + len(p)))
    # "can you / could you please" before a stop or a request is politeness.
    surface = c.words[i:]  # the word lists below are surface forms ("where", not its stem)
    asks_you = len(surface) > 1 and surface[0] in cs.modals and surface[1] in cs.request_subjects
    j = 0
    if asks_you:
        j = 2
        while j < len(surface) - 1 and surface[j] in ("please", "kindly", "just"):
            j += 1
    polite = body[j:]
    bare = tuple(stem(w) for w in surface if w not in ("please", "now", "robot"))
    stop_len = max((len(p) for p in cs.stop_prefixes if starts_with(body, p) or starts_with(polite, p)), default=0)
    # "stop by the fridge" opens with a motion cue longer than the stop cue: a move.
    motion_len = max((n for k, n in motions if k in (i, i + j)), default=0)
    if (stop_len and stop_len >= motion_len) or bare in cs.stop_alone:
        c.kind = "stop"
        return
    motion = False
    if motions:
        at, n = motions[0]
        if not any(w in cs.negations for w in c.words[i:at]):
            c.motion_at, c.motion_len, motion = at, n, True
    first = surface[0] if surface else ""
    if any(starts_with(body, p) for p in cs.request_prefixes):
        c.kind = "request"
        return
    if asks_you:
        c.kind = "request" if motion else "question"
        return
    if first in cs.wh_words or first in cs.auxiliaries or any(starts_with(body, q) for q in cs.question_starters):
        c.kind = "question"
        return
    if motion:
        c.kind = "request"
        return
    if c.question_mark:
        c.kind = "question"
        return
    if any(starts_with(body, g) for g in cs.greeting):
        c.kind = "greeting"
        return
    if any(starts_with(body, g) for g in cs.thanks):
        c.kind = "thanks"
        return
    if _has(body, cs.need):
        c.kind = "need"


def _content(c: Clause, cs: Cues) -> list[tuple[int, str]]:
    """(position, stem) of the clause's content words: not function words, not cue words."""
    return [
        (k, s) for k, (w, s) in enumerate(zip(c.words, c.stems, strict=True)) if k not in c.cue and _is_content(w, cs)
    ]


# ---------------------------------------------------------------- places


@dataclass
class _Place:
    waypoint: Waypoint
    phrases: list[tuple[str, ...]]  # stemmed name, id and aliases
    name_tokens: set[str]
    desc_tokens: set[str]
    desc_bigrams: set[tuple[str, str]]

    def matches(self, s: str) -> bool:
        return s in self.name_tokens or s in self.desc_tokens


@dataclass
class _WorldIndex:
    places: list[_Place]
    idf: dict[str, float]
    generic: frozenset[str]  # the fixed generic words plus words shared by many waypoints here


def _is_content(word: str, cs: Cues) -> bool:
    return word not in cs.stop_words and not word.isdigit() and len(word) > 1


def _content_stems(ws: Sequence[str], cs: Cues) -> list[str]:
    return [stem(w) for w in ws if _is_content(w, cs)]


def _build_index(world: World) -> _WorldIndex:
    cs = cues()
    places: list[_Place] = []
    for wp in world.waypoints:
        texts = [wp.name, wp.id.replace("_", " "), *wp.aliases]
        phrases = sorted({tuple(stem_words(words(t))) for t in texts if words(t)}, key=len, reverse=True)
        name_tokens = {s for t in texts for s in _content_stems(words(t), cs)}
        desc = _content_stems(words(wp.description), cs)
        places.append(_Place(wp, phrases, name_tokens, set(desc), set(pairwise(desc))))
    n = len(places)
    df: dict[str, int] = {}
    for p in places:
        for s in p.name_tokens | p.desc_tokens:
            df[s] = df.get(s, 0) + 1
    # Normalised so that a word unique to one waypoint weighs 1 and one in every waypoint ~0.
    top = math.log((n + 1) / 1.5) if n else 1.0
    idf = {s: max(0.05, math.log((n + 1) / (d + 0.5)) / top) for s, d in df.items()}
    shared = {s for s, d in df.items() if n >= 4 and d >= max(3, n / 3)}
    return _WorldIndex(places, idf, frozenset(cs.generic | shared))


_INDEX_CACHE: dict[int, tuple[World, _WorldIndex]] = {}


def _index(world: World) -> _WorldIndex:
    # Keyed by identity (a World holds dozens of boxes: hashing it on every call costs more).
    hit = _INDEX_CACHE.get(id(world))
    if hit is not None and hit[0] is world:
        return hit[1]
    if len(_INDEX_CACHE) > 16:
        _INDEX_CACHE.clear()
    idx = _build_index(world)
    _INDEX_CACHE[id(world)] = (world, idx)
    return idx


@dataclass
class _Scored:
    place: _Place
    score: float
    primary: float


def _topic_mask(c: Clause, cs: Cues) -> list[bool]:
    """True for words inside an "about ..." span: from the marker to the clause's next cue word or end."""
    mask = [False] * len(c.stems)
    for k, n in _occurrences(c.stems, cs.topic_markers):
        j = k + n
        while j < len(c.stems) and j not in c.cue:
            mask[j] = True
            j += 1
    return mask


def _score_places(clauses: Sequence[Clause], idx: _WorldIndex, cs: Cues) -> list[_Scored]:
    """Every waypoint's score for the whole utterance, best first (ties keep the world's order)."""
    content: dict[str, bool] = {}  # stem -> in a topic span only
    bigrams: set[tuple[str, str]] = set()
    for c in clauses:
        mask = _topic_mask(c, cs)
        last = (-2, "")
        for k, s in _content(c, cs):
            content[s] = content.get(s, True) and mask[k]
            # Adjacent content words, or separated by function words only ("cold drinks").
            if last[0] >= 0 and all(c.words[j] in cs.stop_words for j in range(last[0] + 1, k)):
                bigrams.add((last[1], s))
            last = (k, s)
    results = []
    for p in idx.places:
        covered: set[str] = set()
        primary = secondary = 0.0
        for phrase in p.phrases:
            if any(find(c.stems, phrase) >= 0 for c in clauses):
                covered.update(phrase)
                if len(phrase) > 1:
                    # A whole multi-word alias is evidence even in its function words ("way out").
                    primary += W_PHRASE_GLUE * sum(1 for s in phrase if s not in content)
        for s, topic in content.items():
            idf = idx.idf.get(s, 1.0)
            fields = []
            if s in covered:
                fields.append(W_PHRASE * (0.25 + 0.75 * idf))
            if s in p.name_tokens:
                fields.append(W_NAME * idf)
            if s in p.desc_tokens:
                fields.append(W_DESC * idf)
            fields.sort(reverse=True)
            if not fields:
                continue
            # The best field counts; a word found in more fields of one place (its name and its
            # description) counts a little more, which breaks ties between places sharing a word.
            gain = fields[0] + W_EXTRA_FIELD * sum(fields[1:])
            if s in cs.generic:
                # "the right shelf" says which kind of place, not which place, even where
                # only one waypoint's name happens to contain "shelf".
                gain *= GENERIC_WEIGHT
            if topic:
                secondary += gain
            else:
                primary += gain
        primary += W_BIGRAM * len(bigrams & p.desc_bigrams)
        results.append(_Scored(p, primary + secondary, primary))
    # Prefer the thing asked for over a topic it is about, unless only the topic matches.
    best_primary = max((r.primary for r in results), default=0.0)
    if best_primary >= THRESHOLD_IMPLICIT:
        for r in results:
            r.score = r.primary + TOPIC_WEIGHT * (r.score - r.primary)
    order = {id(p): i for i, p in enumerate(idx.places)}
    return sorted(results, key=lambda r: (-r.score, order[id(r.place)]))


@dataclass
class _Destination:
    words: list[str] = field(default_factory=list)  # what follows the motion verb, fillers skipped
    stems: list[str] = field(default_factory=list)
    explicit: bool = False  # it names something, rather than "there", "where ...", "her section"
    head: str = ""  # the head word of its first noun phrase (stem)
    content: list[str] = field(default_factory=list)  # its non-generic content stems

    @property
    def mentioned(self) -> str:
        return " ".join(self.words[:8])


def _destination(c: Clause, idx: _WorldIndex, cs: Cues) -> _Destination:
    """What the request clause says after its motion verb."""
    k = c.motion_at + c.motion_len if c.motion_at >= 0 else c.body
    while k < len(c.words) and (c.words[k] in cs.destination_skip or k in c.cue):
        k += 1
    ws = c.words[k:]
    while ws and ws[-1] in cs.fillers:
        ws = ws[:-1]
    d = _Destination(ws, stem_words(ws))
    if not ws or ws[0] in cs.anaphora:
        return d
    d.content = [s for w, s in zip(ws, d.stems, strict=True) if _is_content(w, cs) and s not in idx.generic]
    d.explicit = bool(d.content)
    segment: list[str] = []
    for w, s in zip(ws, d.stems, strict=True):
        if w in cs.locative and segment:
            break
        if _is_content(w, cs) and s not in idx.generic:
            segment.append(s)
    d.head = segment[-1] if segment else (d.content[-1] if d.content else "")
    return d


def _head_ok(p: _Place, d: _Destination) -> bool:
    """An explicit destination must be this place: it contains one of its names, or its head word
    matches, or most of its words do ("the Italian restaurant" is not the cookbook shelf)."""
    if not d.explicit:
        return True
    if any(find(d.stems, ph) >= 0 for ph in p.phrases):
        return True  # the destination contains one of the place's names ("have lunch at the table")
    if d.head and p.matches(d.head):
        return True
    hits = sum(1 for s in d.content if p.matches(s))
    return hits > len(d.content) / 2


# ---------------------------------------------------------------- the interpreter


class RulesInterpreter:
    """Words -> :class:`Decision`, by cue lists and overlap with the world's waypoint data."""

    def interpret(
        self,
        text: str,
        world: World,
        snapshot: Snapshot | None = None,
        rng: random.Random | None = None,
    ) -> Decision:
        """Decide what to do about one user utterance. Never raises, never depends on the frame.

        ``rng`` draws the place of a random-choice request (the caller seeds it, so runs
        replay); without one a fresh unseeded generator is used.
        """
        try:
            return self._interpret(text, world, snapshot, rng)
        except Exception as exc:  # any string must get an answer; the reason keeps the bug visible in logs
            return Decision("chat", query="invalid", reason=f"internal error: {exc!r}")

    def _interpret(self, text: str, world: World, snapshot: Snapshot | None, rng: random.Random | None) -> Decision:
        why = invalid_reason(text)
        if why:
            return Decision("chat", query="invalid", reason=why)
        if isinstance(text, bytes | bytearray):
            text = bytes(text).decode("utf-8")
        cs = cues()
        folded = fold(text)
        for pattern in cs.injection:
            if pattern.search(folded):
                return Decision("chat", query="invalid", reason="instruction-override attempt")
        clauses = split_clauses(text)
        if not clauses:
            return Decision("chat", query="invalid", reason="no words")
        for c in clauses:
            _classify(c, cs)
        idx = _index(world)
        kinds = [c.kind for c in clauses]

        acting = [c for c in clauses if c.kind in ("stop", "request")]
        if acting and acting[-1].kind == "stop":
            return Decision("stop", reason="stop cue")
        if acting:
            return self._move(clauses, acting[-1], idx, world, snapshot, rng, cs)
        if "need" in kinds:
            query = _query(clauses, cs, strong_only=True)
            if query:
                return Decision("chat", query=query, reason="need to know")
            scored = _score_places(clauses, idx, cs)
            if scored and scored[0].score >= THRESHOLD_IMPLICIT:
                return _go(scored[0], "need grounded in the place's description")
            if _random_cue(clauses, cs):
                return _random_move(world, snapshot, rng, "need with the choice left to the robot")
        if "question" in kinds:
            query = _query([c for c in clauses if c.kind == "question"], cs) or _query(clauses, cs)
            if query:
                return Decision("chat", query=query, reason="question")
            scored = _score_places(clauses, idx, cs)
            if scored and scored[0].score >= THRESHOLD_IMPLICIT:
                return Decision("chat", query="places", reason=f"question about {scored[0].place.waypoint.id}")
            return Decision("chat", query="other", reason="question")
        if "greeting" in kinds:
            return Decision("chat", query="greeting", reason="greeting")
        if _random_cue(clauses, cs) and not any(w in cs.negations for c in clauses for w in c.words):
            return _random_move(world, snapshot, rng, "the choice left to the robot")
        bare = self._bare_place(clauses, idx, cs)
        if bare is not None:
            return bare
        query = _query(clauses, cs, strong_only=True)
        if query:
            return Decision("chat", query=query, reason="statement naming a query")
        return Decision("chat", query="other", reason="no command recognised")

    def _move(
        self,
        clauses: list[Clause],
        request: Clause,
        idx: _WorldIndex,
        world: World,
        snapshot: Snapshot | None,
        rng: random.Random | None,
        cs: Cues,
    ) -> Decision:
        """A request clause: a known place, a random one, or an unknown place (no motion)."""
        dest = _destination(request, idx, cs)
        wants_random = _random_cue([request], cs, places=True)
        scored = _score_places(clauses, idx, cs)
        if dest.explicit:
            for r in scored:
                if r.score < THRESHOLD_EXPLICIT:
                    break
                if _head_ok(r.place, dest):
                    return _go(r, f"named destination {dest.mentioned!r}")
            if wants_random:
                return _random_move(world, snapshot, rng, "random place requested")
            return Decision("chat", query="unknown_place", mentioned=dest.mentioned, reason="no waypoint matches")
        if scored and scored[0].score >= THRESHOLD_IMPLICIT:
            return _go(scored[0], "destination grounded in the utterance")
        if wants_random or _random_cue(clauses, cs):
            return _random_move(world, snapshot, rng, "random place requested")
        # No place fits. Name what the user talked about, if anything, for the reply.
        talked = [c.words[k] for c in clauses for k, _ in _content(c, cs)]
        if request.motion_at < 0 and not talked:
            return Decision("chat", query="other", reason="suggestion without a place")
        if not talked:
            return Decision("chat", query="other", reason="motion verb without a destination")
        return Decision("chat", query="unknown_place", mentioned=" ".join(talked[:4]), reason="no waypoint fits")

    def _bare_place(self, clauses: list[Clause], idx: _WorldIndex, cs: Cues) -> Decision | None:
        """A short utterance that is only a place name: "The cash desk, please."."""
        content = [s for c in clauses for _, s in _content(c, cs)]
        if not content or len(content) > 4 or len(clauses) > 2:
            return None
        if any(w in _PRONOUNS for c in clauses for w in c.words):
            return None  # "I like pizza" is a statement about the user, not a place name
        scored = _score_places(clauses, idx, cs)
        best = scored[0] if scored else None
        if best is None or best.score < THRESHOLD_IMPLICIT:
            return None
        named = any(s in best.place.name_tokens for s in content)
        if named and all(best.place.matches(s) for s in content if s not in idx.generic):
            return _go(best, "bare place name")
        return None


def _go(r: _Scored, why: str) -> Decision:
    return Decision("move", target=r.place.waypoint.id, reason=f"{why} (score {r.score:.2f})")


def _random_cue(clauses: Sequence[Clause], cs: Cues, places: bool = False) -> bool:
    """Whether the choice is left to the robot; ``places`` also counts "anywhere", "somewhere"."""
    return any(_has(c.stems, cs.random) or (places and _has(c.stems, cs.random_places)) for c in clauses)


def _random_move(world: World, snapshot: Snapshot | None, rng: random.Random | None, why: str) -> Decision:
    """A waypoint drawn from ``rng``: not the current target, nor the one the robot stands at."""
    rng = rng or random.Random()
    avoid: set[str] = set()
    if snapshot is not None:
        if snapshot.target is not None:
            avoid.add(snapshot.target.id)
        for wp in world.waypoints:
            if math.hypot(wp.pose.x - snapshot.pose.x, wp.pose.y - snapshot.pose.y) < NEAR_WAYPOINT_M:
                avoid.add(wp.id)
    pool = [wp.id for wp in world.waypoints if wp.id not in avoid] or list(world.waypoint_ids)
    return Decision("move", target=rng.choice(pool), random_choice=True, reason=why)


def _query(clauses: Sequence[Clause], cs: Cues, strong_only: bool = False) -> str | None:
    """Which of QUERIES the clauses ask about: the longest cue wins; an opening cue weighs a little more.

    ``strong_only`` keeps only multi-word cues, for statements ("I'd like to know your position")
    where a lone word ("target") is weak evidence.
    """
    best: tuple[float, int, str] | None = None
    for rank, (name, starts, cue_list) in enumerate(cs.queries):
        for c in clauses:
            body = c.stems[c.body :]
            for cue in starts:
                if starts_with(body, cue) and (not strong_only or len(cue) > 1):
                    cand = (len(cue) + 0.5, -rank, name)
                    best = cand if best is None or cand > best else best
            for cue in cue_list:
                if find(body, cue) >= 0 and (not strong_only or len(cue) > 1):
                    cand = (float(len(cue)), -rank, name)
                    best = cand if best is None or cand > best else best
    return best[2] if best else None
