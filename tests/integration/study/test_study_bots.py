"""Bots drive whole studies through the real app (httpx on the ASGI app): balanced lists, nothing lost."""

from __future__ import annotations

from collections import Counter

import httpx
from sqlalchemy import select

from core.study.db import Participant, Response
from core.study.simulate import WHY_ANSWERS, BotConfig, simulate

from .conftest import TOKEN


def client(app) -> httpx.AsyncClient:
    return httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://study")


async def test_bots_complete_a_study_with_balanced_lists_and_every_answer_stored(app, study):
    accepted: list[dict] = []
    config = BotConfig(seed=3, researcher_token=TOKEN, on_accepted=accepted.append)
    async with client(app) as c:
        results = await simulate(c, 9, config, concurrency=5)
    assert all(r.completion_code for r in results)
    fill = Counter(r.list_id for r in results)
    assert sorted(fill.values()) == [3, 3, 3], fill
    with study.db.session() as s:
        rows = s.scalars(select(Response)).all()
        people = s.scalars(select(Participant)).all()
    assert {p.status for p in people} == {"completed"} and all(p.attention_passed for p in people)
    stored = {(r.participant_id, r.position) for r in rows if r.measure == "ist"}
    assert len(accepted) == 9 * 4
    for a in accepted:
        assert (a["participant"], a["position"] - 1) in stored
    assert {r.value for r in rows if r.measure == "why"} <= set(WHY_ANSWERS)
    # the condition the log names is the one stored, and matches lists.csv
    by_key = {(r.participant_id, r.position): r for r in rows if r.measure == "ist"}
    for a in accepted:
        r = by_key[(a["participant"], a["position"] - 1)]
        assert (r.task, r.condition, r.view, r.item) == (a["task"], a["condition"], a["view"], a["item"])
