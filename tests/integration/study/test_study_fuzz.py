"""Fuzz the study API: from its own OpenAPI schema (schemathesis) and with hypothesis bodies. Never a 5xx."""

from __future__ import annotations

import asyncio
import json

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from schemathesis.checks import not_a_server_error

from core.study.db import Database
from core.study.flow import Study
from core.study.instruments import load_instruments
from web.app import create_app

from .conftest import TOKEN

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("study-fuzz")]


@pytest.fixture(scope="module")
def fuzz_study(sset, tmp_path_factory):
    db = Database(f"sqlite:///{tmp_path_factory.mktemp('fuzz') / 'study.db'}")
    study = Study(sset, load_instruments(), db)
    yield study
    db.close()


@pytest.fixture(scope="module")
def fuzz_app(fuzz_study):
    return create_app(fuzz_study, TOKEN)


@pytest.fixture(scope="module")
def live_token(fuzz_study):
    """A participant on the items, so that fuzzed requests reach the deep paths, not only 404s."""
    token, _ = fuzz_study.start(prolific_pid="fuzz")
    fuzz_study.consent(token, True)
    fuzz_study.instructions_done(token)
    fuzz_study.state(token)
    return token


@pytest.fixture(scope="module")
def api_schema(fuzz_app):
    return schemathesis.openapi.from_asgi("/openapi.json", fuzz_app)


schema = schemathesis.pytest.from_fixture("api_schema")


@schema.parametrize()
@settings(max_examples=10, deadline=None, suppress_health_check=list(HealthCheck))
def test_no_5xx_from_the_openapi_schema(case, live_token):
    if "token" in (case.path_parameters or {}) and hash(json.dumps(case.body, default=str)) % 2:
        case.path_parameters["token"] = live_token  # half the cases on a live session
    case.headers = {**(case.headers or {}), "authorization": f"Bearer {TOKEN}"}
    case.call_and_validate(checks=[not_a_server_error])


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False, allow_infinity=False) | st.text(),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=12), children, max_size=4),
    max_leaves=12,
)
answer_like = st.fixed_dictionaries(
    {},
    optional={
        "video": st.fixed_dictionaries(
            {"status": st.sampled_from(["ended", "failed", "x"])}, optional={"error": st.text()}
        ),
        "ist": st.fixed_dictionaries(
            {"handle": st.integers(-5, 1005)}, optional={"first_move_ms": st.integers(-1, 10**10)}
        ),
        "godspeed": st.lists(st.integers(-1, 10), max_size=30),
        "why": st.text(),
        "measures_ms": st.integers(-1, 10**12),
    },
)


@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    body=answer_like | json_values,
    position=st.integers(0, 5),
    path=st.sampled_from(["items", "events", "consent", "debrief"]),
)
def test_no_5xx_for_any_json_body(fuzz_app, live_token, body, position, path):
    url = f"/api/p/{live_token}/{path}" + (f"/{position}" if path == "items" else "")

    async def go() -> int:
        async with httpx.AsyncClient(transport=httpx.ASGITransport(app=fuzz_app), base_url="http://study") as c:
            return (await c.post(url, json=body)).status_code

    status = asyncio.run(go())
    assert status < 500, (url, body)


@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    raw=st.binary(max_size=300),
    ctype=st.sampled_from(["application/json", "text/plain", "application/x-www-form-urlencoded"]),
)
def test_no_5xx_for_any_bytes(fuzz_app, live_token, raw, ctype):
    async def go() -> list[int]:
        async with httpx.AsyncClient(transport=httpx.ASGITransport(app=fuzz_app), base_url="http://study") as c:
            out = []
            for url in ("/api/sessions", f"/api/p/{live_token}/items/0", f"/api/p/{live_token}/debrief"):
                out.append((await c.post(url, content=raw, headers={"content-type": ctype})).status_code)
            return out

    assert all(s < 500 for s in asyncio.run(go()))
