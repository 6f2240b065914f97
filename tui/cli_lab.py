"""``mentalist study lab`` and ``mentalist study report``, registered into the ``study`` command group.

``register(study_subparsers)`` adds both; the ``study`` group itself is created by the web
study's CLI (``tui/cli_study.py``), which calls it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from tui.cli import UsageError


def cmd_report(args: argparse.Namespace) -> int:
    from core.study.report import ReportError, open_database, summary, write_report

    try:
        db = open_database(args.db)
    except ReportError as exc:
        raise UsageError(str(exc)) from None
    try:
        report = write_report(db, Path(args.out))
    except ReportError as exc:
        raise UsageError(str(exc)) from None
    finally:
        db.close()
    if args.json:
        print(json.dumps(report, indent=2, ensure_ascii=False))
    else:
        for line in summary(report):
            print(line)
        print(f"report: {Path(args.out) / 'report.md'} (and report.json, {len(report['plots'])} plots)")
    return 0


def cmd_lab(args: argparse.Namespace) -> int:
    from core.study.instruments import InstrumentsError
    from core.study.lab import LabError
    from core.study.report import ReportError

    if args.minutes is not None and args.minutes <= 0:
        raise UsageError(f"--minutes {args.minutes:g}: give a positive number of minutes")
    try:
        from tui.lab.run import run_lab

        return run_lab(args)
    except (LabError, InstrumentsError, ReportError) as exc:
        raise UsageError(str(exc)) from None


def register(study: Any) -> None:
    """Add ``lab`` and ``report`` to the ``study`` subparsers."""
    p = study.add_parser("lab", help="a participant chats live with the robot in an assigned frame, then answers")
    p.add_argument("--db", required=True, help="the study database URL (sqlite:///study.db, postgresql://...)")
    p.add_argument("--participant", required=True, help="the participant's pseudonymous id (letters, digits, - _)")
    p.add_argument("--world", default="bookstore")
    p.add_argument("--llm", default="auto", help="language backend: auto (default) | rules | embedded | ...")
    p.add_argument("--recordings", default="recordings", help="folder for the session recordings")
    p.add_argument("--minutes", type=float, help="minutes of live chat before the questionnaire (default: settings)")
    p.add_argument("--instruments", help="an instruments .toml (default: instruments/default.toml)")
    p.add_argument("--settings", help="a lab settings .toml (default: studies/lab.toml)")
    p.add_argument("--seed", type=int, default=0, help="the study seed: frame-assignment ties, layouts, the sim")
    p.set_defaults(func=cmd_lab)

    p = study.add_parser("report", help="from a study database to report.md, report.json and plots")
    p.add_argument("--db", required=True, help="the study database URL")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--json", action="store_true", help="print report.json instead of a summary")
    p.set_defaults(func=cmd_report)
