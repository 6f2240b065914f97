"""``mentalist stimuli build|check``: a study file into a stimulus set, and the set re-verified."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def _usage(message: str) -> int:
    """Bad input: one line and exit status 2 (returned, not raised: under ``python -m tui.cli`` the
    CLI's UsageError is ``__main__``'s, another class than ``tui.cli``'s)."""
    print(f"mentalist: {message}", file=sys.stderr)
    return 2


class _StageBars:
    """One rich progress bar per build stage (simulate, narrate, render, audit) with its ETA, on stderr."""

    def __init__(self, stages: tuple[str, ...], quiet: bool = False) -> None:
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self.progress = Progress(
            TextColumn("{task.description:<9}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=Console(stderr=True),
            disable=quiet,
        )
        self.tasks = {s: self.progress.add_task(s, total=None, start=False) for s in stages}

    def __enter__(self) -> _StageBars:
        self.progress.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.progress.stop()

    def __call__(self, stage: str, done: int, total: int) -> None:
        task = self.tasks[stage]
        if not self.progress.tasks[task].started:
            self.progress.start_task(task)
        self.progress.update(task, completed=done, total=max(total, 1))


def cmd_build(args: argparse.Namespace) -> int:
    from core.language.backends import BackendError
    from core.stimuli.study.build import STAGES, AuditError, BuildError, build, check_backend
    from core.stimuli.study.design import StudyError, load_study

    if args.workers is not None and args.workers < 1:
        return _usage(f"--workers must be at least 1, got {args.workers}")
    if args.segment_frames < 1:
        return _usage(f"--segment-frames must be at least 1, got {args.segment_frames}")
    try:
        study = load_study(args.study)
        check_backend(args.llm or study.llm)
    except (StudyError, BackendError) as exc:
        return _usage(str(exc))
    try:
        with _StageBars(STAGES, quiet=args.quiet) as bars:
            summary = build(
                study,
                Path(args.out),
                workers=args.workers,
                ray=args.ray,
                llm=args.llm,
                progress=bars,
                segment_frames=args.segment_frames,
            )
    except AuditError as exc:
        print(f"mentalist: the build of {args.study} failed the audit; no manifest was written", file=sys.stderr)
        for line in exc.failures:
            print(f"  {line}", file=sys.stderr)
        return 1
    except (StudyError, BackendError) as exc:
        return _usage(str(exc))
    except BuildError as exc:
        print(f"mentalist: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        built, skipped = sum(summary["built"].values()), sum(summary["skipped"].values())
        print(
            f"{summary['out']}: {summary['tasks']} tasks, {summary['items']} items, {summary['lists']} lists, "
            f"{summary['files']} files ({built} built, {skipped} already built) in {summary['wall_s']:.1f} s"
        )
        print(f"  preview: {Path(summary['out']) / 'index.html'} (serve the folder: python -m http.server)")
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    from core.stimuli.study.check import CheckError, check

    try:
        report: dict[str, Any] = check(Path(args.dir))
    except CheckError as exc:
        return _usage(str(exc))
    if args.json:
        print(json.dumps(report, indent=2))
    elif report["ok"]:
        print(f"{args.dir}: OK: {report['files']} files match the manifest, {report['audited']} items pass the audit")
    else:
        print(f"{args.dir}: {len(report['problems'])} problem(s)")
        for line in report["problems"]:
            print(f"  {line}")
    return 0 if report["ok"] else 1


def register(sub: Any) -> None:
    """Add ``stimuli build`` and ``stimuli check`` to the ``mentalist`` command line."""
    from core.stimuli.study import SEGMENT_FRAMES

    p = sub.add_parser("stimuli", help="a study file into a counterbalanced, audited stimulus set (build, check)")
    inner = p.add_subparsers(dest="stimuli_command", required=True)
    b = inner.add_parser("build", help="simulate, narrate, render and audit every item of a study")
    b.add_argument("study", help="the study file (e.g. studies/paper.toml)")
    b.add_argument("--out", required=True, help="output folder (a second build skips what is built)")
    b.add_argument("--workers", type=int, help="worker processes, a core each (default: one per core)")
    b.add_argument(
        "--segment-frames",
        type=int,
        default=SEGMENT_FRAMES,
        metavar="N",
        help=f"a video's frames per render job (default {SEGMENT_FRAMES}): a long video is cut into segments "
        "rendered side by side and joined without re-encoding",
    )
    b.add_argument("--ray", metavar="ADDRESS", help="run the jobs on a Ray cluster: local, or an address (ray://...)")
    b.add_argument("--llm", help="override the study's backend: rules | embedded | gguf:PATH | openai:URL#MODEL")
    b.add_argument("--json", action="store_true", help="print the summary as JSON")
    b.add_argument("--quiet", action="store_true", help="no progress bars")
    b.set_defaults(func=cmd_build)
    c = inner.add_parser("check", help="re-verify a built set: every file's sha256 and every item's audit")
    c.add_argument("dir")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_check)


__all__ = ["register"]
