"""The audit of a built set, and ``mentalist stimuli check DIR``: hashes and audits re-verified.

Every robot line of every framed item goes through the manipulation check of ``mentalist
audit`` (:func:`core.stimuli.audit.audit_lines`): in its frame, and every number it says held
by the state it recorded. A failure names the item, the line of its transcript and the text.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from core.errors import MentalistError
from core.formats import FormatError
from core.formats.stimulus_set import LISTS, TRANSCRIPT, read_lists, read_manifest
from core.formats.transcript import read_transcript
from core.paths import sha256_file
from core.stimuli.audit import audit_lines


class CheckError(MentalistError):
    """The folder is not a built stimulus set (no readable manifest); exit status 2."""


def audit_transcript(path: Path, item: str, frame: str | None = None) -> list[str]:
    """One line per failing robot line of the transcript at ``path`` (JSON lines), naming ``item``.

    ``frame``, when given, is the item's frame: a line narrated in another one fails too.
    """
    failures = []
    try:
        lines = read_transcript(path)
    except FormatError as exc:
        return [f"{item}: {exc}"]
    robot = 0
    for n, line in enumerate(lines, 1):
        if line.get("role") != "robot":
            continue
        robot += 1
        verdicts, _ = audit_lines([line])
        problems = [] if not verdicts else list(verdicts[0]["problems"])
        if frame is not None and line.get("frame") != frame:
            problems.append(f"said in {line.get('frame')!r}, not in the item's frame {frame!r}")
        if problems or (verdicts and not verdicts[0]["ok"]):
            t = line.get("t")
            when = f"t={t:.2f}" if isinstance(t, int | float) else "t=?"
            failures.append(f"{item}: {path.name} line {n} ({when}): {line.get('text')!r}: {'; '.join(problems)}")
    if robot == 0:
        failures.append(f"{item}: {path.name} has no robot line: nothing explains the behaviour")
    return failures


def audit_items(out: Path, study: Any, tick: Callable[[], None] | None = None) -> list[str]:
    """Audit every framed item of a build of ``study`` in ``out``; the failures, one per line."""
    failures = []
    for task in study.tasks:
        for language in study.languages:
            for frame in study.frames:
                name = study.item(task.id, frame, language)
                failures += audit_transcript(out / name / TRANSCRIPT, name, frame)
                if tick is not None:
                    tick()
    return failures


def check(out: str | Path) -> dict[str, Any]:
    """Re-verify a built set: every file the manifest lists against its sha256, every item's
    transcript against the audit, ``lists.csv`` against the items. Returns ``{"ok", "files",
    "problems", "audited"}``.

    Raises:
        CheckError: ``out`` has no readable ``manifest.json``.
    """
    out = Path(out)
    try:
        manifest, _ = read_manifest(out)
    except FormatError as exc:
        raise CheckError(str(exc)) from None
    problems = []
    for rel, sha in sorted(manifest.files.items()):
        path = out / rel
        if not path.is_file():
            problems.append(f"{rel}: missing")
        elif sha256_file(path) != sha:
            problems.append(f"{rel}: sha256 differs from the manifest (changed since the build)")
    audited = 0
    for item in manifest.items:
        if not item.explained or item.transcript is None:
            continue
        audited += 1
        problems += audit_transcript(out / item.transcript, item.item, item.condition)
    known = {item.item for item in manifest.items}
    try:
        for n, row in enumerate(read_lists(out / LISTS, language=manifest.study.language), 2):
            if row.item not in known:
                problems.append(f"{LISTS} line {n}: item {row.item!r} is not in the manifest")
            elif row.view not in manifest.item(row.item).views:
                problems.append(f"{LISTS} line {n}: item {row.item!r} has no {row.view!r} view")
    except FormatError as exc:
        problems.append(str(exc))
    files = manifest.files
    return {"ok": not problems, "out": str(out), "files": len(files), "audited": audited, "problems": problems}


__all__ = ["CheckError", "audit_items", "audit_transcript", "check"]
