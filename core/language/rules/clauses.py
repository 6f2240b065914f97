"""Reading an utterance: the generic English cue lists, the clauses, what kind each is, what it asks.

The cues are data (``prompts/rules_cues.toml``): motion verbs, requests, needs,
question starters, stops, greetings, injection patterns and the phrasings of each
query. :func:`split_clauses` cuts the user's words at punctuation and sequence words,
:func:`classify` says what each clause is (a stop, a request, a question, a need...),
and :func:`asked_query` which of ``QUERIES`` the clauses ask about. Nothing here
knows a world.

A language other than English has its own cue file, ``prompts/rules_cues.<code>.toml``, of the
same shape: ``cues("it")`` reads it, and its words and stems are that language's
(:mod:`~core.language.rules.text`).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cache

from core.language.rules.text import (
    WORD,
    cue_file,
    expand_contractions,
    find,
    fold,
    load_prompt,
    starts_with,
    stem,
    stem_words,
    words,
)
from core.language.types import QUERIES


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
    # What differs by language (English's are the defaults: rules_cues.toml does not list them).
    language: str = "en"
    pronouns: frozenset[str] = frozenset(("i", "you", "we", "he", "she", "they", "it"))
    # After one of these a motion word is a noun: "a travel guide", "the park", "my head".
    determiners: frozenset[str] = frozenset(
        ("a", "an", "the", "my", "your", "his", "her", "our", "their", "this", "that", "some", "any", "of")
    )
    polite: tuple[str, ...] = ("please", "kindly", "just")  # skipped after "can you"
    bare_skip: tuple[str, ...] = ("please", "now", "robot")  # left out of a clause compared with stop_alone
    articles: frozenset[str] = frozenset()  # a place's name may open with one ("la cassa")
    # True where a modal needs no subject ("puoi andare ...": Italian drops the pronoun).
    modal_alone: bool = False
    # Words that correct a request just made ("vai alla scrivania, anzi no, al balcone"): none in English.
    corrections: tuple[tuple[str, ...], ...] = ()


@cache
def cues(language: str = "en") -> Cues:
    """The cue lists of ``prompts/rules_cues.toml`` (``rules_cues.<code>.toml``), loaded once."""
    data = load_prompt(cue_file(language))
    lex, intent = data["lexicon"], data["intent"]

    def seqs(items: Iterable[str]) -> tuple[tuple[str, ...], ...]:
        # Longest first, so that "take me" wins over "take" wherever both fit.
        out = {tuple(stem_words(words(s, language), language)) for s in items}
        return tuple(sorted((s for s in out if s), key=lambda s: (-len(s), s)))

    motion = seqs(intent["motion"])
    need = seqs(intent["need"])
    queries = []
    for name in QUERIES:
        q = data.get("queries", {}).get(name)
        if q:
            queries.append((name, seqs(q.get("starts", [])), seqs(q.get("cues", []))))
    other: dict = {}
    if language != "en":
        other = {
            "language": language,
            "pronouns": frozenset(lex["pronouns"]),
            "determiners": frozenset(lex["determiners"]),
            "polite": tuple(intent["polite"]),
            "bare_skip": tuple(intent["bare_skip"]),
            "articles": frozenset(lex["articles"]),
            "modal_alone": bool(intent.get("modal_alone", False)),
            "corrections": seqs(intent.get("corrections", [])),
        }
    return Cues(
        stop_words=frozenset(lex["stop_words"]),
        generic=frozenset(stem(w, language) for w in lex["generic_place_words"]),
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
        **other,
    )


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
PRONOUNS = frozenset(("i", "you", "we", "he", "she", "they", "it"))  # English's (Cues.pronouns)


def split_clauses(text: str, language: str = "en") -> list[Clause]:
    """Clauses at sentence punctuation and commas; each remembers a question mark."""
    t = expand_contractions(fold(text)) if language == "en" else fold(text)
    parts = _SPLIT.split(t)
    out: list[Clause] = []
    for i in range(0, len(parts), 2):
        ws = WORD.findall(parts[i])
        delim = parts[i + 1] if i + 1 < len(parts) else ""
        if ws:
            out.append(Clause(ws, stem_words(ws, language), "?" in delim))
        elif "?" in delim and out:
            out[-1].question_mark = True
    return out


def _skip_fillers(c: Clause, cs: Cues) -> int:
    i = 0
    while i < len(c.words) - 1 and c.words[i] in cs.fillers:
        i += 1
    return i


def has_cue(seq: Sequence[str], options: Iterable[Sequence[str]]) -> bool:
    """Whether any cue of ``options`` occurs in ``seq``."""
    return any(find(seq, cue) >= 0 for cue in options)


def occurrences(seq: Sequence[str], options: Iterable[Sequence[str]]) -> list[tuple[int, int]]:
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
    return [(k, n) for k, n in occurrences(c.stems, cs.motion) if k == 0 or c.words[k - 1] not in cs.determiners]


def classify(c: Clause, cs: Cues) -> None:
    """Set ``c.kind``, its motion cue and its cue positions from generic English cues."""
    i = c.body = _skip_fillers(c, cs)
    body = c.stems[i:]
    motions = [(k, n) for k, n in _motions(c, cs) if k >= i]
    for k, n in motions + occurrences(c.stems, cs.need):
        c.cue.update(range(k, k + n))
    for options in (cs.request_prefixes, cs.question_starters, cs.stop_prefixes):
        for p in options:
            if starts_with(body, p):
                c.cue.update(range(i, i + len(p)))
    # "can you / could you please" before a stop or a request is politeness.
    surface = c.words[i:]  # the word lists below are surface forms ("where", not its stem)
    subject = len(surface) > 1 and surface[1] in cs.request_subjects
    asks_you = len(surface) > 1 and surface[0] in cs.modals and (subject or cs.modal_alone)
    j = 0
    if asks_you:
        j = 2 if subject else 1
        while j < len(surface) - 1 and surface[j] in cs.polite:
            j += 1
    polite = body[j:]
    bare = tuple(stem(w, cs.language) for w in surface if w not in cs.bare_skip)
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
    if has_cue(body, cs.need):
        c.kind = "need"


def take_corrections(clauses: Sequence[Clause], cs: Cues) -> None:
    """After a request, a clause that opens with a correction word ("anzi al divano"), or follows
    one that is only that ("anzi no", "al balcone"), and names something is the request now."""
    requested = after = False
    for c in clauses:
        n = max((len(p) for p in cs.corrections if starts_with(c.stems, p)), default=0)
        named = any(k >= n and is_content(w, cs) for k, w in enumerate(c.words))
        if requested and c.kind == "statement" and (after or n) and named:
            c.kind, c.body = "request", n
            c.cue.update(range(n))
        after = n > 0 and n == len(c.stems)
        requested = requested or c.kind == "request"


def content_words(c: Clause, cs: Cues) -> list[tuple[int, str]]:
    """(position, stem) of the clause's content words: not function words, not cue words."""
    return [
        (k, s) for k, (w, s) in enumerate(zip(c.words, c.stems, strict=True)) if k not in c.cue and is_content(w, cs)
    ]


def is_content(word: str, cs: Cues) -> bool:
    """Whether ``word`` can be evidence for a place: not a function word, a number or a single letter."""
    return word not in cs.stop_words and not word.isdigit() and len(word) > 1


def asked_query(clauses: Sequence[Clause], cs: Cues, strong_only: bool = False) -> str | None:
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
