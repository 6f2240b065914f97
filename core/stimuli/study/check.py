"""The audit of a built set, and ``mentalist stimuli check DIR``: hashes and audits re-verified.

Every robot line of every framed item goes through the manipulation check of ``mentalist
audit`` (:func:`core.stimuli.audit.audit_lines`): in its frame, and every number it says held
by the state it recorded. A failure names the item, the line of its transcript and the text.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from core.stimuli.audit import audit_lines
from core.stimuli.renarrate import sha256_file
from core.stimuli.study.lists import COLUMNS

MANIFEST = "manifest.json"


class CheckError(Exception):
    """The folder is not a built stimulus set (no readable manifest); exit status 2."""


def audit_transcript(path: Path, item: str, frame: str | None = None) -> list[str]:
    """One line per failing robot line of the transcript at ``path`` (JSON lines), naming ``item``.

    ``frame``, when given, is the item's frame: a line narrated in another one fails too.
    """
    failures = []
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        return [f"{item}: cannot read {path.name}: {exc}"]
    robot = 0
    for n, raw in enumerate(text.splitlines(), 1):
        try:
            line = json.loads(raw)
        except ValueError:
            failures.append(f"{item}: {path.name} line {n}: not JSON")
            continue
        if not isinstance(line, dict) or line.get("role") != "robot":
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
        for frame in study.frames:
            failures += audit_transcript(out / task.id / frame / "transcript.jsonl", f"{task.id}/{frame}", frame)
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
        manifest = json.loads((out / MANIFEST).read_text(encoding="utf-8"))
        files = manifest["files"]
        items = manifest["items"]
    except FileNotFoundError:
        raise CheckError(f"{out}: no {MANIFEST}: not a stimulus set (make one: mentalist stimuli build)") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CheckError(f"{out / MANIFEST}: unreadable manifest ({exc}); rebuild the set") from None
    problems = []
    for rel, sha in sorted(files.items()):
        path = out / rel
        if not path.is_file():
            problems.append(f"{rel}: missing")
        elif sha256_file(path) != sha:
            problems.append(f"{rel}: sha256 differs from the manifest (changed since the build)")
    audited = 0
    for item in items:
        if item.get("condition") == "bare":
            continue
        audited += 1
        problems += audit_transcript(out / item["transcript"], item["item"], item["condition"])
    known = {item["item"] for item in items}
    try:
        with open(out / "lists.csv", newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            if tuple(reader.fieldnames or ()) != COLUMNS:
                problems.append(f"lists.csv: columns {reader.fieldnames}, expected {list(COLUMNS)}")
            for n, row in enumerate(reader, 2):
                if row.get("item") not in known:
                    problems.append(f"lists.csv line {n}: item {row.get('item')!r} is not in the manifest")
    except OSError as exc:
        problems.append(f"lists.csv: cannot read ({exc})")
    return {"ok": not problems, "out": str(out), "files": len(files), "audited": audited, "problems": problems}


__all__ = ["CheckError", "audit_items", "audit_transcript", "check"]
