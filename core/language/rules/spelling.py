"""Spelling tolerance: words nobody spells that way mapped to the words the world and the cues know.

"can i chek my emial somwhere" reads as "can i check my email somewhere". A word is corrected only
when it is unknown, both to the world (every word of its waypoints' names, aliases, descriptions,
knowledge and requests, and of its unserved list) and to the cue lists of ``prompts/``, and to
English at large (the whole words of the MiniLM tokenizer's vocabulary, when it is installed);
and only into a word of the world or the cues, by a small edit distance (optimal string
alignment, through rapidfuzz), with one clear best candidate. Short words are treated with care:
of four or five letters, only a letter left out or two letters swapped ("slep", "tabel") is
mended, never a letter too many ("telly" stays "telly", not "tell"); words of three letters or
fewer, and words with digits, are never touched. Garbage stays garbage: "xqzt" has no word near
it, and a corrected word is only ever a word the world or the cues already hold.

In another language (``corrected(text, world, "it")``) the known words are the world's names in
that language and the words of its cue file (``prompts/rules_cues.<code>.toml``, whose stop words
hold the language's common words), with no vocabulary at large: the same edit rules apply.

Nothing here names a place of a particular world.
"""

from __future__ import annotations

import json
import re
from collections import Counter
from dataclasses import dataclass
from functools import cache
from importlib import resources

from rapidfuzz import process
from rapidfuzz.distance import OSA

from core.language.rules.text import cue_file, fold, stem, words
from core.world import World

MIN_LENGTH = 4  # shorter words are never corrected ("bel", "u", "pls" stay as typed)
SHORT = 5  # up to this length only a missing letter or a swap is mended
_LETTERS = re.compile(r"[a-z]+")


@cache
def _cue_words(language: str = "en") -> frozenset[str]:
    """Every word of the rules' and the semantic layer's cue files (another language's: its rules cues)."""
    out: set[str] = set()
    for name in ("rules_cues.toml", "semantic.toml") if language == "en" else (cue_file(language),):
        text = resources.files("prompts").joinpath(name).read_text(encoding="utf-8")
        body = "\n".join(line.split("#", 1)[0] for line in text.splitlines())  # comments are not cues
        for quoted in re.findall(r'"([^"]*)"', body):
            out.update(words(quoted, language))
    return frozenset(out)


@cache
def _english() -> frozenset[str]:
    """The whole words of the MiniLM tokenizer's vocabulary (about 21,000), or none without it."""
    try:
        from core.language.semantic import minilm

        folder = minilm.model_dir()
        if folder is None:
            return frozenset()
        vocab = json.loads((folder / "tokenizer.json").read_text(encoding="utf-8"))["model"]["vocab"]
    except Exception:  # no model package: the world and the cues alone say what is known
        return frozenset()
    return frozenset(w for w in vocab if w.isascii() and w.isalpha())


@dataclass(frozen=True)
class Speller:
    """One world's vocabulary and how often each word is in it (ties go to the commoner word)."""

    targets: tuple[str, ...]
    counts: Counter[str]
    known: frozenset[str]
    known_stems: frozenset[str]
    by_stem: dict[str, str]  # a stem of the world's -> its commonest word
    language: str = "en"

    @property
    def stems(self) -> list[str]:
        return list(self.by_stem)

    def correct_word(self, w: str) -> str:
        """``w`` mended, or ``w`` itself when it is known or no single word is near enough."""
        s = stem(w, self.language)
        if len(w) < MIN_LENGTH or w in self.known or s in self.known_stems:
            return w
        if self.language == "en" and s in _english_stems():
            return w
        limit = 1 if len(w) <= 7 else 2
        found = process.extract(w, self.targets, scorer=OSA.distance, score_cutoff=limit, limit=12)
        cands = []
        for cand, dist, _ in found:
            if len(w) <= SHORT and not _added_or_swapped(w, cand):
                continue
            if len(cand) < MIN_LENGTH or (dist > 1 and not (_within(w, cand) or _within(cand, w))):
                continue  # two edits only as letters left out or doubled ("spagheti"), never two swaps
            # Nearest first; then one that only puts back letters left out (the commonest slip); then
            # one whose first letter is the typed one; then the world's commoner word.
            cands.append((dist, not _within(w, cand), cand[0] != w[0], -self.counts[cand], cand))
        if not cands and len(w) >= 7:
            # "travling": its stem is one letter from a stem of the world's ("travel").
            near = process.extractOne(s, self.stems, scorer=OSA.distance, score_cutoff=1)
            return self.by_stem[near[0]] if near and len(near[0]) >= 5 else w
        if not cands:
            return w
        cands.sort()
        best = cands[0]
        if len(cands) > 1 and cands[1][:3] == best[:3] and len(w) <= SHORT:
            return w  # two short words equally near ("slep": "sleep" or "slept"?): left alone
        return best[-1]

    def correct(self, text: str) -> str:
        """``text`` folded (lower case, diacritics dropped) with its misspelt words mended."""
        return _LETTERS.sub(lambda m: self.correct_word(m.group(0)), fold(text))


def _within(typed: str, cand: str) -> bool:
    """Whether the letters of ``typed`` occur in ``cand`` in order (only letters were left out)."""
    it = iter(cand)
    return all(c in it for c in typed)


@cache
def _english_stems() -> frozenset[str]:
    return frozenset(stem(w) for w in _english())


def _added_or_swapped(typed: str, cand: str) -> bool:
    """Whether ``cand`` is ``typed`` with one letter put back, or with two neighbours swapped."""
    if len(cand) == len(typed) + 1:
        return any(cand[:i] + cand[i + 1 :] == typed for i in range(len(cand)))
    if len(cand) == len(typed):
        diff = [i for i in range(len(typed)) if typed[i] != cand[i]]
        return len(diff) == 2 and diff[1] == diff[0] + 1 and typed[diff[0]] == cand[diff[1]]
    return False


def _world_text(world: World, language: str = "en") -> list[str]:
    if language != "en":
        return list(world.names_in(language).values())
    texts: list[str] = [*world.unserved]
    for wp in world.waypoints:
        texts += [wp.name, wp.id.replace("_", " "), *wp.aliases, wp.description, *wp.knowledge, *wp.requests]
    return texts


_CACHE: dict[tuple[int, str], tuple[World, Speller]] = {}


def speller(world: World, language: str = "en") -> Speller:
    """The :class:`Speller` of ``world`` (in ``language``), built once per World object (a few ms)."""
    hit = _CACHE.get((id(world), language))
    if hit is not None and hit[0] is world:
        return hit[1]
    counts: Counter[str] = Counter(w for t in _world_text(world, language) for w in words(t, language) if w.isalpha())
    cue = _cue_words(language)
    for w in cue:
        counts[w] += 1
    targets = tuple(sorted(w for w in counts if len(w) >= MIN_LENGTH))
    known = frozenset(counts) | (_english() if language == "en" else frozenset())
    by_stem: dict[str, str] = {}
    for w in sorted(targets, key=lambda t: (-counts[t], t)):
        by_stem.setdefault(stem(w, language), w)
    sp = Speller(targets, counts, known, frozenset(stem(w, language) for w in counts), by_stem, language)
    if len(_CACHE) > 16:
        _CACHE.clear()
    _CACHE[(id(world), language)] = (world, sp)
    return sp


def corrected(text: str, world: World, language: str = "en") -> str:
    """``text`` with its misspelt words mended against ``world``'s vocabulary and the cues (module
    doc); the text as given when nothing needed mending."""
    fixed = speller(world, language).correct(text)
    return text if fixed == fold(text) else fixed
