"""``mentalist study serve|simulate|export``: the study server, simulated participants, the data export.

:func:`register` adds the ``study`` command and returns its subparsers, so that other study
commands (``study lab``, ``study report``) can be added beside these.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import secrets
import socket
import statistics
import sys
from pathlib import Path
from typing import Any


class StudyUsageError(Exception):
    """Bad arguments or input to a study command: one line on stderr, exit status 2."""


def _usage(message: str) -> Exception:
    return StudyUsageError(message)


def _guarded(command: Any) -> Any:
    # Printed here rather than by tui.cli's handler, so these commands behave the same however
    # the CLI module was started (`mentalist` or `python -m tui.cli`).
    def run(args: argparse.Namespace) -> int:
        try:
            return command(args)
        except StudyUsageError as exc:
            print(f"mentalist: {exc}", file=sys.stderr)
            return 2

    return run


def _open_study(args: argparse.Namespace) -> Any:
    from core.study.db import Database, DatabaseError
    from core.study.flow import Study
    from core.study.instruments import InstrumentsError, load_instruments
    from core.study.stimulus_set import StimulusSetError, load_stimulus_set

    try:
        sset = load_stimulus_set(Path(args.stimuli))
        instruments = load_instruments(args.instruments)
        db = Database(args.db)
        return Study(sset, instruments, db)
    except (StimulusSetError, InstrumentsError, DatabaseError) as exc:
        raise _usage(str(exc)) from None


def cmd_serve(args: argparse.Namespace) -> int:
    """Serve the study on uvicorn until interrupted."""
    import uvicorn

    from web.app import create_app

    if not 0 < args.port < 65536:
        raise _usage(f"--port {args.port}: give 1 to 65535")
    with socket.socket(socket.AF_INET6 if ":" in args.host else socket.AF_INET) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((args.host, args.port))
        except OSError as exc:
            raise _usage(f"--host {args.host} --port {args.port}: cannot listen there ({exc.strerror})") from None
    study = _open_study(args)
    token = args.token or os.environ.get("MENTALIST_STUDY_TOKEN") or secrets.token_urlsafe(18)
    base = f"http://{args.host}:{args.port}"
    print(f"study {study.sset.name!r}: {len(study.sset.list_ids)} lists, database {study.db.engine.url!r}")
    print(f"participants: {base}/  (Prolific: {base}/?PROLIFIC_PID={{{{%PROLIFIC_PID%}}}}&STUDY_ID=...&SESSION_ID=...)")
    print(f"researcher:   {base}/researcher/   token: {token}", flush=True)
    # uvicorn picks httptools and uvloop (dependencies) by itself; no Server header: nothing to say who serves.
    uvicorn.run(
        create_app(study, token),
        host=args.host,
        port=args.port,
        log_level="warning",
        access_log=False,
        server_header=False,
    )
    study.db.close()
    return 0


def _effects(values: list[str]) -> dict[str, float]:
    from core.language.types import Frame

    effects: dict[str, float] = {}
    for text in values:
        frame, sep, delta = text.partition("=")
        try:
            effects[Frame.parse(frame.strip()).value] = float(delta)
        except ValueError:
            raise _usage(f"--effect {text!r}: give FRAME=DELTA, e.g. intentional=20") from None
        if not sep:
            raise _usage(f"--effect {text!r}: give FRAME=DELTA, e.g. intentional=20")
    return effects


def cmd_simulate(args: argparse.Namespace) -> int:
    """Run simulated participants against a running server and print what they did."""
    import httpx

    from core.study.simulate import BotConfig, BotError, jsonl_logger, simulate

    if not args.url.startswith(("http://", "https://")):
        raise _usage(f"URL {args.url!r}: give the server's address, e.g. http://127.0.0.1:8765")
    if args.participants < 1 or args.concurrency < 1:
        raise _usage("--participants and --concurrency must be at least 1")
    token = args.token or os.environ.get("MENTALIST_STUDY_TOKEN")
    if not token:
        raise _usage("bots read their condition from the researcher API: give --token (printed by `study serve`)")
    config = BotConfig(seed=args.seed, effects=_effects(args.effect or []), researcher_token=token)
    close = None
    if args.log:
        try:
            config.on_accepted, close = jsonl_logger(args.log)
        except OSError as exc:
            raise _usage(f"--log {args.log}: cannot write it ({exc.strerror})") from None

    async def go() -> list:
        async with httpx.AsyncClient(base_url=args.url.rstrip("/"), timeout=30) as client:
            return await simulate(client, args.participants, config, concurrency=args.concurrency)

    try:
        results = asyncio.run(go())
    except BotError as exc:
        raise _usage(str(exc)) from None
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
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(
            f"{summary['completed']}/{summary['participants']} bots completed, {summary['responses']} responses, "
            f"{summary['retries']} retries; lists {summary['lists']}; submission median "
            f"{summary['submit_ms_median']} ms, p95 {summary['submit_ms_p95']} ms"
        )
    return 0 if summary["completed"] == summary["participants"] else 1


def cmd_export(args: argparse.Namespace) -> int:
    from core.study.db import DatabaseError
    from core.study.export import ExportError, export

    try:
        result = export(args.db, Path(args.out), raw_ids=args.raw_ids)
    except (DatabaseError, ExportError) as exc:
        raise _usage(str(exc)) from None
    print(f"{result['out']}: {result['responses']} response rows, {result['participants']} participants")
    return 0


def register(subparsers: Any) -> Any:
    """Add ``study`` with serve, simulate and export; returns the ``study`` subparsers for more commands."""
    study = subparsers.add_parser("study", help="run a rating study on a stimulus set: serve, simulate, export")
    sub = study.add_subparsers(dest="study_command", required=True)

    p = sub.add_parser("serve", help="the study server: participants' pages, the JSON API, the researcher view")
    p.add_argument("stimuli", help="a built stimulus set (manifest.json, lists.csv, videos)")
    p.add_argument("--db", default="sqlite:///study.db", help="SQLAlchemy URL (default sqlite:///study.db)")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8765)
    p.add_argument("--token", help="the researcher's Bearer token (default: generated and printed)")
    p.add_argument("--instruments", help="an instruments .toml (default: instruments/default.toml)")
    p.set_defaults(func=_guarded(cmd_serve))

    p = sub.add_parser("simulate", help="simulated participants walk the whole study over HTTP")
    p.add_argument("url", help="the server, e.g. http://127.0.0.1:8765")
    p.add_argument("--participants", type=int, required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--effect", action="append", help="FRAME=DELTA: shift that frame's slider ratings (repeatable)")
    p.add_argument("--log", help="append one JSON line per accepted response to this file")
    p.add_argument("--token", help="the researcher token (or MENTALIST_STUDY_TOKEN)")
    p.add_argument("--concurrency", type=int, default=50, help="bots at a time (default 50)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_guarded(cmd_simulate))

    p = sub.add_parser("export", help="responses.csv (long), participants.csv, codebook.json, events.jsonl")
    p.add_argument("--db", required=True, help="the study's database URL")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--raw-ids", action="store_true", help="keep PROLIFIC_PID and the like unhashed")
    p.set_defaults(func=_guarded(cmd_export))
    return sub


if __name__ == "__main__":
    from tui.cli import main

    sys.exit(main(["study", *sys.argv[1:]]))
