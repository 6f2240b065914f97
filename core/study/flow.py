"""The participant's path as a state machine over the database.

consent -> instructions -> item 0..n-1 (video, then the measures) -> debrief -> complete, or
consent -> declined. Every change is one transaction that also appends to the event log, and a
response is committed before the call returns (the web layer acknowledges only then). The state
handed to the participant names no condition, frame or file: media go through opaque URLs.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import secrets
import uuid
from collections.abc import Callable
from typing import Any

from sqlalchemy import func, insert, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from core.study.assignment import fill_counts, least_filled
from core.study.db import Database, Event, Participant, Presentation, Response, log_event, utcnow
from core.study.instruments import Instruments
from core.study.stimulus_set import StimulusSet

EVENT_KINDS = ("video_error", "video_retry", "video_stalled", "page_hidden", "page_visible", "seek_blocked")
TOUCH_EVERY = dt.timedelta(seconds=10)
MAX_EVENTS = 2000  # per participant: the log stays bounded whatever a client sends


class StudyError(Exception):
    """A request the path cannot take: ``status`` is the HTTP status the web layer answers with."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


def token_hash(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8", "surrogatepass")).hexdigest()


def score_attention(s: Session, p: Participant) -> list[bool]:
    """Store on ``p`` how its attention checks went (total, correct, all passed); returns each check's result."""
    checks = s.scalars(
        select(Response.detail).where(Response.participant_id == p.id, Response.measure.like("attention.%"))
    ).all()
    passed = [json.loads(d)["passed"] for d in checks if d]
    p.attention_total, p.attention_correct = len(passed), sum(passed)
    p.attention_passed = all(passed) if passed else None
    return passed


class Study:
    """One study: a stimulus set, its instruments and the database its answers go to."""

    def __init__(
        self, sset: StimulusSet, instruments: Instruments, db: Database, clock: Callable[[], dt.datetime] = utcnow
    ) -> None:
        self.sset, self.ins, self.db, self.clock = sset, instruments, db, clock
        db.bind_study(
            sset.set_sha256,
            sset.name,
            study_sha256=sset.study_sha256,
            instruments=json.dumps(instruments.describe(), ensure_ascii=False),
        )
        self.expire = dt.timedelta(minutes=instruments.expire_minutes)

    def _touch(self, p: Participant, now: dt.datetime, force: bool = True) -> None:
        if not force and now - p.last_seen_at < TOUCH_EVERY:
            return  # a read alone writes (and syncs to disk) at most this often
        p.last_seen_at = now
        if p.status == "active":
            p.expires_at = now + self.expire

    def _participant(self, s: Session, token: str, lock: bool = True) -> Participant:
        q = select(Participant).where(Participant.token_hash == token_hash(token))
        p = s.scalar(q.with_for_update() if lock else q)
        if p is None:
            raise StudyError(404, "no session with this token; open the study link again")
        return p

    def start(
        self, prolific_pid: str | None = None, study_id: str | None = None, session_id: str | None = None
    ) -> tuple[str, dict[str, Any]]:
        """A new participant on the least-filled list, or the same one again for the same external id."""
        token, now = secrets.token_urlsafe(24), self.clock()
        key = f"{prolific_pid}\x1f{study_id or ''}" if prolific_pid else None
        with self.db.transaction() as s:
            self.db.lock_assignment(s)
            p = s.scalar(select(Participant).where(Participant.external_key == key)) if key else None
            if p is not None:
                p.token_hash = token_hash(token)  # the old token stops working: one live tab per person
                self._touch(p, now)
                log_event(s, "resumed", p.id, by="external_id")
            else:
                counts = fill_counts(s, self.sset.list_ids, now)
                list_id = least_filled(counts, self.sset.list_ids)
                items = self.sset.lists[list_id]
                seed = secrets.randbits(63)
                p = Participant(
                    id=uuid.uuid4().hex,
                    token_hash=token_hash(token),
                    list_id=list_id,
                    seed=seed,
                    order_json=json.dumps([it.to_dict() for it in items]),
                    attention_json=json.dumps(self.ins.attention_positions(seed, len(items))),
                    stage="consent",
                    position=0,
                    status="active",
                    external_key=key,
                    prolific_pid=prolific_pid,
                    study_id=study_id,
                    session_id=session_id,
                    started_at=now,
                    last_seen_at=now,
                    expires_at=now + self.expire,
                )
                s.add(p)
                log_event(s, "assigned", p.id, list_id=list_id, seed=seed, fill=counts)
            return token, self._state(s, p, token, now)

    def state(self, token: str) -> dict[str, Any]:
        """Where the participant is: what a reload shows (the server's state, never the page's)."""
        now = self.clock()
        with self.db.transaction() as s:
            p = self._participant(s, token)
            self._touch(p, now, force=False)
            return self._state(s, p, token, now)

    def consent(self, token: str, agree: bool) -> dict[str, Any]:
        now = self.clock()
        with self.db.transaction() as s:
            p = self._participant(s, token)
            self._touch(p, now)
            if p.stage == "consent":
                if agree:
                    p.stage, p.consented_at = "instructions", now
                else:
                    p.stage, p.status, p.finished_at = "declined", "declined", now
                log_event(s, "consent", p.id, agree=agree)
            return self._state(s, p, token, now)

    def instructions_done(self, token: str) -> dict[str, Any]:
        now = self.clock()
        with self.db.transaction() as s:
            p = self._participant(s, token)
            self._touch(p, now)
            if p.stage == "instructions":
                p.stage = "item" if p.order else "debrief"
                log_event(s, "instructions_done", p.id)
            return self._state(s, p, token, now)

    def submit_item(self, token: str, position: int, answer: dict[str, Any]) -> dict[str, Any]:
        """Store the measures of the item at ``position`` (committed before this returns).

        A repeat of an item already stored (a retry whose acknowledgement was lost) is acknowledged
        again and stores nothing; an item ahead of the participant's position is refused.
        """
        now = self.clock()
        try:
            with self.db.transaction() as s:
                p = self._participant(s, token)
                if position < p.position:
                    return {"accepted": {"position": position, "duplicate": True}, **self._state(s, p, token, now)}
                if p.stage != "item" or position > p.position:
                    raise StudyError(409, f"item {position} is not the current one; fetch the state and go on")
                pres = s.get(Presentation, (p.id, position))
                if pres is None:
                    raise StudyError(409, f"item {position} was not shown yet; fetch the state first")
                rows = self._rows(p, pres, answer, now)
                s.execute(insert(Response), rows)  # one executemany, not an ORM object per measure
                p.position += 1
                if p.position >= len(p.order):
                    p.stage = "debrief"
                self._touch(p, now)
                log_event(s, "response", p.id, position=position, measures=len(rows), video=answer["video"]["status"])
                s.flush()
                state = self._state(s, p, token, now)
        except IntegrityError:
            # Two copies of one submission raced on PostgreSQL; the other one was stored.
            return {"accepted": {"position": position, "duplicate": True}, **self.state(token)}
        return {"accepted": {"position": position, "duplicate": False}, **state}

    def _rows(self, p: Participant, pres: Presentation, a: dict[str, Any], now: dt.datetime) -> list[dict[str, Any]]:
        item, layout = p.order[pres.position], json.loads(pres.layout_json)
        ins = self.ins

        def row(measure: str, value: Any, detail: dict[str, Any] | None = None) -> dict[str, Any]:
            return {
                "participant_id": p.id,
                "list_id": p.list_id,
                "position": pres.position,
                "task": item["task"],
                "condition": item["condition"],
                "view": item["view"],
                "item": item["item"],
                "measure": measure,
                "value": str(value),
                "detail": json.dumps(detail, ensure_ascii=False) if detail is not None else None,
                "rt_ms": a.get("measures_ms"),
                "shown_at": pres.shown_at,
                "submitted_at": now,
            }

        video = a["video"]
        if video["status"] == "failed":
            if any(a.get(k) is not None for k in ("ist", "godspeed", "why")):
                raise StudyError(422, "an item whose video failed takes no measures: send only video")
            return [row("video", "failed", {"error": video.get("error"), "attempts": video.get("attempts")})]
        if a.get("ist") is None or a.get("godspeed") is None or a.get("why") is None:
            raise StudyError(422, "an item whose video ended needs ist, godspeed and why")
        ist, lo, hi = a["ist"], ins.ist["min"], ins.ist["max"]
        if not lo <= ist["handle"] <= hi:
            raise StudyError(422, f"ist.handle must be {lo} to {hi}")
        if ist.get("first_move_ms") is None:
            raise StudyError(422, "ist: the slider must be moved before submitting (first_move_ms)")
        score = ist["handle"] if layout["side"] == "mentalistic_right" else lo + hi - ist["handle"]
        rows = [
            row("video", "ended", {"play_ms": video.get("play_ms"), "attempts": video.get("attempts")}),
            row("ist", score, {"scale": "0 = mechanistic, 100 = mentalistic"}),
            row("ist_handle", ist["handle"]),
            row("ist_side", layout["side"], {"left": layout["ist_left"], "right": layout["ist_right"]}),
            row("ist_start", ins.ist["start"]),
            row("ist_first_move_ms", ist["first_move_ms"]),
        ]
        marks = a["godspeed"]
        if len(marks) != len(layout["rows"]) or not all(1 <= m <= ins.points for m in marks):
            raise StudyError(422, f"godspeed needs {len(layout['rows'])} marks, each 1 to {ins.points}")
        for shown, (r, mark) in enumerate(zip(layout["rows"], marks, strict=True)):
            if r["id"].startswith("attention."):
                expected = ins.check(r["id"].removeprefix("attention.")).expected
                rows.append(row(r["id"], mark, {"expected": expected, "passed": mark == expected, "shown": shown}))
            else:
                value = ins.points + 1 - mark if r["reversed"] else mark
                rows.append(row(f"godspeed.{r['id']}", value, {"shown": shown, "reversed": r["reversed"], "raw": mark}))
        if len(a["why"]) > ins.why_max_chars:
            raise StudyError(422, f"why: at most {ins.why_max_chars} characters")
        rows.append(row("why", a["why"]))
        return rows

    def debrief(self, token: str, comments: str = "") -> dict[str, Any]:
        """Finish: the attention result, a completion code, status completed."""
        now = self.clock()
        with self.db.transaction() as s:
            p = self._participant(s, token)
            if p.stage == "debrief":
                passed = score_attention(s, p)
                p.comments = comments
                p.completion_code = self.sset.setting("completion_code") or secrets.token_hex(4).upper()
                p.stage, p.status, p.finished_at = "complete", "completed", now
                log_event(s, "completed", p.id, attention=f"{sum(passed)}/{len(passed)}")
            elif p.stage != "complete":
                raise StudyError(409, "the study is not finished yet; fetch the state and go on")
            self._touch(p, now)
            return self._state(s, p, token, now)

    def log(self, token: str, kind: str, position: int | None, detail: str) -> None:
        """A client-side happening (a video that failed to load, a stall): appended to the log."""
        if kind not in EVENT_KINDS:
            raise StudyError(422, f"kind must be one of {', '.join(EVENT_KINDS)}")
        with self.db.transaction() as s:
            p = self._participant(s, token, lock=False)
            n = s.scalar(select(func.count()).select_from(Event).where(Event.participant_id == p.id))
            if (n or 0) >= MAX_EVENTS:
                raise StudyError(429, "too many events for this session")
            log_event(s, kind, p.id, position=position, detail=detail)

    def media(self, token: str, position: int, kind: str) -> str:
        """The set's relative path of a medium the participant may load now (their current or a past item)."""
        with self.db.transaction() as s:
            p = self._participant(s, token, lock=False)
            order = p.order
            if (
                not 0 <= position < len(order)
                or position > p.position
                or (position == p.position and p.stage != "item")
            ):
                raise StudyError(404, "no such medium for this session")
            it = order[position]
            if kind == "video":
                return it["item"]
            if kind == "subtitles" and it["condition"] != "bare":
                sub = next(x for x in self.sset.lists[p.list_id] if x.position == it["position"]).subtitles
                if sub:
                    return sub
            raise StudyError(404, "no such medium for this session")

    def _state(self, s: Session, p: Participant, token: str, now: dt.datetime) -> dict[str, Any]:
        pages = self.ins.pages
        state: dict[str, Any] = {
            "participant": p.id,
            "stage": p.stage,
            "position": p.position,
            "total": len(p.order),
            "title": pages["title"],
        }
        if p.stage in ("consent", "instructions", "debrief", "declined"):
            state["text"] = pages[p.stage]
        if p.stage == "consent":
            state["agree"] = pages["consent_agree"]
        elif p.stage == "item":
            state["item"] = self._item_view(s, p, token, now)
        elif p.stage in ("complete", "declined"):
            code = p.completion_code if p.stage == "complete" else self.sset.setting("screened_out_code")
            url = self.sset.setting("completion_url" if p.stage == "complete" else "screened_out_url")
            state["completion_code"] = code
            state["redirect_url"] = url.replace("{code}", code or "") if isinstance(url, str) else None
        return state

    def layout(self, p: Participant, position: int) -> dict[str, Any]:
        """The item's layout for this participant: the seeded draw plus the IST sentences of its task."""
        item = p.order[position]
        lay = self.ins.layout(p.seed, position, p.attention_positions)
        ment, mech = self.sset.ist_sentences(item["task"]) or (self.ins.ist["mentalistic"], self.ins.ist["mechanistic"])
        left, right = (ment, mech) if lay["side"] == "mentalistic_left" else (mech, ment)
        return lay | {"ist_left": left, "ist_right": right}

    def _item_view(self, s: Session, p: Participant, token: str, now: dt.datetime) -> dict[str, Any]:
        pos = p.position
        pres = s.get(Presentation, (p.id, pos))
        if pres is None:
            pres = Presentation(
                participant_id=p.id, position=pos, shown_at=now, layout_json=json.dumps(self.layout(p, pos))
            )
            s.add(pres)
            log_event(s, "item_shown", p.id, position=pos)
        lay, ist = json.loads(pres.layout_json), self.ins.ist
        base = f"/api/p/{token}/media/{pos}"
        return {
            "video": f"{base}/video",
            "subtitles": f"{base}/subtitles" if p.order[pos]["condition"] != "bare" else None,
            "video_failed": self.ins.pages["video_failed"],
            "ist": {"prompt": ist["prompt"], "left": lay["ist_left"], "right": lay["ist_right"]}
            | {k: ist[k] for k in ("min", "max", "start")},
            "godspeed": {
                "prompt": self.ins.godspeed_prompt,
                "points": self.ins.points,
                "rows": [{"left": r["left"], "right": r["right"]} for r in lay["rows"]],
            },
            "why": {"prompt": self.ins.why_prompt, "max_chars": self.ins.why_max_chars},
        }
