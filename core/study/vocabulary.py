"""Mentalistic vocabulary in free text, counted with the frames' own lexicons (``prompts/frames.toml``).

The same lexicons and the same light stemming as the narration audit (``core.language.audit``):
a participant's "it wanted to get there" hits ``mental`` once (want), "the goal of the task" hits
``purpose`` twice. Entries with punctuation ("linear.x", "m/s") are matched literally.
"""

from __future__ import annotations

import re
from functools import cache

from core.language.rules.text import expand_contractions, load_prompt, stem

GROUPS = ("mental", "purpose", "operational")  # the stances' vocabularies; first_person is the speaker's, not counted
_WORD = re.compile(r"[a-z0-9]+")


def _stems(text: str) -> list[str]:
    return [stem(w) for w in _WORD.findall(expand_contractions(text.lower()))]


@cache
def lexicons() -> dict[str, tuple[tuple[tuple[str, ...], ...], tuple[re.Pattern[str], ...]]]:
    """Per group: the plain entries as stem sequences, and the literal entries as patterns."""
    out = {}
    for group in GROUPS:
        entries = load_prompt("frames.toml")["lexicon"][group]
        plain = [e for e in entries if re.fullmatch(r"[A-Za-z' ]+", e)]
        literal = [e for e in entries if e not in plain]
        out[group] = (
            # two entries may share a stem (think, thought): each stem sequence counted once
            tuple(dict.fromkeys(tuple(_stems(e)) for e in plain)),
            tuple(re.compile(r"(?<![\w.])" + re.escape(e.lower()) + (r"(?![\w])" if e[-1].isalnum() else ""))
                  for e in literal),
        )  # fmt: skip
    return out


def count(text: str) -> dict[str, int]:
    """How many times each group's words occur in ``text``."""
    words = _stems(text or "")
    lowered = (text or "").lower()
    out = {}
    for group, (plain, literal) in lexicons().items():
        n = 0
        for seq in plain:
            k = len(seq)
            n += sum(1 for i in range(len(words) - k + 1) if tuple(words[i : i + k]) == seq)
        n += sum(len(p.findall(lowered)) for p in literal)
        out[group] = n
    return out
