"""Reading a built stimulus set: the one place that knows the set's layout.

A set is a folder::

    manifest.json   {"format", "study": {"name", "sha256"}, "files": {relpath: sha256}, ...}
    lists.csv       list_id, position, task, condition, view, item
    study.toml      a copy of the study file ([[task]] ist_mentalistic / ist_mechanistic, optional)
    <task>/plan_view.mp4, front_view.mp4, <task>/<frame>/{transcript.jsonl, subtitles.vtt, subtitles.srt}

``item`` is the relative path of the item's video; an explained item (condition = a frame
name) has its subtitles and transcript in ``<dir of item>/<condition>/``.
"""

from __future__ import annotations

import csv
import hashlib
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

LIST_COLUMNS = ("list_id", "position", "task", "condition", "view", "item")
BARE = "bare"


class StimulusSetError(Exception):
    """The set is missing a file or a field: the message names the file, the field and the fix."""


@dataclass(frozen=True)
class Item:
    """One row of lists.csv: what a participant on ``list_id`` sees at ``position``."""

    list_id: str
    position: int
    task: str
    condition: str
    view: str
    item: str  # relative path of the video
    subtitles: str | None  # relative path of the WebVTT subtitles (explained items only)
    transcript: str | None

    @property
    def explained(self) -> bool:
        return self.condition != BARE

    def to_dict(self) -> dict[str, Any]:
        return {
            "list_id": self.list_id,
            "position": self.position,
            "task": self.task,
            "condition": self.condition,
            "view": self.view,
            "item": self.item,
        }


@dataclass(frozen=True)
class StimulusSet:
    """A built set, checked: every file the lists name exists and matches the manifest's sha256."""

    root: Path
    name: str
    study_sha256: str
    set_sha256: str  # sha256 of manifest.json: names the whole set
    lists: dict[str, list[Item]]
    files: dict[str, str]
    study: dict[str, Any] = field(default_factory=dict)

    @property
    def list_ids(self) -> list[str]:
        return list(self.lists)

    def ist_sentences(self, task: str) -> tuple[str, str] | None:
        """The study file's (mentalistic, mechanistic) sentences for ``task``, if it has them."""
        for entry in self.study.get("task", []) or []:
            if not isinstance(entry, dict):
                continue
            keys = {str(entry.get(k)) for k in ("name", "id", "folder", "task") if entry.get(k) is not None}
            if task in keys and entry.get("ist_mentalistic") and entry.get("ist_mechanistic"):
                return str(entry["ist_mentalistic"]), str(entry["ist_mechanistic"])
        return None

    def setting(self, key: str, default: Any = None) -> Any:
        """A study-level setting ([study] table or top level of study.toml), e.g. completion_url."""
        table = self.study.get("study")
        if isinstance(table, dict) and key in table:
            return table[key]
        return self.study.get(key, default)

    def path(self, rel: str) -> Path:
        """The file of a relative path the set lists (never outside the set)."""
        if rel not in self.files:
            raise KeyError(rel)
        return self.root / rel


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _safe_rel(rel: str, where: str) -> str:
    p = PurePosixPath(rel)
    if not rel or p.is_absolute() or ".." in p.parts or "\\" in rel:
        raise StimulusSetError(f"{where}: {rel!r} is not a relative path inside the set; rebuild the set")
    return str(p)


def load_stimulus_set(root: Path | str, verify: bool = True) -> StimulusSet:
    """Load and check the set in ``root``; raises :class:`StimulusSetError` with a one-line reason."""
    root = Path(root)
    if not root.is_dir():
        raise StimulusSetError(f"{root}: not a folder; give the folder a stimulus set was built into")
    manifest_path = root / "manifest.json"
    try:
        raw = manifest_path.read_bytes()
        manifest = json.loads(raw)
    except FileNotFoundError:
        raise StimulusSetError(f"{manifest_path}: missing; build the set first (it writes manifest.json)") from None
    except (OSError, ValueError) as exc:
        raise StimulusSetError(f"{manifest_path}: not valid JSON ({exc}); rebuild the set") from None
    files = manifest.get("files") if isinstance(manifest, dict) else None
    if not isinstance(files, dict):
        raise StimulusSetError(f"{manifest_path}: field 'files' (relpath -> sha256) is missing; rebuild the set")
    files = {_safe_rel(str(k), f"{manifest_path} files"): str(v) for k, v in files.items()}
    study_meta = manifest.get("study") if isinstance(manifest.get("study"), dict) else {}
    study: dict[str, Any] = {}
    study_path = root / "study.toml"
    if study_path.is_file():
        try:
            study = tomllib.loads(study_path.read_text(encoding="utf-8"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise StimulusSetError(f"{study_path}: not valid TOML ({exc}); fix or rebuild the set") from None
    name = str(study_meta.get("name") or study.get("name") or root.name)
    lists = _read_lists(root / "lists.csv")
    needed: set[str] = set()
    for items in lists.values():
        for it in items:
            needed.update(x for x in (it.item, it.subtitles, it.transcript) if x)
    for rel in sorted(needed):
        if rel not in files:
            raise StimulusSetError(f"{root / 'lists.csv'}: {rel} is not in manifest.json's files; rebuild the set")
        if not (root / rel).is_file():
            raise StimulusSetError(f"{root / rel}: missing (lists.csv names it); rebuild or copy the whole set")
        if verify and sha256_file(root / rel) != files[rel]:
            raise StimulusSetError(f"{root / rel}: does not match its sha256 in manifest.json; rebuild the set")
    return StimulusSet(
        root=root,
        name=name,
        study_sha256=str(study_meta.get("sha256", "")),
        set_sha256=hashlib.sha256(raw).hexdigest(),
        lists=lists,
        files=files,
        study=study,
    )


def _read_lists(path: Path) -> dict[str, list[Item]]:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise StimulusSetError(f"{path}: missing; the set needs its counterbalanced lists") from None
    reader = csv.DictReader(text.splitlines())
    missing = [c for c in LIST_COLUMNS if c not in (reader.fieldnames or [])]
    if missing:
        raise StimulusSetError(f"{path}: column(s) {', '.join(missing)} missing; expected {', '.join(LIST_COLUMNS)}")
    lists: dict[str, list[Item]] = {}
    for n, row in enumerate(reader, start=2):
        where = f"{path} line {n}"
        try:
            position = int(row["position"])
        except (TypeError, ValueError):
            raise StimulusSetError(f"{where}: position {row['position']!r} is not a whole number") from None
        condition = (row["condition"] or "").strip()
        if not condition or not row["list_id"] or not row["task"]:
            raise StimulusSetError(f"{where}: list_id, task and condition must not be empty")
        item = _safe_rel((row["item"] or "").strip(), where)
        folder = PurePosixPath(item).parent
        explained = condition != BARE
        lists.setdefault(row["list_id"], []).append(
            Item(
                list_id=row["list_id"],
                position=position,
                task=row["task"],
                condition=condition,
                view=row["view"],
                item=item,
                subtitles=str(folder / condition / "subtitles.vtt") if explained else None,
                transcript=str(folder / condition / "transcript.jsonl") if explained else None,
            )
        )
    if not lists:
        raise StimulusSetError(f"{path}: no rows; the set needs at least one list")
    for list_id, items in lists.items():
        items.sort(key=lambda it: it.position)
        if len({it.position for it in items}) != len(items):
            raise StimulusSetError(f"{path}: list {list_id} has two rows at the same position; rebuild the set")
    return lists
