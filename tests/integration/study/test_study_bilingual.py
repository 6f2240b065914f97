"""A set of two languages, a between-participants factor (evaluation/small_study_bilingual.toml):
built by the real builder, served by ``mentalist study serve``, taken by ``study simulate``'s bots,
exported and reported by the commands.

Each task is simulated once and narrated per language: the English items say what the English-only
set's items say, byte for byte; the Italian items' subtitles show the study file's Italian text of
the user's lines. Every language has the one-language design's lists. The server puts participants
on the languages side by side and shows each the pages and measures of their list's language; the
export and the report name each participant's language.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import tomllib
from collections import Counter
from pathlib import Path

import httpx
import pytest
from playwright.sync_api import Browser

from core.formats.responses import PARTICIPANTS, RESPONSES, ParticipantRow, ResponseRow, read_rows
from core.formats.stimulus_set import LISTS, TRANSCRIPT, read_lists, read_manifest
from core.formats.transcript import read_transcript
from core.paths import source_root
from core.stimuli.study.check import check
from core.stimuli.study.lists import make_lists
from tests.support.study_build import bilingual, item_files, reference
from web.testing import Server

from .conftest import TOKEN

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("study")]

ROOT = source_root()
MENTALIST = [sys.executable, "-m", "tui.cli"]
BOTS = 4  # two per language: the languages fill side by side


@pytest.fixture(scope="module")
def built() -> Path:
    return bilingual()[0]


def mentalist(*args: str) -> str:
    """``mentalist ARGS`` as a user runs it: its stdout (a failure shows what it printed)."""
    run = subprocess.run([*MENTALIST, *args], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0 and "Traceback" not in run.stderr, (args, run.stdout[-2000:], run.stderr[-2000:])
    return run.stdout


def mentalist_json(*args: str) -> dict:
    """``mentalist ARGS --json``: its whole stdout is one JSON document."""
    return json.loads(mentalist(*args, "--json"))


def test_a_bilingual_set_has_every_item_and_list_once_per_language(built: Path) -> None:
    manifest, _ = read_manifest(built)
    assert manifest.study.languages == ["en", "it"] and manifest.study.language == "en"
    assert check(built)["ok"] and check(built)["audited"] == 8  # 2 tasks x 2 frames x 2 languages
    assert len(manifest.tasks) == 2  # simulated once each, for both languages
    for entry in manifest.items:
        task, language, condition = entry.item.split("/")
        assert entry.language == language and entry.task == task and entry.condition == condition
        assert entry.views["plan"].video == f"{task}/plan_view.mp4"  # one video per task, whatever the language
    assert Counter(e.language for e in manifest.items) == {"en": 6, "it": 6}
    rows = read_lists(built / LISTS)
    one = make_lists(["table", "cash"], manifest.study.frames, manifest.study.views, "between", manifest.study.seed)
    assert manifest.lists.languages == {"en": list(range(1, 17)), "it": list(range(17, 33))}
    for language, offset in (("en", 0), ("it", 16)):
        mine = [r for r in rows if r.language == language]
        # the full counterbalancing of the one-language design, on the language's own items
        assert [(r.list_id - offset, r.position, r.task, r.condition, r.view) for r in mine] == [
            (r.list_id, r.position, r.task, r.condition, r.view) for r in one
        ]
        assert all(r.item == f"{r.task}/{language}/{r.condition}" for r in mine)
    assert set(manifest.lists.groups) == {f"{lang}/{f}" for lang in ("en", "it") for f in manifest.study.frames}


def test_the_italian_items_show_the_users_lines_in_italian_and_the_english_ones_match_the_english_set(
    built: Path,
) -> None:
    english, _ = reference()
    for task in ("table", "cash"):
        for frame in ("intentional", "mechanistic"):
            ours, theirs = built / task / "en" / frame, english / task / frame
            for name in (TRANSCRIPT, "subtitles.vtt", "subtitles.srt"):
                assert (ours / name).read_bytes() == (theirs / name).read_bytes(), (task, frame, name)
    assert item_files(built)["table/plan_view.mp4"] == item_files(english)["table/plan_view.mp4"]
    study = tomllib.loads((ROOT / "evaluation" / "small_study_bilingual.toml").read_text(encoding="utf-8"))
    said = {s["say"]: s["it"] for t in study["task"] for s in t["steps"] if "say" in s}
    lines = read_transcript(built / "table" / "it" / "intentional" / TRANSCRIPT)
    users = [line for line in lines if line["role"] == "user"]
    assert [u["text"] for u in users] == ["Vai al tavolo della cucina", "Qual è il tuo stato?"]
    assert all(said[u["command"]] == u["text"] and u["language"] == "it" for u in users)
    srt = (built / "table" / "it" / "intentional" / "subtitles.srt").read_text(encoding="utf-8")
    assert "UTENTE: Vai al tavolo della cucina" in srt and "ROBOT: " in srt
    assert "USER:" not in srt and "Go to the kitchen table" not in srt
    assert "USER: Go to the kitchen table" in (built / "table" / "en" / "intentional" / "subtitles.srt").read_text()


def _list_of(url: str, token: str) -> str:
    """The list the server gave the participant of ``token`` (the researcher's API)."""
    pid = httpx.get(f"{url}/api/p/{token}/state").json()["participant"]
    detail = httpx.get(f"{url}/researcher/api/participants/{pid}", headers={"Authorization": f"Bearer {TOKEN}"})
    return str(detail.json()["list_id"])


def test_the_server_puts_bots_on_both_languages_and_each_sees_its_lists_language(
    built: Path, tmp_path: Path, browser: Browser
) -> None:
    db_url = f"sqlite:///{tmp_path / 'study.db'}"
    rows = read_lists(built / LISTS)
    list_language = {str(r.list_id): r.language for r in rows}
    italian_consent = tomllib.loads((ROOT / "instruments" / "default.it.toml").read_text(encoding="utf-8"))
    english_consent = tomllib.loads((ROOT / "instruments" / "default.toml").read_text(encoding="utf-8"))
    with Server(built, db_url, TOKEN) as server:
        bots = mentalist_json("study", "simulate", server.url, "--participants", str(BOTS), "--token", TOKEN,
                              "--seed", "2", "--concurrency", "1")  # fmt: skip
        assert bots["completed"] == BOTS
        assert Counter(list_language[k] for k, n in bots["lists"].items() for _ in range(n)) == {"en": 2, "it": 2}
        page = httpx.get(server.url + "/").text
        assert '"it": {' in page and '"en": {' in page  # the catalogues of both languages
        seen = []
        for _ in range(2):  # the next two arrivals: one per language again
            started = httpx.post(server.url + "/api/sessions", json={}).json()
            language = list_language[_list_of(server.url, started["token"])]
            assert started["state"]["lang"] == language
            consent = (italian_consent if language == "it" else english_consent)["pages"]["consent"]
            assert started["state"]["text"].strip() == consent.strip()
            seen.append(language)
        assert sorted(seen) == ["en", "it"]
        shown = []
        for k in range(2):  # two participants in Chromium, each asking for English in the URL: not theirs to choose
            context = browser.new_context()
            try:
                page = context.new_page()
                page.goto(f"{server.url}/?PROLIFIC_PID=bi-{k}&lang=en")
                agree = page.locator("#agree")
                agree.wait_for(timeout=30_000)
                token = page.evaluate(f"localStorage.getItem('mentalist-token:bi-{k}')")
                language = list_language[_list_of(server.url, token)]
                instruments = italian_consent if language == "it" else english_consent
                assert page.evaluate("document.documentElement.lang") == language
                assert agree.inner_text().strip() == instruments["pages"]["consent_agree"].strip()
                shown.append(language)
            finally:
                context.close()
        assert sorted(shown) == ["en", "it"]
        # the participant cannot choose: the start takes no language
        assert httpx.post(server.url + "/api/sessions", json={"lang": "it"}).status_code == 422

    export = tmp_path / "export"
    mentalist("study", "export", "--db", db_url, "--out", str(export))
    people = {p.participant: p for p in read_rows(export / PARTICIPANTS, ParticipantRow)}
    assert all(p.language == list_language[p.list_id] for p in people.values())
    responses = read_rows(export / RESPONSES, ResponseRow)
    assert responses and all(r.language == people[r.participant].language for r in responses)
    assert {r.language for r in responses} == {"en", "it"}
    assert all(r.item.split("/")[1] == r.language for r in responses)
    with open(export / "codebook.json", encoding="utf-8") as f:
        assert set(json.load(f)["languages"]) == {"en", "it"}

    report = mentalist_json("study", "report", "--db", db_url, "--out", str(tmp_path / "report"))
    per = report["counts"]["per_language"]
    assert {k: v["participants"] for k, v in per.items()} == {"en": 4, "it": 4}
    assert {k: v["by_status"].get("completed", 0) for k, v in per.items()} == {"en": 2, "it": 2}
    assert set(report["models_by_language"]) == {"en", "it"}
    assert "The frame effect in it" in (tmp_path / "report" / "report.md").read_text(encoding="utf-8")
    with open(tmp_path / "report" / "report.json", encoding="utf-8") as f:
        assert json.load(f)["counts"]["languages"] == ["en", "it"]
    with open(export / RESPONSES, newline="", encoding="utf-8") as f:
        assert "language" in next(csv.reader(f))
