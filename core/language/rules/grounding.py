"""Grounding the user's words in the world: each waypoint scored against the utterance.

A waypoint is indexed by its id, name, aliases and description (stemmed); its score
for an utterance is a weighted overlap with the utterance's content words, each
scaled by an inverse document frequency over the world's waypoints, so that words
shared by many places ("book" in a bookstore) say little. Words inside a topic phrase
("... to post *about a wellness book*") weigh less than the thing asked for, unless
nothing else matches. A destination named explicitly must also match the place's
head word (:func:`head_ok`).

In another language (``world_index(world, "it")``) a waypoint is indexed by its name in that
language alone (the world's ``[names.<code>]``: ids, aliases and descriptions are English), with
and without its leading article ("il tavolo della cucina", "tavolo della cucina").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import pairwise

from core.language.rules.clauses import Clause, Cues, content_words, cues, is_content, occurrences
from core.language.rules.text import find, stem, stem_words, words
from core.world import Waypoint, World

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
# that destination's head word matched (see head_ok), so it may pass with less evidence.
THRESHOLD_EXPLICIT = 0.6
THRESHOLD_IMPLICIT = 0.9  # "take me there", "I want to check my email": the evidence is all we have


@dataclass
class Place:
    """One waypoint as the rules see it: its names as stemmed phrases, its name and description words."""

    waypoint: Waypoint
    phrases: list[tuple[str, ...]]  # stemmed name, id and aliases
    name_tokens: set[str]
    desc_tokens: set[str]
    desc_bigrams: set[tuple[str, str]]

    def matches(self, s: str) -> bool:
        """Whether the stem ``s`` is one of the place's name or description words."""
        return s in self.name_tokens or s in self.desc_tokens


@dataclass
class WorldIndex:
    """A world's places and the weight of each word (its IDF over the waypoints)."""

    places: list[Place]
    idf: dict[str, float]
    generic: frozenset[str]  # the fixed generic words plus words shared by many waypoints here


def _content_stems(ws: Sequence[str], cs: Cues) -> list[str]:
    return [stem(w, cs.language) for w in ws if is_content(w, cs)]


def _texts(wp: Waypoint, names: dict[str, str], cs: Cues) -> tuple[list[list[str]], str]:
    """A waypoint's names as word lists, and its description: English's, or the language's name."""
    if cs.language == "en":
        return [words(t) for t in (wp.name, wp.id.replace("_", " "), *wp.aliases)], wp.description
    ws = words(names.get(wp.id, ""), cs.language)
    bare = ws[1:] if len(ws) > 1 and ws[0] in cs.articles else ws
    return [ws, bare], ""


def _build_index(world: World, language: str = "en") -> WorldIndex:
    cs = cues(language)
    names = world.names_in(language) if language != "en" else {}
    places: list[Place] = []
    for wp in world.waypoints:
        texts, description = _texts(wp, names, cs)
        phrases = sorted({tuple(stem_words(t, language)) for t in texts if t}, key=len, reverse=True)
        name_tokens = {s for t in texts for s in _content_stems(t, cs)}
        desc = _content_stems(words(description, language), cs)
        places.append(Place(wp, phrases, name_tokens, set(desc), set(pairwise(desc))))
    n = len(places)
    df: dict[str, int] = {}
    for p in places:
        for s in p.name_tokens | p.desc_tokens:
            df[s] = df.get(s, 0) + 1
    # Normalised so that a word unique to one waypoint weighs 1 and one in every waypoint ~0.
    top = math.log((n + 1) / 1.5) if n else 1.0
    idf = {s: max(0.05, math.log((n + 1) / (d + 0.5)) / top) for s, d in df.items()}
    shared = {s for s, d in df.items() if n >= 4 and d >= max(3, n / 3)}
    return WorldIndex(places, idf, frozenset(cs.generic | shared))


_INDEX_CACHE: dict[tuple[int, str], tuple[World, WorldIndex]] = {}


def world_index(world: World, language: str = "en") -> WorldIndex:
    """The index of ``world`` (its names in ``language``), built once per World object."""
    # Keyed by identity (a World holds dozens of boxes: hashing it on every call costs more).
    hit = _INDEX_CACHE.get((id(world), language))
    if hit is not None and hit[0] is world:
        return hit[1]
    if len(_INDEX_CACHE) > 16:
        _INDEX_CACHE.clear()
    idx = _build_index(world, language)
    _INDEX_CACHE[(id(world), language)] = (world, idx)
    return idx


@dataclass
class Scored:
    """A place's score for an utterance; ``primary`` leaves out words of a topic span."""

    place: Place
    score: float
    primary: float


def _topic_mask(c: Clause, cs: Cues) -> list[bool]:
    """True for words inside an "about ..." span: from the marker to the clause's next cue word or end."""
    mask = [False] * len(c.stems)
    for k, n in occurrences(c.stems, cs.topic_markers):
        j = k + n
        while j < len(c.stems) and j not in c.cue:
            mask[j] = True
            j += 1
    return mask


def score_places(clauses: Sequence[Clause], idx: WorldIndex, cs: Cues) -> list[Scored]:
    """Every waypoint's score for the whole utterance, best first (ties keep the world's order)."""
    content: dict[str, bool] = {}  # stem -> in a topic span only
    bigrams: set[tuple[str, str]] = set()
    for c in clauses:
        mask = _topic_mask(c, cs)
        last = (-2, "")
        for k, s in content_words(c, cs):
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
        results.append(Scored(p, primary + secondary, primary))
    # Prefer the thing asked for over a topic it is about, unless only the topic matches.
    best_primary = max((r.primary for r in results), default=0.0)
    if best_primary >= THRESHOLD_IMPLICIT:
        for r in results:
            r.score = r.primary + TOPIC_WEIGHT * (r.score - r.primary)
    order = {id(p): i for i, p in enumerate(idx.places)}
    return sorted(results, key=lambda r: (-r.score, order[id(r.place)]))


@dataclass
class Destination:
    """What a request clause says after its motion verb."""

    words: list[str] = field(default_factory=list)  # what follows the motion verb, fillers skipped
    stems: list[str] = field(default_factory=list)
    explicit: bool = False  # it names something, rather than "there", "where ...", "her section"
    head: str = ""  # the head word of its first noun phrase (stem)
    content: list[str] = field(default_factory=list)  # its non-generic content stems

    @property
    def mentioned(self) -> str:
        """The destination's first words, as the reply repeats them."""
        return " ".join(self.words[:8])


def destination(c: Clause, idx: WorldIndex, cs: Cues) -> Destination:
    """What the request clause says after its motion verb."""
    k = c.motion_at + c.motion_len if c.motion_at >= 0 else c.body
    while k < len(c.words) and (c.words[k] in cs.destination_skip or k in c.cue):
        k += 1
    ws = c.words[k:]
    while ws and ws[-1] in cs.fillers:
        ws = ws[:-1]
    d = Destination(ws, stem_words(ws, cs.language))
    if not ws or ws[0] in cs.anaphora:
        return d
    d.content = [s for w, s in zip(ws, d.stems, strict=True) if is_content(w, cs) and s not in idx.generic]
    d.explicit = bool(d.content)
    segment: list[str] = []
    for w, s in zip(ws, d.stems, strict=True):
        if w in cs.locative and segment:
            break
        if is_content(w, cs) and s not in idx.generic:
            segment.append(s)
    d.head = segment[-1] if segment else (d.content[-1] if d.content else "")
    return d


def head_ok(p: Place, d: Destination) -> bool:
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
