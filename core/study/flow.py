"""The participant's path as a state machine over the database.

consent -> instructions -> item 0..n-1 (video, then the measures) -> debrief -> complete, or
consent -> declined. Every change is one transaction that also appends to the event log, and a
response is committed before the call returns (the web layer acknowledges only then). The state
handed to the participant names no condition, frame or file: media go through opaque URLs.
The statements are SQLAlchemy Core (``core.study.store``): a request is a handful of rows.
"""

from __future__ import annotations

import datetime as dt
import functools
import hashlib
import json
import secrets
import uuid
from collections.abc import Callable
from typing import Any

from sqlalchemy import Connection
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from core.errors import Conflict, InvalidInput, MentalistError, NotFound, TooMany
from core.formats.stimulus_set import BARE
from core.study import store
from core.study.assignment import fill_counts, least_filled
from core.study.db import Database, Participant, utcnow
from core.study.freeze import verify_instruments
from core.study.instruments import Instruments, load_for_language
from core.study.measures import InvalidAnswer, measure_rows
from core.study.stimulus_set import StimulusSet
from core.study.store import Person, Tx

EVENT_KINDS = ("video_error", "video_retry", "video_stalled", "page_hidden", "page_visible", "seek_blocked")
TOUCH_EVERY = dt.timedelta(seconds=10)
MAX_EVENTS = 2000  # per participant: the log stays bounded whatever a client sends


class StudyError(MentalistError):
    """A request the path cannot take; its kind (below) says which, and the web layer picks the status."""


class NoSuchSession(StudyError, NotFound):
    """No participant has this token, or what they asked for is not theirs to load (a medium)."""


class OutOfTurn(StudyError, Conflict):
    """A step that is not the participant's current one (an item ahead, a debrief before the end)."""


class InvalidRequest(StudyError, InvalidInput):
    """An answer or an event that does not have the form it must have."""


class TooManyEvents(StudyError, TooMany):
    """The participant's event log is full (:data:`MAX_EVENTS`)."""


def set_languages(manifest: Any) -> dict[str, dict[str, str]]:
    """Each language of a set's items and the sha256 of its language files (as the items name them)."""
    out: dict[str, dict[str, str]] = {}
    for item in manifest.items:
        out.setdefault(item.language, dict(item.language_files))
    if manifest.study.language not in out:
        out[manifest.study.language] = dict(manifest.study.language_files)
    return out


def least_filled_in_language(counts: dict[str, int], lists_of: dict[str, list[str]]) -> str:
    """A new participant's list: the language with the fewest counted sessions (the first of the set's
    languages among equals), then its least-filled list (the first in lists.csv among equals). So the
    languages fill side by side, and each language's lists as one language's would."""
    languages = [lang for lang, ids in lists_of.items() if ids]
    language = min(languages, key=lambda lang: (sum(counts.get(i, 0) for i in lists_of[lang]), languages.index(lang)))
    return least_filled(counts, lists_of[language])


def token_hash(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8", "surrogatepass")).hexdigest()


def attention_summary(passed: list[bool]) -> dict[str, Any]:
    """The participant's attention columns from each check's result: total, correct, all passed."""
    return {
        "attention_total": len(passed),
        "attention_correct": sum(passed),
        "attention_passed": all(passed) if passed else None,
    }


def score_attention(s: Session, p: Participant) -> list[bool]:
    """Store on ``p`` how its attention checks went (total, correct, all passed); returns each check's result."""
    passed = store.attention_checks(s, p.id)
    for column, value in attention_summary(passed).items():
        setattr(p, column, value)
    return passed


def bind_study(
    db: Database, sset: StimulusSet, instruments: Instruments, list_languages: dict[str, str] | None = None
) -> None:
    """Bind ``db`` to the set: what the export and report read back (the server's and the jsPsych
    importer's one binding). ``list_languages``: each list's language (default: the set's lists')."""
    db.bind_study(
        sset.set_sha256,
        sset.name,
        study_sha256=sset.study_sha256,
        instruments=json.dumps(instruments.describe(), ensure_ascii=False),
        # the study file's description, authors and license, for the export's metadata (Psych-DS)
        study_description=sset.manifest.study.description or "",
        study_authors=json.dumps(sset.manifest.study.authors, ensure_ascii=False),
        study_license=sset.manifest.study.license or "",
        # each item's language and each language's files (sha256), for the export's rows and codebook
        item_languages=json.dumps({it.item: it.language for it in sset.manifest.items}),
        languages=json.dumps(set_languages(sset.manifest), ensure_ascii=False),
        # each list's language: a participant's language is their list's (the export's rows, the report)
        list_languages=json.dumps(
            list_languages if list_languages is not None else {lid: sset.list_language(lid) for lid in sset.list_ids}
        ),
    )


class Study:
    """One study: a stimulus set, its instruments and the database its answers go to."""

    def __init__(
        self, sset: StimulusSet, instruments: Instruments, db: Database, clock: Callable[[], dt.datetime] = utcnow
    ) -> None:
        # The instruments in each of the set's languages (default.it.toml beside default.toml for Italian);
        # ``ins`` is the first language's (the codebook's measures, a frozen design's instruments).
        self.by_language = {lang: load_for_language(instruments, lang) for lang in sset.languages}
        instruments = self.by_language[sset.languages[0]]
        self.sset, self.ins, self.db, self.clock = sset, instruments, db, clock
        if sset.freeze is not None:  # a frozen design is served only with the instruments it froze, in each language
            for lang, ins in self.by_language.items():
                verify_instruments(ins.source, sset.freeze, sset.root, lang)
        bind_study(db, sset, instruments)
        # every participant assigned from now on is marked with the freeze they were served under
        self.freeze_sha256 = sset.freeze.sha256 if sset.freeze is not None else None
        if sset.freeze is not None:
            db.record_freeze(sset.freeze.sha256, sset.freeze.raw)
        self.expire = dt.timedelta(minutes=instruments.expire_minutes)
        # The pages' languages: the set's (a page shows the first until a session's state names one).
        self.languages: tuple[str, ...] = tuple(sset.languages)
        self.lists_of = {lang: sset.lists_in(lang) for lang in self.languages}
        self.orders = store.Orders()
        self.presentations = store.Presentations()

    def ins_for(self, language: str) -> Instruments:
        """The instruments shown to participants in ``language`` (one of :attr:`languages`)."""
        return self.by_language.get(language, self.ins)

    def language_of(self, p: Person) -> str:
        """The participant's language: their list's (the server's assignment; nothing the page asks for)."""
        return self.sset.list_language(p.list_id)

    def _touch(self, p: Person, now: dt.datetime, force: bool = True) -> None:
        if not force and now - p.last_seen_at < TOUCH_EVERY:
            return  # a read alone writes (and syncs to disk) at most this often
        if p.status == "active":
            p.set(last_seen_at=now, expires_at=now + self.expire)
        else:
            p.set(last_seen_at=now)

    def person(self, conn: Connection, row: Any) -> Person:
        """The participant of a row of :data:`store.BY_TOKEN`'s columns, with their order."""
        return Person(row, *self.orders.get(conn, row[0]))

    def _find(self, conn: Connection, token: str, lock: bool = True) -> Person:
        row = conn.execute(store.BY_TOKEN_LOCKED if lock else store.BY_TOKEN, {"token_hash": token_hash(token)}).first()
        if row is None:
            raise NoSuchSession("no session with this token; open the study link again")
        return self.person(conn, row)

    def _participant(self, tx: Tx, token: str, lock: bool = True) -> Person:
        tx.person = self._find(tx.conn, token, lock)
        return tx.person

    def start(
        self, prolific_pid: str | None = None, study_id: str | None = None, session_id: str | None = None
    ) -> tuple[str, dict[str, Any]]:
        """A new participant on the least-filled list, or the same one again for the same external id."""
        token, now = secrets.token_urlsafe(24), self.clock()
        key = f"{prolific_pid}\x1f{study_id or ''}" if prolific_pid else None
        with store.write(self.db) as tx:
            self.db.lock_assignment(tx.conn)
            row = tx.conn.execute(store.BY_EXTERNAL_KEY, {"key": key}).first() if key else None
            if row is not None:
                p = tx.person = self.person(tx.conn, row)
                p.set(token_hash=token_hash(token))  # the old token stops working: one live tab per person
                self._touch(p, now)
                tx.event("resumed", p.id, by="external_id")
            else:
                counts = fill_counts(tx.conn, self.sset.list_ids, now)
                list_id = least_filled_in_language(counts, self.lists_of)
                items = self.sset.lists[list_id]
                seed = secrets.randbits(63)
                order = [it.to_dict() for it in items]
                attention = self.ins_for(self.sset.list_language(list_id)).attention_positions(seed, len(items))
                pid = uuid.uuid4().hex
                tx.conn.execute(
                    store.INSERT_PARTICIPANT,
                    {
                        "id": pid,
                        "token_hash": token_hash(token),
                        "list_id": list_id,
                        "seed": seed,
                        "order_json": json.dumps(order),
                        "attention_json": json.dumps(attention),
                        "stage": "consent",
                        "position": 0,
                        "status": "active",
                        "external_key": key,
                        "prolific_pid": prolific_pid,
                        "study_id": study_id,
                        "session_id": session_id,
                        "started_at": now,
                        "last_seen_at": now,
                        "expires_at": now + self.expire,
                        "freeze_sha256": self.freeze_sha256,
                    },
                )
                p = tx.person = Person((pid, list_id, seed, "consent", 0, "active", now, None), order, attention)
                tx.on_commit.append(functools.partial(self.orders.add, pid, (order, attention)))
                language = self.sset.list_language(list_id)
                tx.event("assigned", p.id, list_id=list_id, seed=seed, fill=counts, language=language)
            return token, self._state(tx, p, token, now)

    def state(self, token: str) -> dict[str, Any]:
        """Where the participant is: what a reload shows (the server's state, never the page's)."""
        now = self.clock()
        with store.write(self.db) as tx:
            p = self._participant(tx, token)
            self._touch(p, now, force=False)
            return self._state(tx, p, token, now)

    def consent(self, token: str, agree: bool) -> dict[str, Any]:
        now = self.clock()
        with store.write(self.db) as tx:
            p = self._participant(tx, token)
            self._touch(p, now)
            if p.stage == "consent":
                if agree:
                    p.set(stage="instructions", consented_at=now)
                else:
                    p.set(stage="declined", status="declined", finished_at=now)
                tx.event("consent", p.id, agree=agree)
            return self._state(tx, p, token, now)

    def instructions_done(self, token: str) -> dict[str, Any]:
        now = self.clock()
        with store.write(self.db) as tx:
            p = self._participant(tx, token)
            self._touch(p, now)
            done = p.stage == "instructions"
            if done:
                p.set(stage="item" if p.order else "debrief")
                tx.event("instructions_done", p.id)
            return self._state(tx, p, token, now, new_item=done)

    def submit_item(self, token: str, position: int, answer: dict[str, Any]) -> dict[str, Any]:
        """Store the measures of the item at ``position`` (committed before this returns).

        A repeat of an item already stored (a retry whose acknowledgement was lost) is acknowledged
        again and stores nothing; an item ahead of the participant's position is refused.
        """
        now = self.clock()
        try:
            with store.write(self.db) as tx:
                p = self._participant(tx, token)
                if position < p.position:
                    return {"accepted": {"position": position, "duplicate": True}, **self._state(tx, p, token, now)}
                if p.stage != "item" or position > p.position:
                    raise OutOfTurn(f"item {position} is not the current one; fetch the state and go on")
                shown = self.presentations.get(tx.conn, p.id, position)
                if shown is None:
                    raise OutOfTurn(f"item {position} was not shown yet; fetch the state first")
                try:
                    rows = measure_rows(self.ins_for(self.language_of(p)), p, position, shown, answer, now)
                except InvalidAnswer as exc:
                    raise InvalidRequest(str(exc)) from None
                tx.conn.execute(store.INSERT_RESPONSES, rows)  # one executemany
                p.set(position=p.position + 1)
                if p.position >= len(p.order):
                    p.set(stage="debrief")
                self._touch(p, now)
                tx.event("response", p.id, position=position, measures=len(rows), video=answer["video"]["status"])
                # The next item was never shown: presentations are made only at the current position.
                state = self._state(tx, p, token, now, new_item=True)
        except IntegrityError:
            # Two copies of one submission raced on PostgreSQL; the other one was stored.
            return {"accepted": {"position": position, "duplicate": True}, **self.state(token)}
        return {"accepted": {"position": position, "duplicate": False}, **state}

    def debrief(self, token: str, comments: str = "") -> dict[str, Any]:
        """Finish: the attention result, a completion code, status completed."""
        now = self.clock()
        with store.write(self.db) as tx:
            p = self._participant(tx, token)
            if p.stage == "debrief":
                passed = store.attention_checks(tx.conn, p.id)
                code = self.sset.manifest.study.completion.code or secrets.token_hex(4).upper()
                p.set(**attention_summary(passed), comments=comments, completion_code=code)
                p.set(stage="complete", status="completed", finished_at=now)
                tx.event("completed", p.id, attention=f"{sum(passed)}/{len(passed)}")
            elif p.stage != "complete":
                raise OutOfTurn("the study is not finished yet; fetch the state and go on")
            self._touch(p, now)
            return self._state(tx, p, token, now)

    def log(self, token: str, kind: str, position: int | None, detail: str) -> None:
        """A client-side happening (a video that failed to load, a stall): appended to the log."""
        if kind not in EVENT_KINDS:
            raise InvalidRequest(f"kind must be one of {', '.join(EVENT_KINDS)}")
        with store.write(self.db) as tx:
            p = self._find(tx.conn, token, lock=False)
            if (tx.conn.execute(store.EVENT_COUNT, {"pid": p.id}).scalar() or 0) >= MAX_EVENTS:
                raise TooManyEvents("too many events for this session")
            tx.event(kind, p.id, position=position, detail=detail)

    def media(self, token: str, position: int, kind: str) -> str:
        """The set's relative path of a medium the participant may load now (their current or a past item)."""
        with self.db.read() as conn:
            p = self._find(conn, token, lock=False)
        order = p.order
        if not 0 <= position < len(order) or position > p.position or (position == p.position and p.stage != "item"):
            raise NoSuchSession("no such medium for this session")
        row = self.sset.row(p.list_id, order[position]["position"])
        if kind == "video":
            return row.video
        if kind == "subtitles" and row.subtitles:
            return row.subtitles
        raise NoSuchSession("no such medium for this session")

    def _state(self, tx: Tx, p: Person, token: str, now: dt.datetime, new_item: bool = False) -> dict[str, Any]:
        language = self.language_of(p)
        pages = self.ins_for(language).pages
        state: dict[str, Any] = {
            "participant": p.id,
            "stage": p.stage,
            "position": p.position,
            "total": len(p.order),
            "title": pages["title"],
            "lang": language,
        }
        if p.stage in ("consent", "instructions", "debrief", "declined"):
            state["text"] = pages[p.stage]
        if p.stage == "consent":
            state["agree"] = pages["consent_agree"]
        elif p.stage == "item":
            state["item"] = self._item_view(tx, p, token, now, new_item)
        elif p.stage in ("complete", "declined"):
            done = self.sset.manifest.study.completion
            code = p.completion_code if p.stage == "complete" else done.screened_out_code
            url = done.url if p.stage == "complete" else done.screened_out_url
            state["completion_code"] = code
            state["redirect_url"] = url.replace("{code}", code or "") if isinstance(url, str) else None
        return state

    def layout(self, p: Person, position: int) -> dict[str, Any]:
        """The item's layout for this participant: the seeded draw plus the IST sentences of its task."""
        item = p.order[position]
        language = self.language_of(p)
        ins = self.ins_for(language)
        lay = ins.layout(p.seed, position, p.attention)
        own = self.sset.ist_sentences(item["task"], language)
        pair = (own.mentalistic, own.mechanistic) if own else None
        ment, mech = pair or (ins.ist["mentalistic"], ins.ist["mechanistic"])
        left, right = (ment, mech) if lay["side"] == "mentalistic_left" else (mech, ment)
        return lay | {"ist_left": left, "ist_right": right}

    def _item_view(self, tx: Tx, p: Person, token: str, now: dt.datetime, new_item: bool) -> dict[str, Any]:
        """The current item as the page shows it; its presentation (first shown, layout) is stored the first time.

        ``new_item``: the position was reached in this transaction, so nothing was shown there yet.
        """
        pos = p.position
        shown = None if new_item else self.presentations.get(tx.conn, p.id, pos)
        if shown is None:
            shown = now, self.layout(p, pos)
            row = {"participant_id": p.id, "position": pos, "shown_at": now, "layout_json": json.dumps(shown[1])}
            tx.conn.execute(store.INSERT_PRESENTATION, row)
            tx.event("item_shown", p.id, position=pos)
        tx.on_commit.append(functools.partial(self.presentations.add, p.id, pos, shown))
        lay = shown[1]
        ins = self.ins_for(self.language_of(p))
        ist = ins.ist
        base = f"/api/p/{token}/media/{pos}"
        return {
            "video": f"{base}/video",
            "subtitles": f"{base}/subtitles" if p.order[pos]["condition"] != BARE else None,
            "video_failed": ins.pages["video_failed"],
            "ist": {"prompt": ist["prompt"], "left": lay["ist_left"], "right": lay["ist_right"]}
            | {k: ist[k] for k in ("min", "max", "start")},
            "godspeed": {
                "prompt": ins.godspeed_prompt,
                "points": ins.points,
                "rows": [{"left": r["left"], "right": r["right"]} for r in lay["rows"]],
            },
            "why": {"prompt": ins.why_prompt, "max_chars": ins.why_max_chars},
        }
