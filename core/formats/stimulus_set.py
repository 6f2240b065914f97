"""A built stimulus set, as ``mentalist stimuli build`` writes it and everything else reads it.

A set is a folder::

    manifest.json                 SetManifest: the study, the tasks, the items, the lists, every file's sha256
    lists.csv                     ListRow per line: what each list shows at each position
    index.html                    the researcher's preview page
    <task>/plan_view.mp4, front_view.mp4, trajectory.png
    <task>/bare/item.json         ItemFile: the bare item (the videos alone)
    <task>/<frame>/item.json      ItemFile: the item in one frame, beside its
    <task>/<frame>/transcript.jsonl, subtitles.vtt, subtitles.srt   (and burned-in videos, if built)

An *item* is a task in one condition (``bare`` or a frame), named ``<task>/<condition>`` — its
folder. A set of several languages (a between-participants factor) has every item once per
language, ``<task>/<language>/<condition>``, beside the task's one set of videos. A row of
``lists.csv`` shows an item in one view; the manifest's item entry says which
file is that view's video and which are its subtitles.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterable, Sequence
from pathlib import Path, PurePosixPath
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from core.formats import FormatError, describe, parse_versioned

FORMAT = "mentalist-study/2"
MANIFEST = "manifest.json"
LISTS = "lists.csv"
ITEM_FILE = "item.json"
PREVIEW = "index.html"
BARE = "bare"  # the condition of an item shown without words
VIEW_FILES = {"plan": "plan_view.mp4", "front": "front_view.mp4"}
TRAJECTORY = "trajectory.png"
TRANSCRIPT = "transcript.jsonl"
SUBTITLES = {"vtt": "subtitles.vtt", "srt": "subtitles.srt"}
LIST_COLUMNS = ("list_id", "position", "task", "condition", "view", "item", "language")
OLD_LIST_COLUMNS = LIST_COLUMNS[:-1]  # a set built before lists named their language: the manifest's language
REBUILD = "rebuild it: mentalist stimuli build STUDY.toml --out DIR"


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def item_name(task: str, condition: str, language: str | None = None) -> str:
    """An item's name and folder: ``<task>/<condition>``, or in a set of several languages
    ``<task>/<language>/<condition>`` (``language`` given only there)."""
    return f"{task}/{language}/{condition}" if language else f"{task}/{condition}"


def safe_rel(rel: str) -> str:
    """``rel`` when it is a relative POSIX path inside the set; ValueError otherwise."""
    p = PurePosixPath(rel)
    if not rel or p.is_absolute() or ".." in p.parts or "\\" in rel:
        raise ValueError(f"{rel!r} is not a relative path inside the set")
    return str(p)


class Completion(_Model):
    """Where a participant goes at the end: ``{code}`` in a URL is replaced by their code."""

    url: str | None = None  # e.g. Prolific's https://app.prolific.com/submissions/complete?cc={code}
    code: str | None = None  # one code for everybody; otherwise a random code per participant
    screened_out_url: str | None = None  # for those who decline consent
    screened_out_code: str | None = None


class ISTSentences(_Model):
    """A task's two InStance-Test sentences (the instruments' generic pair when a task has none)."""

    mentalistic: str
    mechanistic: str


class StudyInfo(_Model):
    """The study file the set was built from, as built."""

    name: str
    file: str
    sha256: str
    seed: int
    design: str
    frames: list[str]
    views: list[str]
    fps: int
    size: list[int]
    llm: str
    burn_in: bool = False
    completion: Completion = Completion()
    # The study file's own words about the data, for the export's metadata (Psych-DS).
    description: str | None = None
    authors: list[str] = []
    license: str | None = None
    # The participant's language (an IETF code: en, it): the pages, the instruments and the robot's words.
    # In a set of several languages, the first of them.
    language: str = "en"
    # The language files the set's words came from (their path in the source tree -> sha256), of every language.
    language_files: dict[str, str] = {}
    # Every language of the set, a between-participants factor (lists per language); [language] for one.
    languages: list[str] = []


class LanguageInfo(_Model):
    """Which backend narrated and decided, and its model file's sha256 (empty for rules or a server)."""

    spec: str
    backend: str
    model: str
    model_sha256: str


class NarrationInfo(_Model):
    """A task's narration in one frame: its robot lines by source, and the problems met."""

    robot_lines: int
    sources: dict[str, int]
    problems: list[str]


class TaskEntry(_Model):
    """One task: a scripted session simulated once and narrated in every frame."""

    id: str
    world: str
    seed: int
    source: str
    duration: float  # of its videos, in seconds
    sim_time: float
    timeouts: list[Any]
    user_lines: int
    robot_lines: int
    narration: dict[str, NarrationInfo]
    ist: ISTSentences | None = None
    # A set of several languages: the task's IST pair in each (``ist`` is the first language's).
    ist_by_language: dict[str, ISTSentences] | None = None


class ItemView(_Model):
    """One view of an item: its video, and the subtitles of an explained item (paths in the set)."""

    video: str
    subtitles_vtt: str | None = None
    subtitles_srt: str | None = None
    video_burned_in: str | None = None  # the same video with the subtitles drawn in (burn_in)

    def relative_to(self, folder: str) -> ItemView:
        """The same paths relative to ``folder`` (an item's own folder, for its item.json)."""
        return ItemView(**{k: _relative(v, folder) for k, v in self.model_dump().items()})


class ItemEntry(_Model):
    """A task in one condition, in every view."""

    item: str
    task: str
    condition: str
    views: dict[str, ItemView]
    duration: float
    transcript: str | None = None
    language: str = "en"  # the language of its words and of the pages it is shown on (an IETF code)
    language_files: dict[str, str] = {}  # the language's data files (path in the source tree -> sha256)

    @property
    def explained(self) -> bool:
        return self.condition != BARE


class ItemFile(ItemEntry):
    """An item's own ``item.json``: its manifest entry with paths relative to the item's folder."""

    @classmethod
    def of(cls, entry: ItemEntry) -> ItemFile:
        folder = entry.item
        views = {v: e.relative_to(folder) for v, e in entry.views.items()}
        transcript = _relative(entry.transcript, folder)
        return cls(**{**entry.model_dump(), "views": views, "transcript": transcript})


class ListsInfo(_Model):
    """The lists: how many, which belong to which group (a frame, or ``within``; ``<language>/<frame>``
    in a set of several languages), each group's cells, and which lists are in which language."""

    file: str = LISTS
    count: int
    groups: dict[str, list[int]]
    cells: dict[str, list[list[str]]]
    languages: dict[str, list[int]] = {}


class FrameMatch(_Model):
    """One frame's robot lines of an item (or of the set): their number and means per line."""

    lines: int
    words: float  # whitespace-separated, as a reader counts them
    chars: float
    numbers: float
    facts: float  # facts of the line's situation said (prompts/situations.toml)
    reading_s: float  # at the match table's reading_wpm
    shown_s: float | None = None  # how long its subtitle is on screen (None: no subtitles)
    shown_shorter_than_reading: int = 0  # lines on screen for less than their reading time


class ItemMatch(_Model):
    """An item's frames side by side: their lines, the length ratio, the lines that name the target alike."""

    frames: dict[str, FrameMatch]
    ratio: float  # longest frame's mean words per robot line / shortest
    aligned: int  # robot lines aligned across the frames (the same moments)
    target_agreement: float  # share of the aligned lines whose frames all name the target, or none does


class SetMatch(ItemMatch):
    """The whole set's frames side by side."""

    lines_named_alike: int


class MatchTable(_Model):
    """Whether the frames of every item say the same facts at about the same length, shown as long
    (core/stimuli/matching.py); ``problems`` name the item and the line where they do not."""

    mode: str  # the study's matching: "strict" fails the build on a problem, "report" only reports it
    reading_wpm: float
    items: dict[str, ItemMatch]
    overall: SetMatch
    problems: list[str] = []


class SetManifest(_Model):
    """``manifest.json``: what the set is made of and the sha256 of every other file in it."""

    format: str = FORMAT
    study: StudyInfo
    renderer: str | None = None  # the front views' renderer ("moderngl", "pybullet-egl", "tiny"); None without
    renderer_version: str | None = None  # what drew them, with the versions that decide their pixels
    renderer_notice: str | None = None  # why the renderer is not the one asked for (EGL missing here)
    language: LanguageInfo
    versions: dict[str, str]
    tasks: list[TaskEntry]
    items: list[ItemEntry]
    lists: ListsInfo
    matching: MatchTable | None = None  # the frames' match (a set built before it was measured has none)
    files: dict[str, str] = Field(default_factory=dict)

    @field_validator("files")
    @classmethod
    def _inside(cls, files: dict[str, str]) -> dict[str, str]:
        for rel in files:
            safe_rel(rel)
        return files

    def item(self, name: str) -> ItemEntry:
        """The item called ``name``; KeyError if the set has none."""
        for entry in self.items:
            if entry.item == name:
                return entry
        raise KeyError(name)

    def task(self, task_id: str) -> TaskEntry:
        for entry in self.tasks:
            if entry.id == task_id:
                return entry
        raise KeyError(task_id)

    def to_bytes(self) -> bytes:
        return dumps(self)


def dumps(model: BaseModel, indent: int = 2) -> bytes:
    """A model's JSON as the set holds it: absent rather than null, stable bytes for the same data."""
    data = model.model_dump(mode="json", exclude_none=True)
    return (json.dumps(data, ensure_ascii=False, indent=indent) + "\n").encode()


def read_manifest(root: Path | str) -> tuple[SetManifest, bytes]:
    """The manifest of the set in ``root`` and its bytes; FormatError (file, field, fix) otherwise.

    A set of another format version gets one line naming the command that rebuilds it.
    """
    path = Path(root) / MANIFEST
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise FormatError(f"{root}: no {MANIFEST}: not a stimulus set (make one: mentalist stimuli build)") from None
    except OSError as exc:
        raise FormatError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    return parse_versioned(raw, path, SetManifest, FORMAT, "a set", REBUILD), raw


class ListRow(_Model):
    """One line of ``lists.csv``: what list ``list_id`` shows at ``position`` (1-based)."""

    list_id: int
    position: int
    task: str
    condition: str  # bare or a frame
    view: str
    item: str  # the item's name: <task>/<condition> (<task>/<language>/<condition> in a set of several languages)
    language: str = "en"  # the language the list is shown in: its items' words, pages and measures
    group: str = Field(default="", exclude=True)  # the list's group (not a column: the manifest's lists.groups)

    @property
    def explained(self) -> bool:
        return self.condition != BARE


def lists_csv(rows: Iterable[ListRow]) -> str:
    """``lists.csv``: a header of LIST_COLUMNS, then one line per row."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(LIST_COLUMNS)
    for r in rows:
        w.writerow([getattr(r, c) for c in LIST_COLUMNS])
    return buf.getvalue()


def read_lists(path: Path | str, groups: dict[str, Sequence[int]] | None = None, language: str = "en") -> list[ListRow]:
    """The rows of ``lists.csv`` at ``path`` (with their group from ``groups``); FormatError otherwise.
    ``language``: the rows' language where the file has no ``language`` column (a set built before)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FormatError(f"{path}: missing; the set needs its counterbalanced lists; {REBUILD}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise FormatError(f"{path}: cannot read it ({exc}); {REBUILD}") from None
    reader = csv.DictReader(io.StringIO(text))
    if tuple(reader.fieldnames or ()) not in (LIST_COLUMNS, OLD_LIST_COLUMNS):
        raise FormatError(f"{path}: columns {reader.fieldnames}, expected {', '.join(LIST_COLUMNS)}; {REBUILD}")
    group_of = {i: g for g, ids in (groups or {}).items() for i in ids}
    rows = []
    for n, raw in enumerate(reader, start=2):
        try:
            row = ListRow.model_validate({"language": language, **raw})
        except ValidationError as exc:
            raise describe(f"{path} line {n}", exc, REBUILD) from None
        rows.append(row.model_copy(update={"group": group_of.get(row.list_id, "")}))
    if not rows:
        raise FormatError(f"{path}: no rows; the set needs at least one list; {REBUILD}")
    return rows


def _relative(path: str | None, folder: str) -> str | None:
    """``path`` (relative to the set) relative to ``folder`` (also relative to the set)."""
    if path is None:
        return None
    base = PurePosixPath(folder)
    target = PurePosixPath(path)
    ups = 0
    while base.parts and base not in (target, *target.parents):
        base, ups = base.parent, ups + 1
    rest = target.relative_to(base) if base.parts else target
    return "/".join([".."] * ups + list(rest.parts))


__all__ = [
    "BARE",
    "FORMAT",
    "ITEM_FILE",
    "LISTS",
    "LIST_COLUMNS",
    "MANIFEST",
    "PREVIEW",
    "REBUILD",
    "SUBTITLES",
    "TRAJECTORY",
    "TRANSCRIPT",
    "VIEW_FILES",
    "Completion",
    "FrameMatch",
    "ISTSentences",
    "ItemEntry",
    "ItemFile",
    "ItemMatch",
    "ItemView",
    "LanguageInfo",
    "ListRow",
    "ListsInfo",
    "MatchTable",
    "NarrationInfo",
    "SetManifest",
    "SetMatch",
    "StudyInfo",
    "TaskEntry",
    "item_name",
    "lists_csv",
    "read_lists",
    "read_manifest",
    "safe_rel",
]
