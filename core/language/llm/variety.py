"""Fewer stock phrases across a session: a line's opening and its words steered away from the recent lines.

A session's narration stream (:class:`~core.language.types.NarrationStream`) keeps the
lines it said last. The model narrator uses that window twice:

* :func:`choose_lead` picks the words a reply starts with among a situation's leads
  (``prompts/llm.toml``), one that no recent line started with, drawn with the line's
  seed (itself drawn from the stream, so the same seed gives the same lines);
* :class:`NoRepeat`, a llama.cpp logits processor, keeps the model from saying again
  any run of :data:`NGRAM` tokens of a recent line: at each step the word that would
  complete such a run is ruled out, so the model words it another way as it goes
  (nothing is generated twice, nothing is cut after it was shown). Facts are said as
  they are: a number, punctuation or a place's name is never ruled out.
"""

from __future__ import annotations

import math
import random
import re
from collections.abc import Callable, Iterable, Sequence
from typing import Any

NGRAM = 5  # tokens: a run this long said in a recent line is not said again


def choose_lead(options: Sequence[str], recent: Sequence[str], seed: int) -> str:
    """One of ``options`` that no line of ``recent`` (oldest first) starts with, drawn with ``seed``;
    the least recently used one when every option was used; "" when there is none."""
    if len(options) <= 1:
        return options[0] if options else ""

    def last_use(option: str) -> int:
        return max((i for i, line in enumerate(recent) if option and line.startswith(option)), default=-1)

    unused = [o for o in options if last_use(o) < 0]
    if unused:
        return random.Random(seed).choice(unused)
    return min(options, key=last_use)


class NoRepeat:
    """A logits processor: no word token that would complete a token run of the recent lines (see the module).

    Only tokens with letters in them are ever ruled out, and never a token of a name in
    ``keep``: numbers, punctuation and names are said as they are, the words around them
    vary. Digits match any digit (the same phrase with another number is the same phrase).
    """

    DIGIT = -1  # what every digit token counts as in a run

    def __init__(
        self, banned: dict[tuple[int, ...], frozenset[int]], digits: Callable[[int], bool], n: int = NGRAM
    ) -> None:
        self.banned = banned
        self.digits = digits
        self.n = n
        self.blocked = 0  # how many times a token was ruled out (for tests and benchmarks)

    @classmethod
    def build(
        cls,
        tokenize: Callable[[str], list[int]],
        piece: Callable[[int], str],
        recent: Iterable[str],
        keep: Iterable[str] = (),
        n: int = NGRAM,
    ) -> NoRepeat:
        """The processor for ``recent`` lines, names in ``keep`` left alone.

        ``tokenize`` gives the model's tokens of a text, ``piece`` the text of one token.
        """
        kept: set[int] = set()
        for name in keep:
            if name.strip():
                kept.update(tokenize(" " + name.strip()))
        texts: dict[int, str] = {}

        def text(token: int) -> str:
            if token not in texts:
                texts[token] = piece(token)
            return texts[token]

        def digit(token: int) -> bool:
            return bool(re.search(r"\d", text(token)))

        banned: dict[tuple[int, ...], set[int]] = {}
        for line in recent:
            tokens = tokenize(line)
            masked = [cls.DIGIT if digit(t) else t for t in tokens]
            for i in range(len(tokens) - n + 1):
                last = tokens[i + n - 1]
                if last in kept or not re.search(r"[A-Za-z]", text(last)) or digit(last):
                    continue
                banned.setdefault(tuple(masked[i : i + n - 1]), set()).add(last)
        return cls({k: frozenset(v) for k, v in banned.items()}, digit, n)

    @classmethod
    def for_model(cls, llama: Any, recent: Iterable[str], keep: Iterable[str] = (), n: int = NGRAM) -> NoRepeat:
        """The processor for ``recent`` lines with a ``llama_cpp.Llama``'s tokenizer (see :meth:`build`)."""
        return cls.build(
            lambda text: llama.tokenize(text.encode("utf-8"), add_bos=False, special=False),
            lambda token: llama.detokenize([token]).decode("utf-8", "replace"),
            recent,
            keep,
            n,
        )

    def __call__(self, input_ids: Any, scores: Any) -> Any:
        """Rule out (score -inf) the tokens that would end a banned run after ``input_ids``."""
        if not self.banned or len(input_ids) < self.n - 1:
            return scores
        tail = [int(t) for t in input_ids[len(input_ids) - self.n + 1 :]]
        ban = self.banned.get(tuple(self.DIGIT if self.digits(t) else t for t in tail))
        if ban:
            self.blocked += 1
            for t in ban:
                scores[t] = -math.inf
        return scores
