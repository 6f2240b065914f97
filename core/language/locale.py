"""A study's language: which data files say its words, and how its numbers are written.

A language is data: for a code other than English, ``prompts/phrasings.<code>.toml`` (the
robot's lines), ``prompts/frames.<code>.toml`` (the audit's lexicons),
``prompts/llm_narrator_<frame>.<code>.txt`` and ``prompts/llm.<code>.toml`` (the model
narrator's prompts, facts and leads), ``prompts/rules_cues.<code>.toml`` (what the
command layer reads: the rules interpreter's cues in the language) and
``instruments/default.<code>.toml`` (the measures and the pages' texts) and
``web/locales/<code>.toml`` (the pages' own words: buttons, labels). English is the files
without a code (and ``web/locales/en.toml``).

Numbers are written with the language's decimal symbol (Babel's CLDR data: ``0,22`` in
Italian), and a coordinate pair whose numbers carry decimal commas is separated by a
semicolon, ``(0,31; 3,91)``. :func:`delocalize_numbers` reads both back, so the audit checks
a line in any language with the same arithmetic.
"""

from __future__ import annotations

import functools
import hashlib
import re
from importlib import resources
from pathlib import Path

from babel import Locale, UnknownLocaleError
from babel.numbers import get_decimal_symbol

from core.errors import MentalistError

DEFAULT = "en"
_CODE = re.compile(r"[a-z]{2,3}")
FRAMES = ("intentional", "teleological", "mechanistic")
_DOT = re.compile(r"(?<=\d)\.(?=\d)")
_PAIR_DOT = re.compile(r"\(\s*([-+]?\d+(?:\.\d+)?)\s*,\s*([-+]?\d+(?:\.\d+)?)\s*\)")


class LanguageError(MentalistError, ValueError):
    """A language code that is not one, or one whose data files are missing (the message lists them)."""


def _data(package: str, name: str) -> Path:
    return Path(str(resources.files(package) / name))


def suffixed(name: str, language: str) -> str:
    """``phrasings.toml`` in ``language``: ``phrasings.it.toml`` (the name itself for English)."""
    if language == DEFAULT:
        return name
    stem, dot, ext = name.rpartition(".")
    return f"{stem}.{language}.{ext}" if dot else f"{name}.{language}"


def language_files(language: str) -> dict[str, Path]:
    """The data files that say a study's words in ``language``, by their name in the source tree."""
    names = {
        f"prompts/{suffixed('phrasings.toml', language)}": ("prompts", suffixed("phrasings.toml", language)),
        f"prompts/{suffixed('frames.toml', language)}": ("prompts", suffixed("frames.toml", language)),
        f"instruments/{suffixed('default.toml', language)}": ("instruments", suffixed("default.toml", language)),
    }
    for frame in FRAMES:
        name = suffixed(f"llm_narrator_{frame}.txt", language)
        names[f"prompts/{name}"] = ("prompts", name)
    if language != DEFAULT:  # the model narrator's facts and leads (English has them in prompts/llm.toml)
        names[f"prompts/{suffixed('llm.toml', language)}"] = ("prompts", suffixed("llm.toml", language))
        # The command layer's cues (the rules interpreter in the language; English's are not a study's words).
        names[f"prompts/{suffixed('rules_cues.toml', language)}"] = ("prompts", suffixed("rules_cues.toml", language))
    # The participant pages' own words (data of the web package, read as a file: nothing of it is imported).
    names[f"web/locales/{language}.toml"] = ("web", f"locales/{language}.toml")
    return {rel: _data(package, name) for rel, (package, name) in names.items()}


def check_language(language: object) -> str:
    """``language`` when it is a known code whose data files all exist; LanguageError saying what is missing."""
    if not isinstance(language, str) or not _CODE.fullmatch(language):
        raise LanguageError(f'expected a language code of 2 or 3 lower-case letters, got {language!r}; e.g. "it"')
    try:
        Locale.parse(language)
    except (UnknownLocaleError, ValueError):
        raise LanguageError(f"{language!r} is not a language code Babel (CLDR) knows; e.g. en, it, de") from None
    missing = [rel for rel, path in language_files(language).items() if not path.is_file()]
    if missing:
        raise LanguageError(f"language {language!r} lacks {', '.join(missing)}; add them (docs/languages.md says how)")
    return language


def language_sha256(language: str) -> dict[str, str]:
    """The sha256 of each of the language's data files (for the set's provenance)."""
    return {rel: hashlib.sha256(path.read_bytes()).hexdigest() for rel, path in language_files(language).items()}


@functools.cache
def decimal_symbol(language: str) -> str:
    return get_decimal_symbol(Locale.parse(language))


def localize_numbers(text: str, language: str) -> str:
    """``text`` (numbers written with a decimal point) with the language's decimal symbol.

    A pair ``(0.31, 3.91)`` becomes ``(0,31; 3,91)`` where the symbol is a comma.
    """
    symbol = decimal_symbol(language)
    if symbol == ".":
        return text
    if symbol == ",":
        text = _PAIR_DOT.sub(lambda m: f"({m.group(1)}; {m.group(2)})", text)
    return _DOT.sub(symbol, text)


def delocalize_numbers(text: str, language: str) -> str:
    """The inverse of :func:`localize_numbers`: the language's numbers with a decimal point again."""
    symbol = decimal_symbol(language)
    if symbol == ".":
        return text
    number = rf"[-+]?\d+(?:{re.escape(symbol)}\d+)?"
    if symbol == ",":
        text = re.sub(rf"\(\s*({number})\s*;\s*({number})\s*\)", lambda m: f"({m.group(1)}, {m.group(2)})", text)
    return re.sub(rf"(?<=\d){re.escape(symbol)}(?=\d)", ".", text)


__all__ = [
    "DEFAULT",
    "LanguageError",
    "check_language",
    "decimal_symbol",
    "delocalize_numbers",
    "language_files",
    "language_sha256",
    "localize_numbers",
    "suffixed",
]
