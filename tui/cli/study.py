"""``mentalist study``: run a rating study on a stimulus set.

``serve`` (the study server), ``simulate`` (simulated participants over HTTP), ``export`` (the
data), ``report`` (the analysis) and ``lab`` (a participant chats live with the robot). Another
module's command joins the group with one line in ``tui/cli/__init__.py``:
``study.add_command(command)``.
"""

from __future__ import annotations

import argparse
import asyncio
import secrets
import socket
import statistics
from pathlib import Path
from typing import Any

import rich_click as click

from tui.cli.errors import UsageError
from tui.cli.options import json_option, language_option, llm_option, world_option
from tui.cli.output import emit


class EffectType(click.ParamType):
    """``FRAME=DELTA``: shift that frame's slider ratings by DELTA points, as ``(frame, delta)``."""

    name = "FRAME=DELTA"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> tuple[str, float]:
        from core.language.types import Frame

        if isinstance(value, tuple):
            return value
        frame, sep, delta = str(value).partition("=")
        try:
            if sep:
                return Frame.parse(frame.strip()).value, float(delta)
        except ValueError:
            pass
        raise UsageError(f"--effect {value!r}: give FRAME=DELTA, e.g. intentional=20")


@click.group("study")
def study() -> None:
    """Run a rating study on a stimulus set: serve, simulate, export."""


@study.command("serve")
@click.argument(
    "stimuli", type=click.Path(path_type=Path), help="a built stimulus set (manifest.json, lists.csv, videos)"
)
@click.option("--db", default="sqlite:///study.db", help="SQLAlchemy URL (default sqlite:///study.db)")
@click.option("--host", default="127.0.0.1", show_default=True)
@click.option("--port", type=click.IntRange(1, 65535), default=8765, show_default=True)
@click.option("--token", help="the researcher's Bearer token (default: generated and printed)")
@click.option(
    "--instruments",
    type=click.Path(dir_okay=False, path_type=Path),
    help="an instruments .toml (default: instruments/default.toml)",
)
def serve(stimuli: Path, db: str, host: str, port: int, token: str | None, instruments: Path | None) -> int:
    """The study server: participants' pages, the JSON API, the researcher view (until interrupted)."""
    import uvicorn

    from core.study.db import Database, DatabaseError
    from core.study.flow import Study
    from core.study.instruments import load_instruments
    from core.study.stimulus_set import load_stimulus_set
    from web.app import create_app

    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except OSError as exc:
            raise UsageError(f"--host {host} --port {port}: cannot listen there ({exc.strerror})") from None
    # A set or instruments that cannot be used is a usage error (tui.cli's root); the database is
    # opened after them (a SQLite URL makes its file), and its error names the option it came from.
    sset, ins = load_stimulus_set(stimuli), load_instruments(instruments)
    if sset.freeze is not None:  # before the database: a refused study leaves no database file behind
        from core.study.freeze import verify_instruments
        from core.study.instruments import load_for_language

        for lang in sset.languages:  # each language's instruments (default.it.toml beside default.toml)
            verify_instruments(load_for_language(ins, lang).source, sset.freeze, sset.root, lang)
    try:
        database = Database(db)
    except DatabaseError as exc:
        raise UsageError(f"--db: {exc}") from None
    running = Study(sset, ins, database)
    token = token or _study_token() or secrets.token_urlsafe(18)
    base = f"http://{host}:{port}"
    print(f"study {running.sset.name!r}: {len(running.sset.list_ids)} lists, database {running.db.engine.url!r}")
    print(f"participants: {base}/  (Prolific: {base}/?PROLIFIC_PID={{{{%PROLIFIC_PID%}}}}&STUDY_ID=...&SESSION_ID=...)")
    print(f"researcher:   {base}/researcher/   token: {token}", flush=True)
    # uvicorn picks httptools and uvloop (dependencies) by itself; no Server header: nothing to say who serves.
    uvicorn.run(
        create_app(running, token),
        host=host,
        port=port,
        log_level="warning",
        access_log=False,
        server_header=False,
    )
    running.db.close()
    return 0


@study.command("freeze")
@click.argument("stimuli", type=click.Path(path_type=Path), help="a built stimulus set (manifest.json, lists.csv)")
@click.option(
    "--analysis",
    type=click.Path(dir_okay=False, path_type=Path),
    help="the analysis settings .toml (default: studies/analysis.toml)",
)
@click.option(
    "--instruments",
    type=click.Path(dir_okay=False, path_type=Path),
    help="the instruments .toml the study will be served with (default: instruments/default.toml)",
)
@json_option(help="print what was frozen as one JSON document")
def freeze(stimuli: Path, analysis: Path | None, instruments: Path | None, as_json: bool) -> int:
    """Freeze the design: the set's, the instruments' and the analysis settings' sha256 into SET/freeze.json.

    study serve then refuses the set if any of its files or the instruments changed.
    """
    from core.study.freeze import freeze as freeze_design

    done = freeze_design(stimuli, analysis=analysis, instruments=instruments)  # a MentalistError: usage error
    if as_json:
        emit(done, indent=2, ensure_ascii=False)
        return 0
    print(f"frozen: {done['freeze']} (sha256 {done['sha256']}, {done['frozen_at']})")
    print(f"  set          manifest.json {done['set']['manifest_sha256']} and {done['set']['files']} files")
    print(f"  instruments  {done['instruments']['file']} {done['instruments']['sha256']}")
    print(f"  analysis     {done['analysis']['file']} {done['analysis']['sha256']}")
    if done["replaces"]:
        print(f"  replaces the freeze {done['replaces']}")
    return 0


def _study_token() -> str | None:
    """``$MENTALIST_STUDY_TOKEN`` (read here: pydantic-settings is not loaded for the other commands)."""
    from core.settings import settings

    return settings().study_token


@study.command("simulate")
@click.argument("url", help="the server, e.g. http://127.0.0.1:8765")
@click.option("--participants", type=click.IntRange(min=1), required=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option(
    "--effect", type=EffectType(), multiple=True, help="FRAME=DELTA: shift that frame's slider ratings (repeatable)"
)
@click.option(
    "--log",
    type=click.Path(dir_okay=False, path_type=Path),
    help="append one JSON line per accepted response to this file",
)
@click.option("--token", help="the researcher token (or MENTALIST_STUDY_TOKEN)")
@click.option("--concurrency", type=click.IntRange(min=1), default=50, help="bots at a time (default 50)")
@click.option(
    "--inattentive",
    type=click.FloatRange(0, 1),
    default=0.0,
    show_default=True,
    help="the share of bots that answer every attention check wrong (to see the exclusions work)",
)
@click.option(
    "--participant-sd",
    type=click.FloatRange(min=0),
    default=0.0,
    show_default=True,
    help="SD in slider points of a random intercept per bot (drawn from the seed)",
)
@click.option(
    "--task-sd",
    type=click.FloatRange(min=0),
    default=0.0,
    show_default=True,
    help="SD in slider points of a random intercept per task, the same for every bot (drawn from the seed)",
)
@json_option()
def simulate(
    url: str,
    participants: int,
    seed: int,
    effect: tuple[tuple[str, float], ...],
    log: Path | None,
    token: str | None,
    concurrency: int,
    inattentive: float,
    participant_sd: float,
    task_sd: float,
    as_json: bool,
) -> int:
    """Simulated participants walk the whole study over HTTP."""
    import httpx

    from core.study.simulate import BotConfig, jsonl_logger
    from core.study.simulate import simulate as simulate_bots

    if not url.startswith(("http://", "https://")):
        raise UsageError(f"URL {url!r}: give the server's address, e.g. http://127.0.0.1:8765")
    token = token or _study_token()
    if not token:
        raise UsageError("bots read their condition from the researcher API: give --token (printed by `study serve`)")
    config = BotConfig(seed=seed, effects=dict(effect), researcher_token=token, inattentive=inattentive,
                       participant_sd=participant_sd, task_sd=task_sd)  # fmt: skip
    close = None
    if log:
        try:
            config.on_accepted, close = jsonl_logger(log)
        except OSError as exc:
            raise UsageError(f"--log {log}: cannot write it ({exc.strerror})") from None

    async def go() -> list:
        async with httpx.AsyncClient(base_url=url.rstrip("/"), timeout=30) as client:
            return await simulate_bots(client, participants, config, concurrency=concurrency)

    try:
        results = asyncio.run(go())  # a BotError is a usage error (tui.cli's root)
    finally:
        if close:
            close()
    latencies = sorted(x for r in results for x in r.submit_latencies_ms)
    summary = {
        "participants": len(results),
        "completed": sum(1 for r in results if r.completion_code),
        "responses": len(latencies),
        "retries": sum(r.retries for r in results),
        "lists": {lid: sum(1 for r in results if r.list_id == lid) for lid in sorted({r.list_id for r in results})},
        "submit_ms_median": round(statistics.median(latencies), 2) if latencies else None,
        "submit_ms_p95": round(latencies[int(0.95 * (len(latencies) - 1))], 2) if latencies else None,
    }
    if as_json:
        emit(summary, indent=2)
    else:
        print(
            f"{summary['completed']}/{summary['participants']} bots completed, {summary['responses']} responses, "
            f"{summary['retries']} retries; lists {summary['lists']}; submission median "
            f"{summary['submit_ms_median']} ms, p95 {summary['submit_ms_p95']} ms"
        )
    return 0 if summary["completed"] == summary["participants"] else 1


@study.command("export")
@click.option("--db", required=True, help="the study's database URL")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True, help="output folder")
@click.option("--raw-ids", is_flag=True, help="keep PROLIFIC_PID and the like unhashed")
@click.option(
    "--format",
    "layout",
    type=click.Choice(["mentalist", "psych-ds"]),
    default="mentalist",
    show_default=True,
    help="mentalist: the four files below; psych-ds: a Psych-DS dataset (data/, dataset_description.json)",
)
def export(db: str, out: Path, raw_ids: bool, layout: str) -> int:
    """responses.csv (long), participants.csv, codebook.json, events.jsonl; or a Psych-DS dataset."""
    from core.study.export import export as export_study

    result = export_study(db, out, raw_ids=raw_ids, format=layout)  # a DatabaseError or an ExportError: usage error
    print(f"{result['out']}: {result['responses']} response rows, {result['participants']} participants")
    if result.get("missing"):
        print(
            f"psych-ds metadata: the study file gave no {', '.join(result['missing'])} (a description is "
            "written from the data; a missing author or license is left out): give description, authors and "
            "license in the study file before the study is first served"
        )
    return 0


@study.command("report")
@click.option("--db", required=True, help="the study database URL")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True, help="output folder")
@click.option(
    "--analysis",
    "analysis_file",
    type=click.Path(path_type=Path),
    help="analysis settings .toml: model, exclusions, alpha, equivalence bounds (default: a frozen design's own, "
    "else studies/analysis.toml)",
)
@json_option(help="print report.json instead of a summary")
def report(db: str, out: Path, analysis_file: Path | None, as_json: bool) -> int:
    """From a study database to report.md, report.json and plots."""
    from core.formats.analysis import load_analysis
    from core.study.report import open_database, summary, write_report

    load_analysis(analysis_file)  # a file that cannot be used is refused before the database is opened
    database = open_database(db)  # a ReportError is a usage error (tui.cli's root)
    try:
        written = write_report(database, out, analysis_file)
    finally:
        database.close()
    if as_json:
        emit(written, indent=2, ensure_ascii=False)
    else:
        for line in summary(written):
            print(line)
        print(f"report: {out / 'report.md'} (and report.json, {len(written['plots'])} plots)")
    return 0


@study.command("lab")
@click.option("--db", required=True, help="the study database URL (sqlite:///study.db, postgresql://...)")
@click.option("--participant", required=True, help="the participant's pseudonymous id (letters, digits, - _)")
@world_option()
@llm_option()
@click.option(
    "--recordings",
    type=click.Path(file_okay=False, path_type=Path),
    default="recordings",
    show_default=True,
    help="folder for the session recordings",
)
@click.option(
    "--minutes",
    type=click.FloatRange(min=0, min_open=True),
    help="minutes of live chat before the questionnaire (default: settings)",
)
@click.option(
    "--instruments",
    type=click.Path(dir_okay=False, path_type=Path),
    help="an instruments .toml (default: instruments/default.toml)",
)
@click.option(
    "--settings",
    type=click.Path(dir_okay=False, path_type=Path),
    help="a lab settings .toml (default: studies/lab.toml)",
)
@click.option("--seed", type=int, default=0, help="the study seed: frame-assignment ties, layouts, the sim")
@language_option("the participant's language (en, it): the robot's phrasings and the questionnaire's texts")
def lab(**options: Any) -> int:
    """A participant chats live with the robot in an assigned frame, then answers."""
    from tui.lab.run import run_lab

    return run_lab(argparse.Namespace(**options))  # a LabError and the like are usage errors (tui.cli's root)


@study.command("import-jspsych")
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False, exists=True, path_type=Path))
@click.option("--db", required=True, help="the study database URL (sqlite:///study.db, postgresql://...)")
@click.option(
    "--stimuli",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="the stimulus set the experiment was written from",
)
@click.option(
    "--instruments",
    type=click.Path(dir_okay=False, path_type=Path),
    help="the instruments .toml the experiment was written with (default: instruments/default.toml)",
)
@json_option()
def import_jspsych(files: tuple[Path, ...], db: str, stimuli: Path, instruments: Path | None, as_json: bool) -> int:
    """Load the data files of a `mentalist stimuli jspsych` experiment into the study database."""
    from core.study.db import Database
    from core.study.instruments import load_instruments
    from core.study.jspsych_import import Importer
    from core.study.stimulus_set import load_stimulus_set

    database = Database(db)  # a set, instruments, database or file that cannot be used is a usage error
    try:
        done = Importer(load_stimulus_set(stimuli), load_instruments(instruments), database).import_files(files)
    finally:
        database.close()
    if as_json:
        emit(done, indent=2)
    else:
        for row in done["imported"]:
            print(f"{row['participant']}: list {row['list_id']}, {row['items']} items, {row['status']} ({row['file']})")
        for row in done["skipped"]:
            print(f"{row['participant']}: skipped, {row['why']} ({row['file']})")
        print(f"{len(done['imported'])} imported, {len(done['skipped'])} skipped")
    return 0
