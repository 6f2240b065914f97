"""The small study as a jsPsych experiment, end to end: written by the command line, served by a static
file server, one participant in headless Chromium on ``?list=1`` to the completion code (axe-core,
WCAG 2.2 AA, on the consent, the first measures, the code and the declined page), the data file
downloaded, imported into SQLite with ``study import-jspsych``, and reported by ``study report --json``.

And the small study in Italian: a keyboard-only participant with axe on every page, the page in
Italian with no English text of the pages or measures, the data imported with the Italian
instruments and exported with their language."""

from __future__ import annotations

import csv
import functools
import hashlib
import json
import re
import subprocess
import sys
import threading
import zipfile
from collections.abc import Iterator
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest
from playwright.sync_api import Browser, Page, sync_playwright
from sqlalchemy import select

from core.study.db import Database, Participant, Presentation, Response
from core.study.instruments import instruments_path, load_instruments
from core.study.stimulus_set import StimulusSet
from tests.support.a11y import audit, take_path
from tests.support.browser import CHROMIUM, CHROMIUM_ARGS

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[3]
CUES = re.compile(
    r"intentional|teleological|mechanistic|\bbare\b|\bplan\b|\bfront\b|plan_view|front_view|attention", re.I
)
SUBTITLES_SHOWN = (
    "() => { const t = document.querySelector('#video').textTracks[0];"
    " return t && t.mode === 'showing' && t.cues && t.cues.length > 0; }"
)


def mentalist(*args: str) -> subprocess.CompletedProcess[str]:
    """The command line as a user types it."""
    done = subprocess.run(
        [sys.executable, "-m", "tui.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr
    return done


class _Quiet(SimpleHTTPRequestHandler):
    def log_message(self, *args: object) -> None:
        pass


@pytest.fixture
def static_server(tmp_path: Path) -> Iterator[tuple[str, Path]]:
    """Python's http.server on 127.0.0.1 (a free port, in a thread), serving ``tmp_path/experiment``."""
    root = tmp_path / "experiment"
    root.mkdir()
    server = ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_Quiet, directory=str(root)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}", root
    finally:
        server.shutdown()
        server.server_close()


def visible(page: Page) -> str:
    return page.inner_text("body")


def rate_item(page: Page, explained: bool, index: int, total: int, checks: dict[str, int], axe: bool = False) -> int:
    """Watch the item's video to the end and answer its measures (an attention check as it asks), with
    ``axe`` auditing the item's pages; returns the rows shown."""
    page.wait_for_function(
        "(text) => document.getElementById('progress')?.textContent === text", arg=f"Video {index + 1} of {total}"
    )
    assert page.locator("#measures").is_hidden()  # nothing to answer before the video has played
    if explained:
        page.wait_for_function(SUBTITLES_SHOWN)
        assert not CUES.search(page.eval_on_selector("track", "t => t.src"))
    else:
        assert page.locator("track").count() == 0
    assert not CUES.search(page.eval_on_selector("#video", "v => v.src"))
    page.click("#play")
    page.wait_for_selector("#measures:not([hidden])", timeout=60_000)
    if axe:
        audit(page, f"measures {index}")
    ended, current, duration = page.evaluate(
        "() => { const v = document.getElementById('video'); return [v.ended, v.currentTime, v.duration]; }"
    )
    assert ended and duration > 1 and abs(current - duration) < 0.5
    assert not CUES.search(visible(page))
    assert page.locator("#submit").is_disabled()
    page.focus("#ist")
    for _ in range(12):
        page.keyboard.press("ArrowRight")
    assert page.input_value("#ist") == "62"
    rows = page.locator("table.gs tr").count()
    for i in range(rows):
        left = page.inner_text(f"table.gs tr:nth-child({i + 1}) td.l")
        page.check(f"input[name=gs{i}][value='{checks.get(left, 1 + i % 5)}']")
    assert page.locator("#submit").is_disabled()  # the free text is still empty
    page.fill("#why", f"It went where it was asked to go ({index}).")
    page.click("#submit")
    return rows


def test_a_jspsych_participant_is_imported_and_reported(
    set_dir: Path, sset: StimulusSet, static_server: tuple[str, Path], tmp_path: Path
) -> None:
    url, out = static_server
    mentalist("stimuli", "jspsych", str(set_dir), "--out", str(out), "--jatos")

    # What is served names no condition: opaque media, and the JATOS archive holds the same experiment.
    served = [p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()]
    assert not [p for p in served if CUES.search(p)], served
    (archive,) = out.glob("*.jzip")
    with zipfile.ZipFile(archive) as z:
        names = z.namelist()
        (jas_name,) = [n for n in names if n.endswith(".jas")]
        jas = json.loads(z.read(jas_name))
        folder = jas["data"]["dirName"]
        assert jas["data"]["componentList"][0]["htmlFilePath"] == "index.html"
        assert f"{folder}/lib/jspsych.js" in names and f"{folder}/study.js" in names
        assert '<script src="jatos.js"></script>' in z.read(f"{folder}/index.html").decode()
    assert "jatos.js" not in (out / "index.html").read_text()

    ins = load_instruments()
    checks = {c.prompt: c.expected for c in ins.attention}
    items = sset.lists["1"]
    assert any(it.explained for it in items) and any(not it.explained for it in items)
    requests: list[str] = []
    download, declined = tmp_path / "data.json", tmp_path / "declined.json"
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(accept_downloads=True)
            page.set_default_timeout(90_000)  # the machine may be busy: a slow step is not a failure
            page.on("request", lambda r: requests.append(r.url))
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(f"{url}/?list=1&PROLIFIC_PID=jspsych1&STUDY_ID=s1&SESSION_ID=x1")
            page.wait_for_selector("#agree")
            assert page.evaluate("document.documentElement.lang") == "en"
            audit(page, "consent")
            page.click("#agree")
            page.click("#continue")
            rows = [rate_item(page, it.explained, i, len(items), checks, axe=i == 0) for i, it in enumerate(items)]
            page.wait_for_selector("#comments")
            assert not CUES.search(visible(page))
            page.fill("#comments", "Thank you.")
            page.click("#finish")
            code = page.inner_text("#code")
            audit(page, "completion code")
            assert re.fullmatch(r"[0-9A-F]{8}", code)  # the small study gives no code: one per participant
            assert page.get_attribute("#redirect", "href") == f"https://app.prolific.com/submissions/complete?cc={code}"
            assert not CUES.search(visible(page))
            with page.expect_download() as got:
                page.click("#download")
            got.value.save_as(download)
            # one who declines: the declined page, and their data too
            other = browser.new_page(accept_downloads=True)
            other.set_default_timeout(90_000)
            other.on("request", lambda r: requests.append(r.url))
            other.on("pageerror", lambda e: errors.append(str(e)))
            other.goto(f"{url}/?list=2&PROLIFIC_PID=jspsych2")
            other.click("#decline")
            other.wait_for_selector("#download")
            audit(other, "declined")
            assert visible(other).count(ins.pages["declined"]) == 1 and other.locator("#code").count() == 0
            with other.expect_download() as got:
                other.click("#download")
            got.value.save_as(declined)
            assert not errors, errors
        finally:
            browser.close()
    assert requests and all(u.startswith(url + "/") for u in requests), [u for u in requests if url not in u]

    records = json.loads(download.read_text())
    item_records = [r for r in records if r.get("mentalist") == "item"]
    assert [(r["list_id"], r["position"], r["item"]) for r in item_records] == [
        ("1", it.position, it.item) for it in items
    ]
    db_url = f"sqlite:///{tmp_path / 'study.db'}"
    done = json.loads(
        mentalist("study", "import-jspsych", str(download), "--db", db_url, "--stimuli", str(set_dir), "--json").stdout
    )
    (row,) = done["imported"]
    pid = row["participant"]
    assert row["status"] == "completed" and row["items"] == len(items)
    files = (str(download), str(declined))
    again = json.loads(
        mentalist("study", "import-jspsych", *files, "--db", db_url, "--stimuli", str(set_dir), "--json").stdout
    )
    assert [r["participant"] for r in again["skipped"]] == [pid]  # imported once only
    assert [(r["list_id"], r["items"], r["status"]) for r in again["imported"]] == [("2", 0, "declined")]

    # data that do not fit the seed they name (here: another seed) are refused, naming the participant
    tampered = tmp_path / "tampered.json"
    tampered.write_text(json.dumps([r | {"participant": "f" * 32, "seed": r["seed"] + 1} for r in records]))
    more = ("--stimuli", str(set_dir))
    refused = subprocess.run(
        [sys.executable, "-m", "tui.cli", "study", "import-jspsych", str(tampered), "--db", db_url, *more],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert refused.returncode == 2 and "f" * 32 in refused.stderr, refused.stderr

    db = Database(db_url)
    with db.session() as s:
        p = s.get(Participant, pid)
        responses = s.scalars(select(Response).where(Response.participant_id == pid)).all()
        shown = s.scalars(select(Presentation).where(Presentation.participant_id == pid)).all()
    db.close()
    assert p.status == "completed" and p.list_id == "1" and p.completion_code == code and p.prolific_pid == "jspsych1"
    assert p.comments == "Thank you." and len(shown) == len(items)
    for index, it in enumerate(items):
        got = {r.measure: r for r in responses if r.position == index}
        assert {(r.task, r.condition, r.view, r.item) for r in got.values()} == {
            (it.task, it.condition, it.view, it.item)
        }
        assert got["video"].value == "ended" and got["ist_handle"].value == "62" and got["ist_start"].value == "50"
        assert got["ist"].value == ("62" if got["ist_side"].value == "mentalistic_right" else "38")
        assert got["why"].value == f"It went where it was asked to go ({index})."
        assert sum(1 for m in got if m.startswith(("godspeed.", "attention."))) == rows[index]
        assert sum(1 for m in got if m.startswith("godspeed.")) == len(ins.godspeed)

    report = json.loads(
        mentalist("study", "report", "--db", db_url, "--out", str(tmp_path / "report"), "--json").stdout
    )
    counts = report["counts"]
    assert counts["participants"] == 2 and counts["by_status"] == {"completed": 1, "declined": 1}
    assert counts["per_list"] == {"1": {"completed": 1}, "2": {"declined": 1}}
    assert p.attention_passed is not False  # answered as each check asked
    assert counts["analysed"] == {"participants": 1, "ratings": len(items)}


@pytest.fixture(scope="module")
def italian_set_dir() -> Path:
    from tests.integration.study.test_study_italian import STUDY_IT
    from tests.support.study_build import SEGMENT, built_set

    return built_set(STUDY_IT, workers=2, segment_frames=SEGMENT)[0]


def test_an_italian_keyboard_only_participant_sees_italian_pages_with_no_axe_violation(
    browser: Browser, italian_set_dir: Path, static_server: tuple[str, Path], tmp_path: Path
) -> None:
    from core.study.export import export
    from core.study.jspsych_import import Importer
    from core.study.stimulus_set import load_stimulus_set
    from tests.integration.study.test_study_italian import english_texts
    from web.catalogue import catalogue

    url, out = static_server
    mentalist("stimuli", "jspsych", str(italian_set_dir), "--out", str(out))
    assert '<html lang="it">' in (out / "index.html").read_text(encoding="utf-8")
    # every word of the scripts is the study's: no English text of the catalogue in them, none in the study
    scripts = "".join(
        (out / name).read_text(encoding="utf-8") for name in ("experiment.js", "plugin-mentalist-item.js")
    )
    parts = {part.strip(" .,:;…") for v in catalogue("en").values() for part in re.split(r"\{\w+\}", v)}
    own = [p for p in parts if len(p) > 3 and re.search(rf"(?<!\w){re.escape(p)}(?!\w)", scripts)]
    assert not own, own
    english = english_texts()
    study_js = (out / "study.js").read_text(encoding="utf-8")
    written = [t for t in english if re.search(rf"(?<!\w){re.escape(t)}(?!\w)", study_js)]
    assert not written, written
    context = browser.new_context(viewport={"width": 390, "height": 844}, device_scale_factor=3, accept_downloads=True)
    try:
        page = context.new_page()
        page.set_default_timeout(90_000)  # a busy machine is slow, not wrong
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        texts = take_path(page, url, "jspsych-it")
        assert page.evaluate("document.documentElement.lang") == "it"
        with page.expect_download() as got:
            page.click("#download")
        got.value.save_as(tmp_path / "data.json")
        assert not errors, errors
    finally:
        context.close()
    shown = "\n".join(texts)
    ui, ins = catalogue("it"), load_instruments(instruments_path(None, "it"))
    for text in (ins.pages["title"], ins.pages["consent_agree"], ins.godspeed_prompt, ui["code"], ui["download"]):
        assert text in shown, text
    on_screen = [t for t in english if re.search(rf"(?<!\w){re.escape(t)}(?!\w)", shown)]
    assert not on_screen, on_screen
    # the data, imported with the Italian instruments (beside the default ones), exported as Italian
    db_url = f"sqlite:///{tmp_path / 'study.db'}"
    db = Database(db_url)
    try:
        done = Importer(load_stimulus_set(italian_set_dir), load_instruments(), db).import_files(
            [tmp_path / "data.json"]
        )
    finally:
        db.close()
    assert [r["status"] for r in done["imported"]] == ["completed"]
    export(db_url, tmp_path / "export")
    with open(tmp_path / "export" / "responses.csv", newline="", encoding="utf-8") as f:
        assert {row["language"] for row in csv.DictReader(f)} == {"it"}


@pytest.fixture(scope="module")
def bilingual_set_dir() -> Path:
    from tests.support.study_build import bilingual

    return bilingual()[0]


def test_a_bilingual_set_shows_each_list_in_its_language(
    browser: Browser, bilingual_set_dir: Path, static_server: tuple[str, Path], tmp_path: Path
) -> None:
    """A set of English and Italian lists: each list's page in its language; an unknown list says so."""
    from core.study.jspsych import list_languages
    from core.study.stimulus_set import load_stimulus_set
    from web.catalogue import catalogue

    set_dir = bilingual_set_dir
    url, out = static_server
    mentalist("stimuli", "jspsych", str(set_dir), "--out", str(out))
    sset = load_stimulus_set(set_dir)
    languages = list_languages(sset)
    assert languages == {lid: items[0].language for lid, items in sset.lists.items()}  # lists.csv's
    study = json.loads((out / "study.js").read_text(encoding="utf-8").split(" = ", 1)[1].rstrip().rstrip(";"))
    assert study["list_languages"] == languages and sorted(study["languages"]) == ["en", "it"]
    for lang, part in study["languages"].items():  # each language's page words and instruments
        source = instruments_path(None, lang)
        assert part["ui"] == catalogue(lang) and part["pages"] == load_instruments(source).pages
        assert part["instruments_sha256"] == hashlib.sha256(source.read_bytes()).hexdigest()
    first = {lang: next(lid for lid, ll in languages.items() if ll == lang) for lang in ("en", "it")}
    page = browser.new_page()
    try:
        page.set_default_timeout(90_000)
        for lang, list_id in first.items():
            page.goto(f"{url}/?list={list_id}")
            page.wait_for_selector("#agree")
            consent = load_instruments(instruments_path(None, lang)).pages["consent"]
            assert page.evaluate("document.documentElement.lang") == lang
            assert " ".join(consent.split()) in " ".join(page.inner_text("body").split())
            assert page.inner_text("#decline") == catalogue(lang)["decline"]
        page.goto(f"{url}/?list=no-such-list")
        page.wait_for_selector("[role=alert]")
        assert page.inner_text("[role=alert]") == catalogue("en")["no_list"]
    finally:
        page.close()
