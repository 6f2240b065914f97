"""Counterbalanced assignment on the server: a new participant gets the least-filled list.

A list's fill counts its completed sessions and its active sessions not yet expired; declined
and dropped (expired) sessions free their place. Ties go to the list that comes first in
lists.csv, so the lists fill in turn.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Sequence

from sqlalchemy import Connection, func, or_, select
from sqlalchemy.orm import Session

from core.study.db import Participant


def fill_counts(session: Session | Connection, list_ids: Sequence[str], now: dt.datetime) -> dict[str, int]:
    """Completed plus active-unexpired sessions per list (0 for lists nobody has yet)."""
    counted = or_(
        Participant.status == "completed",
        (Participant.status == "active") & (Participant.expires_at > now),
    )
    rows = session.execute(select(Participant.list_id, func.count()).where(counted).group_by(Participant.list_id)).all()
    counts = dict.fromkeys(list_ids, 0)
    for list_id, n in rows:
        if list_id in counts:
            counts[list_id] = int(n)
    return counts


def least_filled(counts: dict[str, int], list_ids: Sequence[str]) -> str:
    """The list with the fewest counted sessions; the first in ``list_ids`` among equals."""
    return min(list_ids, key=lambda lid: (counts.get(lid, 0), list_ids.index(lid)))
