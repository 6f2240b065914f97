"""``mentalist study freeze``: fix a study's design before its data, and hold the server to it.

:func:`freeze` hashes a built set (its manifest and every file the manifest lists), the
instruments and the analysis settings into the set's ``freeze.json``
(:mod:`core.formats.freeze` says exactly what the record holds). A frozen set is then served only
as frozen: :func:`verify_set` (called by :func:`core.study.stimulus_set.load_stimulus_set`) refuses
a set whose files changed, and :func:`verify_instruments` (called by the study's
:class:`core.study.flow.Study`) refuses other instruments, each naming the changed file. The
server records the freeze's digest with every participant it assigns, so the report can say whose
data came from which frozen design (:mod:`core.study.provenance`).
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from core.errors import MentalistError
from core.formats import FormatError
from core.formats.analysis import load_analysis
from core.formats.freeze import (
    FREEZE,
    CodeInfo,
    FreezeRecord,
    FrozenAnalysis,
    FrozenFile,
    FrozenSet,
    digest,
    read_freeze,
)
from core.formats.stimulus_set import MANIFEST, read_manifest
from core.paths import sha256_file

SHOWN = 3  # changed files named in one message, then "and N more"


class FreezeError(MentalistError):
    """A set, instruments or analysis settings that cannot be frozen: one line saying which and why."""


class FrozenChanged(MentalistError):
    """A frozen study's set or instruments changed since the freeze: the message names the file."""


@dataclass(frozen=True)
class Frozen:
    """A set's freeze record, read and checked, and its digest (the sha256 of ``freeze.json``)."""

    record: FreezeRecord
    sha256: str
    raw: bytes

    @property
    def frozen_at(self) -> str:
        return self.record.frozen_at


def _utc_now() -> str:
    return dt.datetime.now(dt.UTC).replace(microsecond=0).isoformat().replace("+00:00", "Z")


def _code() -> CodeInfo:
    from core.stimuli.study.items import code_version, version

    return CodeInfo(mentalist=version("mentalist"), sha256=code_version())


def _set_files(root: Path) -> FrozenSet:
    """The set's manifest and every file it lists, hashed from disk; refuses a set that differs from its manifest."""
    try:
        manifest, raw = read_manifest(root)
    except FormatError as exc:
        raise FreezeError(str(exc)) from None
    files: dict[str, str] = {}
    for rel, sha in sorted(manifest.files.items()):
        path = root / rel
        if not path.is_file():
            raise FreezeError(f"{path}: missing (manifest.json lists it); rebuild or copy the whole set, then freeze")
        files[rel] = sha256_file(path)
        if files[rel] != sha:
            raise FreezeError(f"{path}: does not match its sha256 in manifest.json; rebuild the set, then freeze")
    return FrozenSet(
        study=manifest.study.name,
        study_sha256=manifest.study.sha256,
        manifest_sha256=digest(raw),
        files=files,
    )


def freeze(
    root: Path | str, analysis: Path | str | None = None, instruments: Path | str | None = None
) -> dict[str, Any]:
    """Write ``root``/freeze.json for the set in ``root``, the ``instruments`` (default: the shipped
    ones) and the ``analysis`` settings (default: ``studies/analysis.toml``); returns what was frozen.

    Raises:
        FreezeError: the set is not one, or differs from its manifest; the freeze cannot be written.
        InstrumentsError, AnalysisSettingsError: the file is missing or does not check.
    """
    from core.formats.analysis import DEFAULT_FILE as DEFAULT_ANALYSIS
    from core.study.instruments import DEFAULT_FILE as DEFAULT_INSTRUMENTS
    from core.study.instruments import load_for_language, load_instruments
    from core.study.stimulus_set import StimulusSetError, load_stimulus_set

    root = Path(root)
    if not root.is_dir():
        raise FreezeError(f"{root}: not a folder; give the folder a stimulus set was built into")
    ins_path = Path(instruments) if instruments else DEFAULT_INSTRUMENTS
    analysis_path = Path(analysis) if analysis else DEFAULT_ANALYSIS
    try:  # the lists and items as the server reads them (the files are hashed below, once)
        sset = load_stimulus_set(root, verify=False, check_freeze=False)
    except StimulusSetError as exc:
        raise FreezeError(str(exc)) from None
    # the instruments the server will show: those of each of the set's languages (default.it.toml beside default.toml)
    given = load_instruments(ins_path)
    by_language = {lang: load_for_language(given, lang) for lang in sset.languages}
    ins = by_language[sset.languages[0]]
    ins_path = ins.source
    settings = load_analysis(analysis_path)
    settings.check_scale(ins.ist["min"], ins.ist["max"], str(ins_path))
    previous = _previous(root)
    record = FreezeRecord(
        frozen_at=_utc_now(),
        code=_code(),
        set=_set_files(root),
        instruments=FrozenFile(file=str(ins_path), sha256=sha256_file(ins_path)),
        analysis=FrozenAnalysis(file=str(analysis_path), sha256=sha256_file(analysis_path), settings=settings),
        instruments_by_language={
            lang: FrozenFile(file=str(i.source), sha256=sha256_file(i.source))
            for lang, i in by_language.items()
            if lang != sset.languages[0]
        },
    )
    raw = record.to_bytes()
    path = root / FREEZE
    tmp = path.with_name(f".{FREEZE}.tmp")
    try:
        tmp.write_bytes(raw)
        tmp.replace(path)
    except OSError as exc:
        raise FreezeError(f"{path}: cannot write it ({exc.strerror or exc})") from None
    return {
        "freeze": str(path),
        "sha256": digest(raw),
        "frozen_at": record.frozen_at,
        "replaces": previous,
        "set": {"manifest_sha256": record.set.manifest_sha256, "files": len(record.set.files)},
        "instruments": record.instruments.model_dump(),
        "analysis": {"file": record.analysis.file, "sha256": record.analysis.sha256},
        "code": record.code.model_dump(),
    }


def _previous(root: Path) -> str | None:
    """The digest of the freeze this one replaces (None if the set was not frozen, or its record is unreadable)."""
    try:
        found = read_freeze(root)
    except FormatError:
        return None
    return digest(found[1]) if found else None


def read_frozen(root: Path | str) -> Frozen | None:
    """The set's freeze, or None if it is not frozen; a FrozenChanged if its record cannot be read."""
    try:
        found = read_freeze(root)
    except FormatError as exc:
        raise FrozenChanged(str(exc)) from None
    if found is None:
        return None
    record, raw = found
    return Frozen(record=record, sha256=digest(raw), raw=raw)


def _changed(names: list[str]) -> str:
    more = len(names) - SHOWN
    return ", ".join(names[:SHOWN]) + (f" and {more} more" if more > 0 else "")


def verify_set(root: Path | str, frozen: Frozen) -> None:
    """Refuse a frozen set whose manifest or any listed file changed, is missing, or was added since."""
    root = Path(root)
    record = frozen.record.set
    changed = [rel for rel, sha in record.files.items() if not (root / rel).is_file() or sha256_file(root / rel) != sha]
    try:
        manifest, raw = read_manifest(root)
        listed = set(manifest.files)
    except FormatError:
        raw, listed = b"", set(record.files)
    changed += sorted(listed - set(record.files))  # a file the manifest lists now that was not frozen
    if digest(raw) != record.manifest_sha256:
        changed.append(MANIFEST)  # last: a changed video or subtitle file is named before the manifest
    if changed:
        raise FrozenChanged(
            f"{root}: frozen at {frozen.frozen_at} ({FREEZE} {frozen.sha256[:12]}), but changed since: "
            f"{_changed(changed)}; serve the frozen files, or freeze the set again (mentalist study freeze)"
        )


def verify_instruments(path: Path | str, frozen: Frozen, root: Path | str, language: str | None = None) -> None:
    """Refuse instruments whose bytes differ from the frozen ones of ``language`` (wherever they are read from)."""
    path = Path(path)
    expected = frozen.record.instruments_of(language)
    if sha256_file(path) != expected.sha256:
        raise FrozenChanged(
            f"{path}: not the instruments the set {root} was frozen with at {frozen.frozen_at} "
            f"({expected.file}, sha256 {expected.sha256[:12]}); serve with those, or freeze the set again"
        )


__all__ = ["FreezeError", "Frozen", "FrozenChanged", "freeze", "read_frozen", "verify_instruments", "verify_set"]
