"""A frozen design (``freeze.json`` in a built set's folder): what ``mentalist study freeze`` fixed, and when.

The record holds the sha256 of everything a participant is shown and of how the data will be
analysed, so a preregistration can cite one digest (the sha256 of this file's bytes) and a later
``study serve`` can refuse anything that changed since:

* ``set``: the sha256 of ``manifest.json`` (the set's identity, as the study database records it)
  and of every file the manifest lists under ``files`` (videos, subtitles, transcripts, each
  ``item.json``, ``lists.csv``, the preview page, the trajectory images), each hashed from the disk
  at freeze time. The build's own state (``.build/``), dotfiles and ``freeze.json`` itself are not
  part of the set.
* ``instruments``: the sha256 of the instruments file's bytes (the pages, the slider, Godspeed, the
  attention checks) and the path it was read from: those of the set's first language;
  ``instruments_by_language`` has the file of each of a set's other languages (default.it.toml).
* ``analysis``: the sha256 of the analysis settings file's bytes, its path, and the settings
  themselves (:class:`core.formats.analysis.AnalysisSettings`).
* ``frozen_at`` (UTC) and ``code``: the mentalist version and the code's sha256
  (:func:`core.stimuli.study.items.code_version`) that froze it.

The record is written once per freeze; freezing again replaces it (and its digest).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from pydantic import BaseModel, ConfigDict

from core.formats import FormatError, parse_versioned
from core.formats.analysis import AnalysisSettings

FORMAT = "mentalist-freeze/1"
FREEZE = "freeze.json"
REFREEZE = "freeze it again: mentalist study freeze SET --analysis FILE"


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CodeInfo(_Model):
    """The code that froze the design."""

    mentalist: str  # the package's version
    sha256: str  # the code and libraries (core.stimuli.study.items.code_version)


class FrozenSet(_Model):
    """The stimulus set: its manifest's sha256 (its identity) and every file it lists, hashed from disk."""

    study: str  # the study file's name, as the manifest gives it
    study_sha256: str  # the study file's sha256, as the manifest gives it
    manifest_sha256: str
    files: dict[str, str]  # relative path -> sha256, every file of manifest.json's files


class FrozenFile(_Model):
    """A file the study reads: where it was read from when frozen, and the sha256 of its bytes."""

    file: str
    sha256: str


class FrozenAnalysis(FrozenFile):
    """The analysis settings file, and the settings it held."""

    settings: AnalysisSettings


class FreezeRecord(_Model):
    """``freeze.json``: a frozen design."""

    format: str = FORMAT
    frozen_at: str  # ISO 8601, UTC, seconds: 2026-12-20T18:05:00Z
    code: CodeInfo
    set: FrozenSet
    instruments: FrozenFile
    analysis: FrozenAnalysis
    instruments_by_language: dict[str, FrozenFile] = {}  # a set's further languages' instruments

    def instruments_of(self, language: str | None) -> FrozenFile:
        """The frozen instruments a participant in ``language`` is shown (the first language's if not listed)."""
        return self.instruments_by_language.get(language or "", self.instruments)

    def to_bytes(self) -> bytes:
        """The file's bytes (stable for the same record: its digest names it)."""
        return (json.dumps(self.model_dump(mode="json"), ensure_ascii=False, indent=2) + "\n").encode()


def digest(raw: bytes) -> str:
    """The sha256 of a freeze record's bytes: the frozen design's name."""
    return hashlib.sha256(raw).hexdigest()


def parse_freeze(raw: bytes, where: Path | str) -> FreezeRecord:
    """A record from its bytes (a file's, or a database's copy); FormatError naming ``where`` otherwise."""
    return parse_versioned(raw, where, FreezeRecord, FORMAT, "a freeze record", REFREEZE)


def read_freeze(root: Path | str) -> tuple[FreezeRecord, bytes] | None:
    """The freeze record of the set in ``root`` and its bytes; None when the set is not frozen."""
    path = Path(root) / FREEZE
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise FormatError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    return parse_freeze(raw, path), raw


__all__ = [
    "FORMAT",
    "FREEZE",
    "CodeInfo",
    "FreezeRecord",
    "FrozenAnalysis",
    "FrozenFile",
    "FrozenSet",
    "digest",
    "parse_freeze",
    "read_freeze",
]
