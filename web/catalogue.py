"""The participant's own words per language: ``web/locales/<code>.toml``, a ``[ui]`` and a ``[lab]`` table each.

The study's texts (consent, instructions, the measures) come from the instruments file of the
study's language; ``[ui]`` holds the pages' buttons, labels and screen-reader texts (the study
server's pages and the jsPsych experiment), ``[lab]`` the lab's Textual screens (``tui/lab``).
Every catalogue has exactly the keys of the English one in each table, so nothing a participant
sees falls back to English.
"""

from __future__ import annotations

import functools
import hashlib
import tomllib
from importlib import resources
from pathlib import Path

from core.errors import MentalistError

LOCALES = Path(str(resources.files("web") / "locales"))
REFERENCE = "en"
TABLES = ("ui", "lab")


class CatalogueError(MentalistError, ValueError):
    """No catalogue for a language, or one whose keys differ from the English catalogue's."""


def catalogue_path(language: str) -> Path:
    return LOCALES / f"{language}.toml"


@functools.cache
def catalogue(language: str, table: str = "ui") -> dict[str, str]:
    """The ``[table]`` texts of ``language`` (``ui``: the pages, ``lab``: the lab's screens);
    CatalogueError if it has none or its keys differ from English."""
    path = catalogue_path(language)
    if not path.is_file():
        have = ", ".join(sorted(p.stem for p in LOCALES.glob("*.toml")))
        raise CatalogueError(f"no page texts for language {language!r}: add web/locales/{language}.toml (have {have})")
    try:
        texts = tomllib.loads(path.read_text(encoding="utf-8"))[table]
    except (tomllib.TOMLDecodeError, KeyError) as exc:
        raise CatalogueError(f"{path}: not a [{table}] table of texts ({exc})") from None
    if language != REFERENCE:
        expected = set(catalogue(REFERENCE, table))
        missing, extra = sorted(expected - set(texts)), sorted(set(texts) - expected)
        if missing or extra:
            raise CatalogueError(
                f"{path}: [{table}] keys differ from {REFERENCE}.toml (missing {missing}, unknown {extra})"
            )
    return {k: str(v) for k, v in texts.items()}


def lab_texts(language: str) -> dict[str, str]:
    """The lab's screens' texts in ``language`` (the ``[lab]`` table)."""
    return catalogue(language, "lab")


def catalogue_sha256(language: str) -> str:
    return hashlib.sha256(catalogue_path(language).read_bytes()).hexdigest()


__all__ = ["LOCALES", "TABLES", "CatalogueError", "catalogue", "catalogue_path", "catalogue_sha256", "lab_texts"]
