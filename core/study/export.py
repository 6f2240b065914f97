"""Export a study's database as tidy files: responses.csv (long), participants.csv, codebook.json, events.jsonl.

``format="psych-ds"`` lays the same tables out as a Psych-DS dataset instead (:mod:`core.study.psych_ds`).

External ids (PROLIFIC_PID, STUDY_ID, SESSION_ID) are hashed with the set's sha256 as salt unless
``raw_ids``: the files can then be shared without the ids that name a person on Prolific.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from sqlalchemy import select

from core.errors import MentalistError
from core.formats.responses import (
    CODEBOOK,
    EVENTS,
    PARTICIPANTS,
    RESPONSES,
    ParticipantRow,
    ResponseRow,
    write_rows,
)
from core.study import psych_ds
from core.study.db import Database, Event, Participant, Response, utcnow
from core.study.progress import status_of

FORMATS = ("mentalist", "psych-ds")
RESPONSE_COLUMNS = ResponseRow.columns()
PARTICIPANT_COLUMNS = ParticipantRow.columns()


class ExportError(MentalistError):
    """Nothing to export (no study in the database) or the output cannot be written."""


def _iso(t: Any) -> str:
    return t.isoformat() if t is not None else ""


def _measures(instruments: dict[str, Any]) -> dict[str, str]:
    ist = instruments.get("ist", {})
    out = {
        "video": "ended (played to the end) or failed (could not be loaded; detail has the error); no measures then",
        "ist": f"InStance-Test-style score {ist.get('min', 0)}..{ist.get('max', 100)}: min = mechanistic, "
        "max = mentalistic sentence, whatever side it was shown on",
        "ist_handle": "where the handle was left, counted from the left end",
        "ist_side": "mentalistic_left or mentalistic_right: where the mentalistic sentence was (detail: both texts)",
        "ist_start": "where the handle started",
        "ist_first_move_ms": "ms from the measures appearing to the first move of the handle",
        "why": "free text, verbatim: " + instruments.get("why", {}).get("prompt", ""),
    }
    points = instruments.get("godspeed", {}).get("points", 5)
    for g in instruments.get("godspeed", {}).get("items", []):
        out[f"godspeed.{g['id']}"] = (
            f"Godspeed {g['scale']}: 1 = {g['left']} .. {points} = {g['right']} (reversed rows already turned back)"
        )
    for c in instruments.get("attention", []):
        out[f"attention.{c['id']}"] = (
            f"instructed-response check ({c['prompt']!r}): the mark given; {c['expected']} asked"
        )
    return out


def _response_rows(
    s: Any, people: dict[str, Participant], answered: dict[str, set[int]], language_of: Callable[[str, str], str]
) -> Iterator[ResponseRow]:
    """Every stored measure as a row, in participant and position order; notes who answered what.
    ``language_of(list_id, item)``: the language the row was shown in."""
    for r in s.scalars(select(Response).order_by(Response.participant_id, Response.position, Response.id)):
        answered.setdefault(r.participant_id, set()).add(r.position)
        yield ResponseRow(
            participant=r.participant_id,
            list_id=r.list_id,
            position=people[r.participant_id].order[r.position]["position"],
            task=r.task,
            condition=r.condition,
            view=r.view,
            item=r.item,
            language=language_of(r.list_id, r.item),
            measure=r.measure,
            value=r.value,
            detail=r.detail or "",
            rt_ms=r.rt_ms,
            shown_at=_iso(r.shown_at),
            submitted_at=_iso(r.submitted_at),
        )


def _participant_rows(
    people: dict[str, Participant],
    answered: dict[str, set[int]],
    now: Any,
    ext: Callable[[str | None], str],
    language_of: Callable[[str, str], str],
) -> Iterator[ParticipantRow]:
    for p in people.values():
        yield ParticipantRow(
            participant=p.id,
            list_id=p.list_id,
            language=language_of(p.list_id, ""),
            status=status_of(p, now),
            stage=p.stage,
            items_answered=len(answered.get(p.id, ())),
            started=_iso(p.started_at),
            finished=_iso(p.finished_at),
            last_seen=_iso(p.last_seen_at),
            attention="" if p.attention_total is None else f"{p.attention_correct}/{p.attention_total}",
            attention_passed="" if p.attention_passed is None else str(p.attention_passed).lower(),
            seed=p.seed,
            prolific_pid=ext(p.prolific_pid),
            study_id=ext(p.study_id),
            session_id=ext(p.session_id),
            comments=p.comments or "",
        )


def _language_of(meta: dict[str, str]) -> Callable[[str, str], str]:
    """(list id, item) -> the language it was shown in: the participant's list's; for a list the set does not
    have (a lab session's), its item's, else the set's first language (English for a database of an older set)."""
    lists = json.loads(meta.get("list_languages", "{}"))
    items = json.loads(meta.get("item_languages", "{}"))
    first = next(iter(json.loads(meta.get("languages", "{}"))), "en")

    def language_of(list_id: str, item: str) -> str:
        return lists.get(list_id) or items.get(item) or first

    return language_of


def _write_events(s: Any, path: Path) -> None:
    with path.open("w", encoding="utf-8") as f:
        for e in s.scalars(select(Event).order_by(Event.id)):
            record = {"id": e.id, "at": _iso(e.at), "participant": e.participant_id or "", "kind": e.kind}
            f.write(json.dumps(record | {"payload": json.loads(e.payload)}, ensure_ascii=False) + "\n")


def _paths(out: Path, layout: psych_ds.Layout | None) -> dict[str, Path]:
    """Where each file goes: the default layout's names in ``out``, or the Psych-DS layout's."""
    if layout is None:
        return {name: out / name for name in (RESPONSES, PARTICIPANTS, EVENTS, CODEBOOK)}
    return {
        RESPONSES: layout.responses,
        PARTICIPANTS: layout.participants,
        EVENTS: layout.events,
        CODEBOOK: layout.codebook,
    }


def _open_study_database(db_url: str) -> Database:
    """The database at ``db_url``, which must hold a served study (a SQLite file that is not there is an error)."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        url = make_url(db_url)
    except (ArgumentError, ValueError):  # not a URL: Database below says so
        url = None
    if url is not None and url.get_backend_name() == "sqlite" and url.database and not Path(url.database).is_file():
        raise ExportError(f"the database {db_url}: no such database file; give the URL the server was started with")
    return Database(db_url)


def export(db_url: str, out: Path, raw_ids: bool = False, format: str = "mentalist") -> dict[str, Any]:
    """Write the four files to ``out`` (in ``format``'s layout, one of FORMATS); returns counts and the
    hashes, and for psych-ds what the study file left out of the metadata (``missing``)."""
    if format not in FORMATS:
        raise ExportError(f"the export format {format!r}: choose one of {', '.join(FORMATS)}")
    db = _open_study_database(db_url)
    try:
        meta = db.meta()
        if "set_sha256" not in meta:
            raise ExportError(f"the database {db_url}: holds no study (it was never served); check the URL")
        salt = meta["set_sha256"]

        def ext(value: str | None) -> str:
            if value is None:
                return ""
            return value if raw_ids else hashlib.sha256(f"{salt}:{value}".encode()).hexdigest()[:16]

        layout = psych_ds.Layout.of(out, meta.get("study", ""), salt) if format == "psych-ds" else None
        paths = _paths(out, layout)
        try:
            for path in paths.values():
                path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ExportError(f"the export folder {out}: cannot create it ({exc.strerror})") from None
        now = utcnow()
        with db.session() as s:
            people = {p.id: p for p in s.scalars(select(Participant).order_by(Participant.started_at))}
            answered: dict[str, set[int]] = {}  # filled by the responses, read by the participants' rows
            language_of = _language_of(meta)
            n_rows = write_rows(paths[RESPONSES], ResponseRow, _response_rows(s, people, answered, language_of))
            write_rows(paths[PARTICIPANTS], ParticipantRow, _participant_rows(people, answered, now, ext, language_of))
            _write_events(s, paths[EVENTS])
        rel = {k: p.relative_to(out).as_posix() for k, p in paths.items()}
        codebook = _codebook(meta, raw_ids, now, rel, {RESPONSES: n_rows, PARTICIPANTS: len(people)})
        codebook["design"] = _design(db)
        paths[CODEBOOK].write_text(json.dumps(codebook, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
        result = {"responses": n_rows, "participants": len(people), "out": str(out), "set_sha256": salt}
        if layout is not None:
            result |= {"format": format, "missing": psych_ds.describe(layout, meta, codebook)}
        return result
    finally:
        db.close()


def _design(db: Database) -> dict[str, Any]:
    """Whether the data came from a frozen design (``study freeze``): the status and each freeze's digest."""
    from core.study.provenance import provenance

    p = provenance(db)
    keep = ("sha256", "frozen_at", "participants", "set", "instruments")
    freezes = [{k: f[k] for k in keep if k in f} | _analysis_file(f) for f in p["freezes"]]
    return {"status": p["status"], "freezes": freezes}


def _analysis_file(freeze: dict[str, Any]) -> dict[str, Any]:
    a = freeze.get("analysis")
    return {"analysis": {"file": a["file"], "sha256": a["sha256"]}} if a else {}


def _codebook(
    meta: dict[str, str], raw_ids: bool, now: Any, rel: dict[str, str], rows: dict[str, int]
) -> dict[str, Any]:
    """``codebook.json``: where the data come from, each file's columns, and what each measure means."""
    instruments = json.loads(meta.get("instruments", "{}"))
    return {
        "study": {"name": meta.get("study", ""), "sha256": meta.get("study_sha256", "")},
        "stimulus_set": {"manifest_sha256": meta["set_sha256"]},
        "instruments": {"source": instruments.get("source", ""), "sha256": instruments.get("sha256", "")},
        # each language of the data and the sha256 of the files its words came from (the set's manifest's)
        "languages": json.loads(meta.get("languages", "{}")),
        "external_ids": "raw" if raw_ids else "sha256(set sha256 + ':' + id), first 16 hex digits",
        "exported_at": _iso(now),
        "files": {
            rel[RESPONSES]: {"rows": rows[RESPONSES], "columns": RESPONSE_COLUMNS},
            rel[PARTICIPANTS]: {"rows": rows[PARTICIPANTS], "columns": PARTICIPANT_COLUMNS},
            rel[EVENTS]: "the append-only event log, one JSON object per line, in order",
        },
        "measures": _measures(instruments),
    }
