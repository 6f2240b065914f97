"""A built stimulus set as the study serves it: the lists, and each row's files, checked.

The set's files and their shapes are :mod:`core.formats.stimulus_set` (``mentalist stimuli build``
writes them); this module resolves each row of ``lists.csv`` — an item in one view — to the files
a participant is served: the view's video and, for an explained item, its subtitles.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from core.errors import MentalistError
from core.formats import FormatError
from core.formats.stimulus_set import (
    BARE,
    LISTS,
    ISTSentences,
    SetManifest,
    read_lists,
    read_manifest,
)
from core.paths import sha256_file
from core.study.freeze import Frozen, read_frozen, verify_set


class StimulusSetError(MentalistError):
    """The set is missing a file or a field: the message names the file, the field and the fix."""


@dataclass(frozen=True)
class Item:
    """One row of lists.csv, resolved: what a participant on ``list_id`` sees at ``position``."""

    list_id: str
    position: int
    task: str
    condition: str
    view: str
    item: str  # the item's name, <task>/<condition>
    video: str  # the view's video, relative to the set
    subtitles: str | None  # its WebVTT subtitles (explained items only)
    transcript: str | None
    language: str = "en"  # the list's language: its items' words, its pages and its measures

    @property
    def explained(self) -> bool:
        return self.condition != BARE

    def to_dict(self) -> dict[str, Any]:
        """What a participant's order stores of the row (the files are looked up in the set)."""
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
    manifest: SetManifest
    set_sha256: str  # sha256 of manifest.json: names the whole set
    lists: dict[str, list[Item]]
    freeze: Frozen | None = None  # its freeze.json (mentalist study freeze), checked against the files

    @property
    def name(self) -> str:
        return self.manifest.study.name

    @property
    def study_sha256(self) -> str:
        return self.manifest.study.sha256

    @property
    def files(self) -> dict[str, str]:
        return self.manifest.files

    @property
    def list_ids(self) -> list[str]:
        return list(self.lists)

    @property
    def languages(self) -> list[str]:
        """The set's languages, in the study file's order (one for a set of one language)."""
        return list(self.manifest.study.languages or [self.manifest.study.language])

    def list_language(self, list_id: str) -> str:
        """The language of list ``list_id`` (the set's first for a list it does not have)."""
        items = self.lists.get(list_id)
        return items[0].language if items else self.languages[0]

    def lists_in(self, language: str) -> list[str]:
        """The lists of ``language``, in lists.csv order."""
        return [lid for lid, items in self.lists.items() if items and items[0].language == language]

    def ist_sentences(self, task: str, language: str | None = None) -> ISTSentences | None:
        """The study file's InStance-Test sentences for ``task`` (in ``language`` in a set of several), if given."""
        try:
            entry = self.manifest.task(task)
        except KeyError:
            return None
        if language is not None and entry.ist_by_language:
            return entry.ist_by_language.get(language)
        return entry.ist

    def row(self, list_id: str, position: int) -> Item:
        """The row of ``list_id`` at ``position`` (1-based, as in lists.csv)."""
        for it in self.lists[list_id]:
            if it.position == position:
                return it
        raise KeyError((list_id, position))

    def path(self, rel: str) -> Path:
        """The file of a relative path the set lists (never outside the set)."""
        if rel not in self.files:
            raise KeyError(rel)
        return self.root / rel


def load_stimulus_set(root: Path | str, verify: bool = True, check_freeze: bool = True) -> StimulusSet:
    """Load and check the set in ``root``; raises :class:`StimulusSetError` with a one-line reason.

    ``verify`` also checks every served file against its sha256 in the manifest. A frozen set
    (``freeze.json``; ``check_freeze``) is checked against its freeze first, every file it froze: a
    change raises :class:`core.study.freeze.FrozenChanged` naming the file.
    """
    root = Path(root)
    if not root.is_dir():
        raise StimulusSetError(f"{root}: not a folder; give the folder a stimulus set was built into")
    frozen = read_frozen(root) if check_freeze else None
    if frozen is not None:
        verify_set(root, frozen)
        verify = False  # every file was just checked against the freeze, whose hashes are the manifest's
    try:
        manifest, raw = read_manifest(root)
        rows = read_lists(root / LISTS, manifest.lists.groups, manifest.study.language)
    except FormatError as exc:
        raise StimulusSetError(str(exc)) from None
    lists: dict[str, list[Item]] = {}
    where = root / LISTS
    for n, row in enumerate(rows, start=2):
        try:
            entry = manifest.item(row.item)
        except KeyError:
            raise StimulusSetError(
                f"{where} line {n}: item {row.item!r} is not in manifest.json; rebuild the set"
            ) from None
        view = entry.views.get(row.view)
        if view is None or entry.task != row.task or entry.condition != row.condition or entry.language != row.language:
            raise StimulusSetError(
                f"{where} line {n}: {row.item} has no {row.view!r} view of task {row.task!r} in condition "
                f"{row.condition!r} and language {row.language!r}; rebuild the set"
            )
        subtitles = view.subtitles_vtt if entry.explained else None
        if entry.explained and subtitles is None:
            raise StimulusSetError(f"{where} line {n}: {row.item} is explained but has no subtitles; rebuild the set")
        lists.setdefault(str(row.list_id), []).append(
            Item(
                list_id=str(row.list_id),
                position=row.position,
                task=row.task,
                condition=row.condition,
                view=row.view,
                item=row.item,
                video=view.video,
                subtitles=subtitles,
                transcript=entry.transcript,
                language=row.language,
            )
        )
    needed = sorted({rel for items in lists.values() for it in items for rel in (it.video, it.subtitles) if rel})
    for rel in needed:
        if rel not in manifest.files:
            raise StimulusSetError(f"{where}: {rel} is not in manifest.json's files; rebuild the set")
        if not (root / rel).is_file():
            raise StimulusSetError(f"{root / rel}: missing (lists.csv names it); rebuild or copy the whole set")
        if verify and sha256_file(root / rel) != manifest.files[rel]:
            raise StimulusSetError(f"{root / rel}: does not match its sha256 in manifest.json; rebuild the set")
    for list_id, items in lists.items():
        items.sort(key=lambda it: it.position)
        if len({it.position for it in items}) != len(items):
            raise StimulusSetError(f"{where}: list {list_id} has two rows at the same position; rebuild the set")
        if len({it.language for it in items}) != 1:
            raise StimulusSetError(f"{where}: list {list_id} has rows in several languages; rebuild the set")
    return StimulusSet(
        root=root, manifest=manifest, set_sha256=hashlib.sha256(raw).hexdigest(), lists=lists, freeze=frozen
    )


__all__ = ["Item", "StimulusSet", "StimulusSetError", "load_stimulus_set"]
