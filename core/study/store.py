"""The participant's path in SQLAlchemy Core: prepared statements on the tables of ``core.study.db``.

A request of the path touches a handful of rows, and the ORM's unit of work, identity map and
bulk path cost several times the SQL itself (``mentalist bench --only study`` prints the server's
CPU per request). So the hot paths use Core: module-level statements with bound parameters (their
cache keys are memoised, the compiled SQL cached), the columns they need, one executemany per
table, and an UPDATE of only the columns that changed. The ORM models stay the one schema.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
from collections.abc import Callable, Iterator
from typing import Any

from sqlalchemy import Connection, bindparam, func, select, update

from core.study.db import Database, Event, Participant, Presentation, Response, utcnow

P = Participant.__table__
PRES = Presentation.__table__
R = Response.__table__
E = Event.__table__
INSERT_PARTICIPANT = P.insert()
INSERT_PRESENTATION = PRES.insert()
INSERT_RESPONSES = R.insert()
INSERT_EVENTS = E.insert()
# The columns the path reads; order_json and attention_json are immutable and cached (Orders).
_PATH_COLUMNS = (P.c.id, P.c.list_id, P.c.seed, P.c.stage, P.c.position, P.c.status, P.c.last_seen_at)
_PATH_COLUMNS += (P.c.completion_code,)
BY_TOKEN = select(*_PATH_COLUMNS).where(P.c.token_hash == bindparam("token_hash"))
# FOR UPDATE on PostgreSQL (one request at a time per participant); SQLite renders nothing: it has
# one writer, and every write transaction begins IMMEDIATE.
BY_TOKEN_LOCKED = BY_TOKEN.with_for_update()
BY_EXTERNAL_KEY = select(*_PATH_COLUMNS).where(P.c.external_key == bindparam("key"))
BY_ID = select(*_PATH_COLUMNS, P.c.expires_at).where(P.c.id == bindparam("pid"))
IMMUTABLE = select(P.c.order_json, P.c.attention_json).where(P.c.id == bindparam("pid"))
PRESENTATION = select(PRES.c.shown_at, PRES.c.layout_json).where(
    PRES.c.participant_id == bindparam("pid"), PRES.c.position == bindparam("pos")
)
PRESENTATIONS = select(PRES.c.position, PRES.c.layout_json).where(PRES.c.participant_id == bindparam("pid"))
# No .values(): the SET clause is the keys of the parameters given (compiled once per set of keys).
UPDATE_PARTICIPANT = update(P).where(P.c.id == bindparam("pid"))
EVENT_COUNT = select(func.count()).select_from(E).where(E.c.participant_id == bindparam("pid"))
ATTENTION = select(R.c.detail).where(R.c.participant_id == bindparam("pid"), R.c.measure.like("attention.%"))


class Person:
    """A participant's row as the path needs it; ``set`` keeps the changed columns for one UPDATE."""

    __slots__ = (
        "attention",
        "changes",
        "completion_code",
        "id",
        "last_seen_at",
        "list_id",
        "order",
        "position",
        "seed",
        "stage",
        "status",
    )

    def __init__(self, row: Any, order: list[dict[str, Any]], attention: list[int]) -> None:
        self.id, self.list_id, self.seed, self.stage, self.position = row[0], row[1], row[2], row[3], row[4]
        self.status, self.last_seen_at, self.completion_code = row[5], row[6], row[7]
        self.order, self.attention = order, attention  # shared by every request: never mutated
        self.changes: dict[str, Any] = {}

    def set(self, **columns: Any) -> None:
        """Change columns of the row (written by :meth:`Tx.save`)."""
        for name, value in columns.items():
            if name in _READ:  # the others (consented_at, ...) are written, never read back
                setattr(self, name, value)
        self.changes |= columns


_READ = frozenset(Person.__slots__)


class Orders:
    """Per process: each participant's order and attention positions, parsed once.

    Both are written when the participant is assigned and never change (no statement updates
    them), so a cached copy is always the stored one, in every process that serves the database.
    """

    def __init__(self, limit: int = 20000) -> None:
        self.limit = limit
        self._cache: dict[str, tuple[list[dict[str, Any]], list[int]]] = {}

    def get(self, conn: Connection, participant_id: str) -> tuple[list[dict[str, Any]], list[int]]:
        found = self._cache.get(participant_id)
        if found is None:
            order_json, attention_json = conn.execute(IMMUTABLE, {"pid": participant_id}).one()
            found = json.loads(order_json), json.loads(attention_json)
            self.add(participant_id, found)
        return found

    def add(self, participant_id: str, immutable: tuple[list[dict[str, Any]], list[int]]) -> None:
        _bounded(self._cache, self.limit)[participant_id] = immutable


Shown = tuple[dt.datetime, dict[str, Any]]  # when an item was first shown, and its layout


class Presentations:
    """Per process: the presentations known to be committed, parsed (never mutated).

    A presentation is written once, the first time its item is shown, and never changed or
    deleted; one found here is the stored one. Only committed ones enter (:attr:`Tx.on_commit`).
    """

    def __init__(self, limit: int = 20000) -> None:
        self.limit = limit
        self._cache: dict[tuple[str, int], Shown] = {}

    def get(self, conn: Connection, participant_id: str, position: int) -> Shown | None:
        """The item's presentation to the participant, or None when it was not shown yet."""
        found = self._cache.get((participant_id, position))
        if found is None:
            row = conn.execute(PRESENTATION, {"pid": participant_id, "pos": position}).first()
            found = None if row is None else (row[0], json.loads(row[1]))
        return found

    def add(self, participant_id: str, position: int, shown: Shown) -> None:
        _bounded(self._cache, self.limit)[(participant_id, position)] = shown


def _bounded(cache: dict, limit: int) -> dict:
    if len(cache) >= limit:
        cache.clear()  # a bound, not an LRU: a refill costs one SELECT per entry
    return cache


class Tx:
    """One write transaction: its connection, the events to append and the participant to save."""

    __slots__ = ("conn", "events", "on_commit", "person")

    def __init__(self, conn: Connection) -> None:
        self.conn, self.events, self.person = conn, [], None
        self.on_commit: list[Callable[[], None]] = []  # run once the commit succeeded (caches' updates)

    def event(self, kind: str, participant_id: str | None, **payload: Any) -> None:
        """Append an event to the log (inserted with the others at the end of the transaction)."""
        self.events.append(
            {
                "at": utcnow(),
                "participant_id": participant_id,
                "kind": kind,
                "payload": json.dumps(payload, ensure_ascii=False),
            }
        )

    def save(self) -> None:
        p = self.person
        if p is not None and p.changes:
            self.conn.execute(UPDATE_PARTICIPANT, {"pid": p.id, **p.changes})
            p.changes = {}
        if self.events:
            self.conn.execute(INSERT_EVENTS, self.events)  # one executemany
            self.events = []


@contextlib.contextmanager
def write(db: Database) -> Iterator[Tx]:
    """A write transaction: the participant's changes and the events are written before the commit.

    After the commit, and only then, the transaction's ``on_commit`` calls run.
    """
    with db.begin() as conn:
        tx = Tx(conn)
        yield tx
        tx.save()
    for call in tx.on_commit:
        call()


def attention_checks(conn: Any, participant_id: str) -> list[bool]:
    """Each stored attention check's result (``conn``: a Core connection or an ORM session)."""
    details = conn.execute(ATTENTION, {"pid": participant_id}).scalars().all()
    return [json.loads(d)["passed"] for d in details if d]
