"""The researcher's view of a running study: fill per list, statuses, exclusions, one participant in full."""

from __future__ import annotations

import datetime as dt
import json
from typing import Any

from sqlalchemy import select

from core.study import store
from core.study.db import Participant, utcnow
from core.study.flow import Study

STATUSES = ("completed", "active", "dropped", "declined")
_P = Participant.__table__
PROGRESS_COLUMNS = (_P.c.id, _P.c.list_id, _P.c.status, _P.c.expires_at, _P.c.stage, _P.c.position, _P.c.started_at)
PROGRESS_COLUMNS += (_P.c.last_seen_at, _P.c.attention_total, _P.c.attention_correct, _P.c.attention_passed)


def status_of(p: Any, now: dt.datetime) -> str:
    """completed | active | dropped (active, but expired) | declined (``p``: a Participant or a row of one)."""
    if p.status == "active" and p.expires_at <= now:
        return "dropped"
    return p.status


def progress(study: Study, now: dt.datetime | None = None) -> dict[str, Any]:
    """Per list: completed, active, dropped and declined counts and exclusions (failed attention checks)."""
    now = now or utcnow()
    lists = {
        lid: dict.fromkeys((*STATUSES, "excluded"), 0) | {"items": len(study.sset.lists[lid])}
        for lid in study.sset.list_ids
    }
    participants = []
    with study.db.read() as conn:  # a read: on SQLite it does not hold up the participants' writes
        for p in conn.execute(select(*PROGRESS_COLUMNS).order_by(Participant.started_at)):
            st = status_of(p, now)
            row = lists.setdefault(p.list_id, dict.fromkeys((*STATUSES, "excluded"), 0) | {"items": 0})
            row[st] += 1
            excluded = st == "completed" and p.attention_passed is False
            row["excluded"] += excluded
            participants.append(
                {
                    "participant": p.id,
                    "list_id": p.list_id,
                    "status": st,
                    "stage": p.stage,
                    "position": p.position,
                    "started": p.started_at.isoformat(),
                    "last_seen": p.last_seen_at.isoformat(),
                    "attention": None if p.attention_total is None else f"{p.attention_correct}/{p.attention_total}",
                    "excluded": excluded,
                }
            )
    totals = {k: sum(r[k] for r in lists.values()) for k in (*STATUSES, "excluded")}
    return {
        "study": study.sset.name,
        "set_sha256": study.sset.set_sha256,
        "lists": lists,
        "totals": totals,
        "participants": participants,
    }


def participant_detail(study: Study, participant_id: str) -> dict[str, Any] | None:
    """A participant's list, order and, for each item served, its layout (sides, rows, attention checks)."""
    with study.db.read() as conn:  # a read: on SQLite it does not queue behind the writers
        row = conn.execute(store.BY_ID, {"pid": participant_id}).first()
        if row is None:
            return None
        p = study.person(conn, row)
        shown = {pos: json.loads(layout) for pos, layout in conn.execute(store.PRESENTATIONS, {"pid": p.id})}
    items = []
    for pos, it in enumerate(p.order):
        lay = shown.get(pos)
        if lay is not None:
            for r in lay["rows"]:
                if r["id"].startswith("attention."):
                    r["expected"] = study.ins.check(r["id"].removeprefix("attention.")).expected
        items.append(it | {"index": pos, "layout": lay})
    return {
        "participant": p.id,
        "list_id": p.list_id,
        "seed": p.seed,
        "status": status_of(row, utcnow()),
        "stage": p.stage,
        "position": p.position,
        "items": items,
    }
