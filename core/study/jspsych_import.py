"""jsPsych data of a ``mentalist stimuli jspsych`` experiment into the study database, as the server stores it.

The experiment writes jsPsych's own records: one per trial, each carrying the participant's
``participant``, ``list_id``, ``seed`` and ``attention`` (jsPsych's ``addProperties``); the item
records (``mentalist = "item"``) carry the codebook's ``list_id, position, task, condition, view,
item``, the item's ``index`` in the list, the answer as the server's API takes it (``video``,
``ist``, ``godspeed``, ``why``; ``rt_ms`` is its ``measures_ms``), ``shown_at``, ``submitted_at``
and the layout shown. Each participant becomes a row of ``participants``, each item a row of
``presentations`` (the layout rebuilt from the seed by :meth:`Instruments.layout`, and checked
against the one the record says was shown) and the rows of :func:`core.study.measures.measure_rows`
— the server's own scoring, so the measure names and values are the server's. The database is
bound to the set as the server binds it; a participant already in the database is skipped.

Each list is read with the instruments of its language (:func:`core.study.jspsych.set_instruments`,
as the experiment was written): the record's ``instruments_sha256`` must be that file's.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import secrets
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sqlalchemy import select

from core.errors import MentalistError
from core.study import store
from core.study.db import Database, Participant
from core.study.flow import attention_summary, bind_study, token_hash
from core.study.instruments import Instruments
from core.study.jspsych import list_languages, set_instruments
from core.study.measures import InvalidAnswer, measure_rows
from core.study.stimulus_set import StimulusSet
from core.study.store import Person

CLIENT_EVENTS = ("video_error", "video_retry", "seek_blocked")


class JsPsychImportError(MentalistError):
    """A data file that is not this experiment's, or a record that does not fit the set: file, participant, why."""


def _time(text: str | None) -> dt.datetime | None:
    if not text:
        return None
    return dt.datetime.fromisoformat(text.replace("Z", "+00:00")).astimezone(dt.UTC).replace(tzinfo=None)


def read_records(path: Path) -> list[dict[str, Any]]:
    """A data file's records: a JSON array (jsPsych's ``localSave('json')``), or one array or record a line (JATOS)."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise JsPsychImportError(f"{path}: cannot read it ({exc})") from None
    try:
        data = json.loads(text)
        chunks = [data]
    except json.JSONDecodeError:
        try:
            chunks = [json.loads(line) for line in text.splitlines() if line.strip()]
        except json.JSONDecodeError as exc:
            raise JsPsychImportError(f"{path}: neither JSON nor JSON lines ({exc})") from None
    records: list[dict[str, Any]] = []
    for chunk in chunks:
        records.extend(chunk if isinstance(chunk, list) else [chunk])
    if not all(isinstance(r, dict) for r in records):
        raise JsPsychImportError(f"{path}: not jsPsych records (a list of objects)")
    return records


def _runs(path: Path, records: Iterable[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    runs: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        if not r.get("participant"):
            raise JsPsychImportError(
                f"{path}: a record without participant; not data of a mentalist jsPsych experiment"
            )
        runs.setdefault(str(r["participant"]), []).append(r)
    return runs


class Importer:
    """Imports runs of one set's experiment into one database (bound to the set as the server binds it)."""

    def __init__(self, sset: StimulusSet, ins: Instruments, db: Database) -> None:
        # each list's language, and the instruments of each language (default.it.toml beside default.toml)
        self.languages, self.by_language = list_languages(sset), set_instruments(sset, ins)
        first = self.by_language.get(sset.languages[0]) or next(iter(self.by_language.values()))
        self.sset, self.ins, self.db = sset, first, db
        self.instruments_sha256 = {
            lang: hashlib.sha256(i.source.read_bytes()).hexdigest() for lang, i in self.by_language.items()
        }
        bind_study(db, sset, first, self.languages)  # as core.study.flow.Study binds it

    def import_files(self, paths: Iterable[Path]) -> dict[str, Any]:
        """Import every participant of every file; returns what was imported and what was skipped."""
        imported: list[dict[str, Any]] = []
        skipped: list[dict[str, str]] = []
        for path in paths:
            for pid, records in _runs(path, read_records(path)).items():
                with self.db.read() as conn:
                    known = conn.execute(select(Participant.id).where(Participant.id == pid)).first()
                if known is not None:
                    skipped.append({"participant": pid, "file": str(path), "why": "already in the database"})
                    continue
                imported.append(self.import_run(path, pid, records))
        return {"imported": imported, "skipped": skipped}

    def _fail(self, path: Path, pid: str, why: str) -> JsPsychImportError:
        return JsPsychImportError(f"{path}: participant {pid}: {why}")

    def _check(self, path: Path, pid: str, first: dict[str, Any]) -> tuple[str, Instruments]:
        """The run's list, and the instruments of its language."""
        if first.get("set_sha256") != self.sset.set_sha256:
            raise self._fail(path, pid, "the experiment was written from another stimulus set; give that set")
        list_id = str(first.get("list_id"))
        if list_id not in self.sset.lists:
            raise self._fail(path, pid, f"list {list_id!r} is not in the set's lists.csv")
        lang = self.languages[list_id]
        if first.get("language", lang) != lang:  # (records written before the experiment named it: the list's)
            raise self._fail(path, pid, f"shown in {first.get('language')!r}, but list {list_id} is in {lang!r}")
        if first.get("instruments_sha256") != self.instruments_sha256[lang]:
            raise self._fail(
                path, pid, "the experiment was written with other instruments; give --instruments that file"
            )
        return list_id, self.by_language[lang]

    def _layout(
        self, ins: Instruments, seed: int, index: int, attention: list[int], task: str, language: str
    ) -> dict[str, Any]:
        # as core.study.flow.Study.layout: the seeded draw plus the IST sentences of the task (in the list's language)
        lay = ins.layout(seed, index, attention)
        own = self.sset.ist_sentences(task, language)
        ment, mech = (own.mentalistic, own.mechanistic) if own else (ins.ist["mentalistic"], ins.ist["mechanistic"])
        left, right = (ment, mech) if lay["side"] == "mentalistic_left" else (mech, ment)
        return lay | {"ist_left": left, "ist_right": right}

    def import_run(self, path: Path, pid: str, records: list[dict[str, Any]]) -> dict[str, Any]:
        """One participant's records into the database, in one transaction."""
        first = records[0]
        list_id, ins = self._check(path, pid, first)
        seed, attention = int(first["seed"]), list(first["attention"])
        order = [it.to_dict() for it in self.sset.lists[list_id]]
        if attention != ins.attention_positions(seed, len(order)):
            raise self._fail(path, pid, "its attention positions are not the seed's; the data were changed")
        run = _Run(pid, _time(first.get("started_at")) or dt.datetime.now(dt.UTC).replace(tzinfo=None))
        run.event(run.started, "assigned", list_id=list_id, seed=seed, by=f"jspsych:{first.get('assigned_by')}",
                  file=path.name)  # fmt: skip
        person = Person((pid, list_id, seed, "consent", 0, "active", run.started, None), order, attention)
        items = sorted((r for r in records if r.get("mentalist") == "item"), key=lambda r: int(r["index"]))
        for n, r in enumerate(items):
            self._item(ins, path, run, person, list_id, n, r)
        kind = {r.get("mentalist"): r for r in records if r.get("mentalist") in ("consent", "debrief")}
        columns = self._stage(run, kind.get("consent"), kind.get("debrief"), len(items), len(order))
        last = max([run.started] + [run.at(r) for r in records])
        run.event(last, "imported", file=path.name, records=len(records))
        self._store(run, first, list_id, person, last, columns)
        return {"participant": pid, "file": str(path), "list_id": list_id, "items": len(items),
                "status": columns["status"]}  # fmt: skip

    def _item(
        self, ins: Instruments, path: Path, run: _Run, person: Person, list_id: str, n: int, r: dict[str, Any]
    ) -> None:
        """One item's record, checked against the list and the seed, scored by the server's own rules."""
        pid, order, seed = run.pid, person.order, person.seed
        index = int(r["index"])
        if index != n or index >= len(order):
            raise self._fail(path, pid, f"item records out of order (index {index} where {n} was due)")
        expect = order[index]
        got = {k: r.get(k) for k in ("position", "task", "condition", "view", "item")}
        if str(r.get("list_id")) != list_id or got != {k: expect[k] for k in got}:
            raise self._fail(path, pid, f"item {index} is not the list's row at that index: {got}")
        layout = self._layout(ins, seed, index, person.attention, expect["task"], self.languages[list_id])
        shown = r.get("layout") or {}
        mine = [{"id": row["id"], "reversed": bool(row.get("reversed"))} for row in layout["rows"]]
        theirs = [{"id": row.get("id"), "reversed": bool(row.get("reversed"))} for row in shown.get("rows", [])]
        same_ist = (shown.get("ist_left"), shown.get("ist_right")) == (layout["ist_left"], layout["ist_right"])
        if shown.get("side") != layout["side"] or mine != theirs or not same_ist:
            raise self._fail(path, pid, f"item {index} was shown in a layout its seed does not give")
        shown_at = _time(r.get("shown_at")) or run.at(r)
        submitted_at = _time(r.get("submitted_at")) or run.at(r)
        answer = {"video": r.get("video") or {}, "measures_ms": r.get("rt_ms")}
        answer |= {k: r.get(k) for k in ("ist", "godspeed", "why")}
        try:
            rows = measure_rows(ins, person, index, (shown_at, layout), answer, submitted_at)
        except (InvalidAnswer, KeyError, TypeError) as exc:
            raise self._fail(path, pid, f"item {index}: {exc}") from None
        run.presentations.append(
            {"participant_id": pid, "position": index, "shown_at": shown_at, "layout_json": json.dumps(layout)}
        )
        run.responses.extend(rows)
        run.passed += [json.loads(x["detail"])["passed"] for x in rows if x["measure"].startswith("attention.")]
        run.event(shown_at, "item_shown", position=index)
        for e in r.get("events") or []:
            if e.get("kind") in CLIENT_EVENTS:
                detail = str(e.get("detail", ""))[:500]
                run.event(_time(e.get("at")) or shown_at, e["kind"], position=index, detail=detail)
        run.event(submitted_at, "response", position=index, measures=len(rows), video=answer["video"].get("status"))

    def _stage(
        self, run: _Run, consent: dict[str, Any] | None, debrief: dict[str, Any] | None, answered: int, total: int
    ) -> dict[str, Any]:
        """Where the participant's path ended, as the participants table holds it."""
        columns: dict[str, Any] = {"stage": "consent", "status": "active", "position": answered}
        if consent is not None:
            run.event(run.at(consent), "consent", agree=bool(consent.get("agree")))
            if consent.get("agree"):
                columns |= {"stage": "item" if answered < total else "debrief", "consented_at": run.at(consent)}
            else:
                columns |= {"stage": "declined", "status": "declined", "finished_at": run.at(consent)}
        if debrief is not None and answered == total:
            finished = _time(debrief.get("finished_at")) or run.at(debrief)
            columns |= attention_summary(run.passed) | {
                "stage": "complete",
                "status": "completed",
                "finished_at": finished,
                "comments": str(debrief.get("comments") or ""),
                "completion_code": debrief.get("completion_code"),
            }
            run.event(finished, "completed", attention=f"{sum(run.passed)}/{len(run.passed)}")
        return columns

    def _store(
        self, run: _Run, first: dict[str, Any], list_id: str, person: Person, last: dt.datetime, columns: dict[str, Any]
    ) -> None:
        prolific, study_id = first.get("PROLIFIC_PID"), first.get("STUDY_ID")
        key = f"{prolific}\x1f{study_id or ''}" if prolific else None
        with self.db.begin() as conn:
            if key and conn.execute(store.BY_EXTERNAL_KEY, {"key": key}).first() is not None:
                key = None  # the same person took part already: keep both sessions, the id on the first
            conn.execute(
                store.INSERT_PARTICIPANT,
                {
                    "id": run.pid,
                    # never handed out: an imported participant has no session on any server
                    "token_hash": token_hash(secrets.token_urlsafe(24)),
                    "list_id": list_id,
                    "seed": person.seed,
                    "order_json": json.dumps(person.order),
                    "attention_json": json.dumps(person.attention),
                    "external_key": key,
                    "prolific_pid": prolific,
                    "study_id": study_id,
                    "session_id": first.get("SESSION_ID"),
                    "started_at": run.started,
                    "last_seen_at": last,
                    "expires_at": last + dt.timedelta(minutes=self.ins.expire_minutes),
                    **columns,
                },
            )
            if run.presentations:
                conn.execute(store.INSERT_PRESENTATION, run.presentations)
                conn.execute(store.INSERT_RESPONSES, run.responses)
            conn.execute(store.INSERT_EVENTS, run.events)


@dataclass
class _Run:
    """One participant's import in progress: the rows it will write, and its clock."""

    pid: str
    started: dt.datetime
    events: list[dict[str, Any]] = field(default_factory=list)
    presentations: list[dict[str, Any]] = field(default_factory=list)
    responses: list[dict[str, Any]] = field(default_factory=list)
    passed: list[bool] = field(default_factory=list)

    def at(self, record: dict[str, Any]) -> dt.datetime:
        """A record's time: the run's start plus jsPsych's time_elapsed."""
        return self.started + dt.timedelta(milliseconds=float(record.get("time_elapsed") or 0))

    def event(self, when: dt.datetime, name: str, **payload: Any) -> None:
        self.events.append(
            {"at": when, "participant_id": self.pid, "kind": name, "payload": json.dumps(payload, ensure_ascii=False)}
        )


__all__ = ["Importer", "JsPsychImportError", "read_records"]
