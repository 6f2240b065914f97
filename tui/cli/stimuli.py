"""``mentalist stimuli build|check``: a study file into a stimulus set, and the set re-verified."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import rich_click as click

from core.stimuli.study import SEGMENT_FRAMES  # a constant alone in its package's __init__: nothing heavy loads
from tui.cli.errors import Failure
from tui.cli.options import json_option, llm_option, renderer_option
from tui.cli.output import emit
from tui.cli.progress import StageBars


@click.group("stimuli")
def stimuli() -> None:
    """A study file into a counterbalanced, audited stimulus set (build, check)."""


@stimuli.command("build")
@click.argument(
    "study", type=click.Path(dir_okay=False, path_type=Path), help="the study file (e.g. studies/paper.toml)"
)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="output folder (a second build skips what is built)",
)
@click.option("--workers", type=click.IntRange(min=1), help="worker processes, a core each (default: one per core)")
@click.option(
    "--segment-frames",
    type=click.IntRange(min=1),
    default=SEGMENT_FRAMES,
    metavar="N",
    help=f"a video's frames per render job (default {SEGMENT_FRAMES}): a long video is cut into segments "
    "rendered side by side and joined without re-encoding",
)
@click.option("--ray", metavar="ADDRESS", help="run the jobs on a Ray cluster: local, or an address (ray://...)")
@llm_option(default=None, purpose="override the study's backend")
@renderer_option("front views")
@json_option(help="print the summary as JSON")
@click.option("--quiet", is_flag=True, help="no progress bars")
def build(
    study: Path,
    out: Path,
    workers: int | None,
    segment_frames: int,
    ray: str | None,
    llm: str | None,
    renderer: str,
    as_json: bool,
    quiet: bool,
) -> int:
    """Simulate, narrate, render and audit every item of a study."""
    from core.stimuli.study.build import STAGES, AuditError, BuildError, check_backend
    from core.stimuli.study.build import build as build_set
    from core.stimuli.study.design import load_study

    # A StudyError or a BackendError is a usage error (tui.cli's root); a failed build is a Failure.
    design = load_study(study)
    check_backend(llm or design.llm)
    try:
        with StageBars(STAGES, quiet=quiet) as bars:
            summary = build_set(
                design,
                out,
                workers=workers,
                ray=ray,
                llm=llm,
                progress=bars,
                segment_frames=segment_frames,
                renderer=renderer,
            )
    except AuditError as exc:
        raise Failure(f"the build of {study} failed the audit; no manifest was written", exc.failures) from None
    except BuildError as exc:
        raise Failure(str(exc)) from None
    if as_json:
        emit(summary, indent=2)
    else:
        built, skipped = sum(summary["built"].values()), sum(summary["skipped"].values())
        print(
            f"{summary['out']}: {summary['tasks']} tasks, {summary['items']} items, {summary['lists']} lists, "
            f"{summary['files']} files ({built} built, {skipped} already built) in {summary['wall_s']:.1f} s"
        )
        print(f"  preview: {Path(summary['out']) / 'index.html'} (serve the folder: python -m http.server)")
    return 0


@stimuli.command("check")
@click.argument("dir", type=click.Path(file_okay=False, path_type=Path), help="a built stimulus set")
@json_option()
def check(dir: Path, as_json: bool) -> int:
    """Re-verify a built set: every file's sha256 and every item's audit."""
    from core.stimuli.study.check import check as check_set

    report: dict[str, Any] = check_set(dir)  # a CheckError is a usage error (tui.cli's root)
    if as_json:
        emit(report, indent=2)
    elif report["ok"]:
        print(f"{dir}: OK: {report['files']} files match the manifest, {report['audited']} items pass the audit")
    else:
        print(f"{dir}: {len(report['problems'])} problem(s)")
        for line in report["problems"]:
            print(f"  {line}")
    return 0 if report["ok"] else 1


@stimuli.command("jspsych")
@click.argument("set_dir", metavar="SET", type=click.Path(file_okay=False, path_type=Path), help="a built stimulus set")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True, help="the experiment's folder")
@click.option(
    "--instruments",
    type=click.Path(dir_okay=False, path_type=Path),
    help="an instruments .toml (default: instruments/default.toml)",
)
@click.option("--jatos", is_flag=True, help="also write a JATOS study archive (.jzip) into --out")
@click.option(
    "--layouts",
    type=click.IntRange(min=1),
    default=64,
    show_default=True,
    help="seeds of measure layouts to draw from (IST side, Godspeed order, attention checks)",
)
@json_option(help="print the summary as JSON")
def jspsych(set_dir: Path, out: Path, instruments: Path | None, jatos: bool, layouts: int, as_json: bool) -> int:
    """Write the set as a standalone jsPsych 8 experiment (and a JATOS archive): no server of ours needed."""
    import os
    import sys
    from importlib import resources

    from core.study.instruments import load_instruments
    from core.study.jspsych import list_languages, write_experiment
    from core.study.stimulus_set import load_stimulus_set
    from web.catalogue import catalogue

    # `make jspsych` installs the pinned runtime into the virtual environment (.venv/jspsych).
    runtime = Path(os.environ.get("MENTALIST_JSPSYCH") or Path(sys.prefix) / "jspsych" / "node_modules")
    template = Path(str(resources.files("web") / "jspsych"))
    # A set, instruments, catalogue or runtime that cannot be used is a usage error (tui.cli's root).
    sset = load_stimulus_set(set_dir)
    summary = write_experiment(
        sset,
        load_instruments(instruments),
        out,
        ui={lang: catalogue(lang) for lang in set(list_languages(sset).values())},  # each list's page words
        template=template,
        runtime=runtime,
        count=layouts,
        jatos=jatos,
    )
    if as_json:
        emit(summary, indent=2)
    else:
        versions = ", ".join(f"{k} {v}" for k, v in summary["jspsych"].items())
        print(f"{out}: {summary['lists']} lists, {summary['media']} media files, {layouts} layouts ({versions})")
        print(f"  serve the folder (python -m http.server -d {out}) and open /?list=ID, or host it anywhere static")
        if jatos:
            print(f"  JATOS: import {summary['jatos']}")
    return 0
