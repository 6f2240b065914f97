"""Text for the rules: normalisation, words and light stems, cue matching, and input checks.

Both sides of every comparison the rules make (the user's words, the world's names and
descriptions, the cue lists of ``prompts/rules_cues.toml``) go through the same
:func:`words` and :func:`stem`, so that "cookbooks" meets "cookbook" and "children's"
meets "children".

Another language (``language`` = ``"it"``) reads ``prompts/rules_cues.<code>.toml``: its words are
folded the same way but no English contraction is expanded (an apostrophe splits: "all'ingresso"
is "all ingresso"), and its stem is that file's ``[lexicon.irregular]`` table, then the longest of
its ``[lexicon] stem_endings`` dropped where three letters or more remain ("scaffali" and
"scaffale" both "scaffal").
"""

from __future__ import annotations

import re
import tomllib
import unicodedata
from collections.abc import Iterable, Sequence
from functools import cache
from importlib import resources
from typing import Any

MAX_INPUT_CHARS = 2000  # longer input is refused: no command needs it, and it is a cheap flooding guard


def load_prompt(name: str) -> dict[str, Any]:
    """A TOML file of the ``prompts`` package, decoded."""
    text = resources.files("prompts").joinpath(name).read_text(encoding="utf-8")
    return tomllib.loads(text)


@cache
def _irregular() -> dict[str, str]:
    return dict(load_prompt("rules_cues.toml")["lexicon"]["irregular"])


def cue_file(language: str = "en") -> str:
    """The rules' cue file of ``language``: ``rules_cues.toml``, ``rules_cues.it.toml``."""
    return "rules_cues.toml" if language == "en" else f"rules_cues.{language}.toml"


@cache
def _stemming(language: str) -> tuple[dict[str, str], tuple[str, ...]]:
    """Another language's irregular table and its endings, longest first."""
    lex = load_prompt(cue_file(language))["lexicon"]
    return dict(lex.get("irregular", {})), tuple(sorted(lex.get("stem_endings", []), key=len, reverse=True))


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
WORD = re.compile(r"[a-z0-9]+")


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


def words(text: str, language: str = "en") -> list[str]:
    """The normalised words of ``text`` (letters and digits; every other character splits)."""
    if language != "en":
        return WORD.findall(fold(text))  # no English contraction: an apostrophe splits ("all'ingresso")
    return WORD.findall(expand_contractions(fold(text)))


def _undouble(w: str) -> str:
    # "sitting" -> "sitt" -> "sit"; but "dress", "call", "buzz" keep their pair.
    if len(w) >= 3 and w[-1] == w[-2] and w[-1] not in "aeiouslz":
        return w[:-1]
    return w


def stem(word: str, language: str = "en") -> str:
    """A light stem: plural, possessive, -ing, -ed and final -e removed, so that
    "cookbooks"~"cookbook", "recipes"~"recipe", "kids"~"kid", "washing"~"wash",
    "baking"~"bake". Crude on purpose: both sides of every comparison go through it.
    Another language: the module doc."""
    if language != "en":
        table, endings = _stemming(language)
        if word in table:
            return table[word]
        if len(word) <= 3 or not word.isalpha():
            return word
        for end in endings:
            if word.endswith(end) and len(word) - len(end) >= 3:
                return word[: -len(end)]
        return word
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


def stem_words(ws: Iterable[str], language: str = "en") -> list[str]:
    """:func:`stem` of each word."""
    return [stem(w, language) for w in ws]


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
    if len(text) > MAX_INPUT_CHARS:
        return f"too long ({len(text)} characters, at most {MAX_INPUT_CHARS})"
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
