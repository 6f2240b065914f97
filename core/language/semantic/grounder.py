"""Waypoints ranked by meaning: the user's words against each place's own words.

Each waypoint's text (its name, aliases, description and ``knowledge`` list from the world
file) is embedded phrase by phrase with :mod:`core.language.semantic.embedder`. A request is
scored against a place by two views of the same evidence, averaged: the whole request's
content words against the place's best-matching phrase (so "dragons and wizards" meets "fantasy
novels with dragons and wizards"), and each content word against its own best phrase, averaged
over the words (so one strong word is not drowned by two weak ones). Cosine similarities of a
static table: comparable within a world, which is all :func:`rank` promises.

Nothing here names a place of a particular world, and nothing sees the explanation frame.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from functools import cache

import numpy as np

from core.language.rules.clauses import cues
from core.language.rules.text import load_prompt, stem, words
from core.language.semantic import embedder
from core.world import Waypoint, World

WHOLE_WEIGHT = 0.5  # the whole request against a place's best phrase; the rest: word by word


@cache
def _lists() -> tuple[frozenset[str], frozenset[str]]:
    cs = cues()
    data = load_prompt("semantic.toml")["content"]
    return frozenset(cs.stop_words | cs.fillers | cs.anaphora | set(data["ignore"])), frozenset(data["keep"])


def content_words(text: str) -> list[str]:
    """The words of ``text`` that say what it is about (function, filler and request words removed);
    a particle after a content word is kept with it ("work out", "lie down")."""
    skip, keep = _lists()
    out: list[str] = []
    for w in words(text):
        if w in keep and out and not out[-1].endswith(tuple(f" {k}" for k in keep)):
            out[-1] = f"{out[-1]} {w}"
        elif w not in skip and len(w) > 1 and not w.isdigit() and w not in out:
            out.append(w)
    return out


def _generic_words(world: World) -> frozenset[str]:
    """Stems in the texts of many of ``world``'s waypoints ("book" in a bookstore): they say
    which kind of place, not which place (the rules weigh them down the same way)."""
    n = len(world.waypoints)
    df: dict[str, int] = {}
    for wp in world.waypoints:
        for s in {stem(w) for w in words(" ".join(place_phrases(wp)))}:
            df[s] = df.get(s, 0) + 1
    return frozenset(s for s, d in df.items() if n >= 4 and d >= max(3, n / 3))


@dataclass(frozen=True)
class _Place:
    id: str
    phrases: tuple[str, ...]
    vectors: np.ndarray  # one unit row per phrase


def place_phrases(wp: Waypoint) -> tuple[str, ...]:
    """A waypoint's own words, phrase by phrase: name, aliases, description, knowledge."""
    texts = [wp.name, *wp.aliases, wp.description, *wp.knowledge]
    seen: list[str] = []
    for t in texts:
        t = " ".join(t.split())
        if t and t.lower() not in (s.lower() for s in seen):
            seen.append(t)
    return tuple(seen)


class SemanticGrounder:
    """``rank(text, world)``: the world's waypoints by how well their knowledge fits the words."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._worlds: dict[int, tuple[World, list[_Place]]] = {}
        self._generic: dict[int, frozenset[str]] = {}

    def prepare(self, world: World) -> list[_Place]:
        """Embed ``world``'s waypoint phrases (once per world object; a few ms)."""
        with self._lock:
            hit = self._worlds.get(id(world))
            if hit is not None and hit[0] is world:
                return hit[1]
            places = []
            for wp in world.waypoints:
                phrases = place_phrases(wp)
                places.append(_Place(wp.id, phrases, embedder.embed(list(phrases))))
            if len(self._worlds) > 8:
                self._worlds.clear()
            self._worlds[id(world)] = (world, places)
            self._generic[id(world)] = _generic_words(world)
            return places

    def rank(self, text: str, world: World, among: tuple[str, ...] | None = None) -> list[tuple[str, float]]:
        """(waypoint id, score) for every waypoint (or only those ``among``), best first.

        No content word at all (a bare "there", "yes"): every score is 0.
        """
        places = [p for p in self.prepare(world) if among is None or p.id in among]
        generic = self._generic[id(world)]
        content = [w for w in content_words(text) if stem(w.split()[0]) not in generic]
        if not content:
            return [(p.id, 0.0) for p in places]
        whole = embedder.embed_one(" ".join(content))
        each = np.stack([embedder.embed_one(w) for w in content])
        scored = []
        for p in places:
            best_whole = float(np.max(p.vectors @ whole))
            best_each = float(np.mean(np.max(each @ p.vectors.T, axis=1)))
            scored.append((p.id, WHOLE_WEIGHT * best_whole + (1 - WHOLE_WEIGHT) * best_each))
        order = {p.id: i for i, p in enumerate(places)}
        return sorted(scored, key=lambda r: (-r[1], order[r[0]]))
