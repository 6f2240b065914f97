"""A study export's tables: ``responses.csv`` (one row per measure) and ``participants.csv``.

Each column is a field of :class:`ResponseRow` or :class:`ParticipantRow`, in file order, with the
description the codebook prints. ``mentalist study export`` writes them; anything that reads an
export (an analysis script, a test, an import) reads them through :func:`read_rows`.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable
from pathlib import Path
from typing import TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from core.formats import FormatError, describe

RESPONSES = "responses.csv"
PARTICIPANTS = "participants.csv"
CODEBOOK = "codebook.json"
EVENTS = "events.jsonl"


# One description for the column in both tables (a response's language is its participant's).
LANGUAGE = (
    "the language of the participant's list: the items' words, the pages and the measures they were shown "
    "(the codebook's languages: each one's files)"
)


class _Row(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    @classmethod
    def columns(cls) -> dict[str, str]:
        """Each column's name and description, in file order (the codebook's ``columns``)."""
        return {name: f.description or "" for name, f in cls.model_fields.items()}


class ResponseRow(_Row):
    """One stored measure of one item."""

    participant: str = Field(description="the participant's id (random, assigned by the server)")
    list_id: str = Field(description="the counterbalanced list of lists.csv the participant was assigned")
    position: int = Field(description="the item's position in that list (lists.csv); items were shown in this order")
    task: str = Field(description="the task (scenario) the video shows")
    condition: str = Field(description="bare (video only) or the frame of the explanation shown with it")
    view: str = Field(description="the video's view (plan, front)")
    item: str = Field(description="the item: <task>/<condition>, its folder in the stimulus set")
    language: str = Field("en", description=LANGUAGE)
    measure: str = Field(description="which measure the row holds (see measures)")
    value: str = Field(description="the measure's value (see measures)")
    detail: str = Field(
        description="JSON: how the measure was shown (side, row order, reversal, raw mark) where that matters"
    )
    rt_ms: int | None = Field(
        description="ms from the measures appearing (after the video ended) to submitting them, by the page's clock"
    )
    shown_at: str = Field(description="UTC time the server first served the item")
    submitted_at: str = Field(description="UTC time the server stored the answer")


class ParticipantRow(_Row):
    """One participant."""

    participant: str = Field(description="the participant's id")
    list_id: str = Field(description="the list assigned (least-filled at arrival)")
    language: str = Field("en", description=LANGUAGE)
    status: str = Field(
        description="completed | active | dropped (no activity past the expiry) | declined (no consent)"
    )
    stage: str = Field(description="where on the path the participant is or stopped")
    items_answered: int = Field(description="items stored")
    started: str = Field(description="UTC time of arrival")
    finished: str = Field(description="UTC time of completion or of declining")
    last_seen: str = Field(description="UTC time of the last request")
    attention: str = Field(description="attention checks right / shown")
    attention_passed: str = Field(description="true when every attention check shown was answered as instructed")
    seed: int = Field(
        description="the participant's seed (IST side, Godspeed row order and reversal, attention check placement)"
    )
    prolific_pid: str = Field(description="PROLIFIC_PID (hashed unless exported with --raw-ids)")
    study_id: str = Field(description="STUDY_ID (hashed unless --raw-ids)")
    session_id: str = Field(description="SESSION_ID (hashed unless --raw-ids)")
    comments: str = Field(description="the debrief's free comments, verbatim")


Row = TypeVar("Row", bound=_Row)


def write_rows(path: Path, model: type[Row], rows: Iterable[Row]) -> int:
    """Write ``rows`` as the CSV file of ``model`` (its header, then one line each); returns how many."""
    n = 0
    names = list(model.model_fields)
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(names)
        for row in rows:
            w.writerow(["" if (v := getattr(row, k)) is None else v for k in names])
            n += 1
    return n


def read_rows(path: Path | str, model: type[Row]) -> list[Row]:
    """The rows of an export's CSV file of ``model``; FormatError (file, line, field) otherwise."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise FormatError(f"{path}: cannot read it ({exc})") from None
    reader = csv.DictReader(io.StringIO(text))
    if list(reader.fieldnames or ()) != list(model.model_fields):
        raise FormatError(f"{path}: columns {reader.fieldnames}, expected {', '.join(model.model_fields)}")
    out = []
    for n, raw in enumerate(reader, start=2):
        data = {k: (None if v == "" and k == "rt_ms" else v) for k, v in raw.items()}
        try:
            out.append(model.model_validate(data))
        except ValidationError as exc:
            raise describe(f"{path} line {n}", exc, "export the study again") from None
    return out


__all__ = [
    "CODEBOOK",
    "EVENTS",
    "PARTICIPANTS",
    "RESPONSES",
    "ParticipantRow",
    "ResponseRow",
    "read_rows",
    "write_rows",
]
