"""The ``mentalist`` command line: the app, headless drives, scripted sessions, tools.

Headless commands import only ``core``; the Textual app is imported only by
the commands that open it.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from core.language.backends import Backend
    from core.world import World


class UsageError(Exception):
    """Bad arguments or input: printed as one clear line, exit status 2."""


def _world(name: str):
    from core.world import WorldError, load_world

    try:
        return load_world(name)
    except WorldError as exc:
        raise UsageError(str(exc)) from None


def cmd_worlds(args: argparse.Namespace) -> int:
    from core.world import load_world, world_names

    out = []
    for name in world_names():
        w = load_world(name)
        out.append(
            {"world": w.name, "name": w.display_name, "waypoints": [{"id": p.id, "name": p.name} for p in w.waypoints]}
        )
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    for w in out:
        print(f"{w['world']} ({w['name']}): {len(w['waypoints'])} waypoints")
        for p in w["waypoints"]:
            print(f"  {p['id']:<14} {p['name']}")
    return 0


def cmd_goto(args: argparse.Namespace) -> int:
    from core.nav.drive import drive_to
    from core.nav.status import GoalStatus

    world = _world(args.world)
    if args.waypoint not in world.waypoint_ids:
        raise UsageError(f"unknown waypoint {args.waypoint!r} in {world.name}; known: {', '.join(world.waypoint_ids)}")
    report = drive_to(world, args.waypoint, seed=args.seed, timeout=args.timeout)
    if args.json:
        print(json.dumps(report.to_dict(), indent=2))
    else:
        r = report
        print(
            f"{r.world} -> {r.waypoint} (seed {r.seed}): {r.status}"
            + (f" [{r.error_code}] {r.error_msg}" if r.error_msg else "")
        )
        print(
            f"  sim time {r.sim_time:.1f} s, wall time {r.wall_time:.2f} s, real-time factor {r.real_time_factor:.1f}x"
        )
        print(f"  final pose (truth)    x={r.truth.x:.3f} y={r.truth.y:.3f} yaw={r.truth.yaw:.3f}")
        print(f"  final pose (belief)   x={r.belief.x:.3f} y={r.belief.y:.3f} yaw={r.belief.yaw:.3f}")
        print(f"  final pose (odometry) x={r.odometry.x:.3f} y={r.odometry.y:.3f} yaw={r.odometry.yaw:.3f}")
        print(f"  goal                  x={r.goal.x:.3f} y={r.goal.y:.3f} yaw={r.goal.yaw:.3f}")
        print(f"  position error {r.position_error:.3f} m (truth to goal), belief error {r.belief_error:.3f} m")
        print(f"  path length {r.path_length:.2f} m (plan {r.plan_length:.2f} m), recoveries {r.recoveries}")
    return 0 if report.status == GoalStatus.SUCCEEDED.name else 1


def cmd_script(args: argparse.Namespace) -> int:
    from core.language.backends import BackendError
    from core.session.scenario import ScenarioError, load_scenario
    from core.session.script import run_script

    try:
        scenario = load_scenario(args.scenario)
        if args.frame:
            from core.session.policy import FramePolicy

            FramePolicy(args.frame)  # validates the name before anything starts
    except (ScenarioError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    out = args.out
    try:
        result = run_script(
            scenario,
            frame=args.frame,
            seed=args.seed,
            llm=args.llm,
            fast=args.fast,
            out=out,
            transcript=args.transcript,
        )
    except BackendError as exc:
        raise UsageError(str(exc)) from None
    if args.json:
        print(
            json.dumps(
                {k: v for k, v in result.__dict__.items() if k != "transcript"}
                | {"utterances": len(result.transcript)},
                indent=2,
            )
        )
    else:
        for line in result.transcript:
            who = "USER " if line["role"] == "user" else f"ROBOT [{line['frame']}]"
            print(f"{line['t']:7.1f}  {who}: {line['text']}")
        print(
            f"-- {result.scenario}: {result.world}, seed {result.seed}, frame {result.frame}, "
            f"{result.backend}; {result.sim_time:.1f} s sim in {result.wall_time:.1f} s wall"
        )
        if out:
            print(
                f"-- recorded to {out}"
                + (f" (recording failed: {result.recording_error})" if result.recording_error else "")
            )
        for notice in result.notices:
            print(f"-- notice: {notice}")
    return 1 if result.timeouts or result.recording_error else 0


def cmd_inspect(args: argparse.Namespace) -> int:
    from core.recording.errors import RecordingError
    from core.recording.reader import inspect

    try:
        info = inspect(args.recording)
    except RecordingError as exc:
        raise UsageError(str(exc)) from None
    if args.json:
        print(json.dumps(info, indent=2, default=str))
        return 0
    print(
        f"{info['path']}: {info['message_count']} messages, {info['duration']:.1f} s"
        + ("" if info["complete"] else f" -- CUT SHORT: {info['truncated_reason']}")
    )
    for meta_key, meta_value in sorted(info["metadata"].items()):
        print(f"  {meta_key:<24} {meta_value}")
    for topic in info["topics"]:
        print(f"  {topic['topic']:<18} {topic['type']:<28} {topic['count']:>7}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from core.language.backends import BackendError

    _world(args.world)
    try:
        from core.language.types import Frame

        if args.frame not in ("draw",):
            Frame.parse(args.frame)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    from tui.app import AppConfig, run_app

    config = AppConfig(
        world=args.world,
        frame=args.frame,
        llm=args.llm,
        seed=args.seed,
        record=not args.no_record,
        recordings_dir=Path(args.recordings),
        speed=args.speed,
        show_lidar=args.lidar,
    )
    try:
        return run_app(config)
    except BackendError as exc:
        raise UsageError(str(exc)) from None


def cmd_replay(args: argparse.Namespace) -> int:
    from core.recording.errors import RecordingError

    try:
        from tui.replay_app import ReplayApp

        app = ReplayApp(args.recording, autoplay=not args.paused)
    except RecordingError as exc:
        raise UsageError(str(exc)) from None
    app.run()
    if app.renarrated:
        print(f"re-narrated recording: {app.renarrated}")
    return 0


class _ProgressBar:
    """A progress bar on stderr (rich), fed by the core's progress(done, total, label) callbacks."""

    def __init__(self, description: str) -> None:
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        self.progress = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.percentage:>3.0f}%"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            transient=False,
        )
        self.task = self.progress.add_task(description, total=None)

    def __enter__(self) -> _ProgressBar:
        self.progress.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.progress.stop()

    def __call__(self, done: int, total: int, label: str) -> None:
        self.progress.update(self.task, completed=done, total=max(total, 1), description=label[:40])


def _frames_arg(text: str) -> list[str]:
    from core.language.types import Frame

    try:
        return [Frame.parse(f).value for f in text.split(",") if f.strip()]
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def cmd_renarrate(args: argparse.Namespace) -> int:
    from core.language.backends import BackendError
    from core.recording.errors import RecordingError
    from core.stimuli.renarrate import renarrate

    frame = _frames_arg(args.frame)[0]
    try:
        with _ProgressBar("re-narrating") as bar:
            report = renarrate(
                Path(args.recording),
                frame,
                Path(args.out),
                llm=args.llm,
                transcript=Path(args.transcript) if args.transcript else None,
                progress=bar,
            )
    except (RecordingError, BackendError, ValueError, OSError) as exc:
        raise UsageError(str(exc)) from None
    if args.json:
        print(json.dumps(report, indent=2, default=str))
    else:
        print(f"{args.out}: re-narrated in the {frame} frame from {args.recording}")
        for key in ("counts", "problems", "truncated", "audit"):
            if report.get(key):
                print(f"  {key}: {report[key]}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from core.recording.errors import RecordingError
    from core.stimuli.export import ExportError, export

    frames = _frames_arg(args.frames)
    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise UsageError(f"--size must look like 640x480, not {args.size!r}") from None
    if not (16 <= width <= 3840 and 16 <= height <= 2160 and 1 <= args.fps <= 60):
        raise UsageError("--size must be 16x16 to 3840x2160 and --fps 1 to 60")
    try:
        with _ProgressBar("exporting") as bar:
            result = export(
                Path(args.recording),
                Path(args.out),
                frames=frames,
                fps=args.fps,
                size=(width, height),
                progress=bar,
                llm=args.llm,
                burn_in=args.burn_in,
                renderer=args.renderer,
            )
    except (RecordingError, ExportError, OSError) as exc:
        raise UsageError(str(exc)) from None
    if args.json:
        print(json.dumps(result, indent=2, default=str))
        return 0
    tasks = result.get("tasks", [])
    print(f"{args.out}: {len(tasks)} task(s) from {args.recording}")
    for task in tasks:
        print(f"  {task.get('folder', task.get('index'))}: {task.get('command', '')!r} -> {task.get('outcome', '')}")
    if result.get("truncated"):
        print(f"  the recording was cut short: {result['truncated']} (exported as far as the damage)")
    return 0


def cmd_audit(args: argparse.Namespace) -> int:
    from core.recording.errors import RecordingError
    from core.stimuli.audit import audit_recording, format_audit

    try:
        report = audit_recording(Path(args.source))
    except (RecordingError, OSError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    print(json.dumps(report, indent=2, default=str) if args.json else format_audit(report))
    return 0 if report.get("ok") else 1


def _prepare_meaning(backend: Backend, worlds: list[World], quiet: bool) -> None:
    """Encode and keep on disk the semantic layer's phrases of each world (MiniLM: about half a
    minute for both worlds on a 2-core machine the first time), so that a first session's first
    indirect request does not wait for them."""
    import time

    from core.language.semantic.dialogue import GroundedInterpreter

    if not isinstance(backend.interpreter, GroundedInterpreter):
        return
    for world in worlds:
        t0 = time.monotonic()
        n = sum(len(p.phrases) for p in backend.interpreter.grounder.prepare(world))
        if not quiet:
            done = f"{n} phrases ready"
            print(f"  {world.name:<12} {'meaning':<13} {done:<32} {time.monotonic() - t0:6.2f} s", flush=True)


def cmd_prepare(args: argparse.Namespace) -> int:
    from core.language.backends import BackendError, make_backend
    from core.language.types import Frame
    from core.world import world_names

    worlds = [_world(name) for name in (args.world or world_names())]
    try:
        frames = [Frame.parse(f) for f in args.frames.split(",") if f.strip()]
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if not frames:
        raise UsageError("--frames names no frame: give intentional, teleological and/or mechanistic")
    try:
        backend = make_backend(args.llm)
    except BackendError as exc:
        raise UsageError(str(exc)) from None
    try:
        _prepare_meaning(backend, worlds, quiet=args.json)
        caches = {e.cache_dir for e in backend.local_engines()}
        if not caches:
            print(f"{backend.describe()}: no prompts to prepare (only an in-process model evaluates its prompts ahead)")
            return 0
        if None in caches:
            raise UsageError("the prompt cache is off (MENTALIST_CACHE_DIR is set empty): nothing would be kept")
        if not args.json:
            print(f"{backend.describe()}: prompts kept in {', '.join(sorted(map(str, caches)))}")
        rows = []
        for world in worlds:
            for row in backend.prepare(world, frames):
                rows.append(row)
                done = f"{row.saved} evaluated and kept" if row.saved else "ready"
                if row.loaded:
                    done += f", {row.loaded} loaded" if row.saved else f" ({row.loaded} loaded)"
                if not args.json:
                    print(f"  {row.world:<12} {row.frame.value:<13} {done:<32} {row.seconds:6.2f} s", flush=True)
        if args.json:
            print(json.dumps([{**vars(r), "frame": r.frame.value} for r in rows]))
    except TimeoutError as exc:
        raise UsageError(str(exc)) from None
    finally:
        backend.close()
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from bench.app import bench_app
    from bench.run import run_benchmarks

    only = args.only.split(",") if args.only else None
    return run_benchmarks(as_json=args.json, quick=args.quick, only=only, extra={"app": bench_app})


def _add_run_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--world", default="bookstore")
    p.add_argument("--frame", default="intentional", help="intentional | teleological | mechanistic | draw")
    p.add_argument("--llm", default="auto", help="language backend: auto (default) | rules | ...")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-record", action="store_true", help="do not record the session")
    p.add_argument("--recordings", default="recordings", help="folder for recordings (default: recordings/)")
    p.add_argument("--speed", type=float, default=1.0, help="sim speed relative to real time")
    p.add_argument("--lidar", action="store_true", help="draw the lidar returns on the plan view")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mentalist", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command")

    p = sub.add_parser("run", help="open the app (the default when no command is given)")
    _add_run_arguments(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("worlds", help="list the worlds and their waypoints")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_worlds)

    p = sub.add_parser("goto", help="drive headless from the spawn to a waypoint and report")
    p.add_argument("world")
    p.add_argument("waypoint")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--timeout", type=float, default=600.0, help="sim seconds before giving up")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_goto)

    p = sub.add_parser("script", help="play a scenario headless (and record it)")
    p.add_argument("scenario", help="a scenario .toml, or the name of a shipped one (see scenarios/)")
    p.add_argument("--frame", help="intentional | teleological | mechanistic (aliases ok) | draw (from the seed)")
    p.add_argument("--seed", type=int)
    p.add_argument(
        "--llm",
        default="auto",
        help="language backend: auto (default) | rules | embedded | gguf:PATH | openai:URL#MODEL",
    )
    p.add_argument("--fast", action="store_true", help="as fast as possible instead of real time")
    p.add_argument("--out", help="record to this .mcap file")
    p.add_argument("--transcript", help="write the transcript (JSONL) here")
    p.add_argument("--json", action="store_true", help="print a summary as JSON")
    p.set_defaults(func=cmd_script)

    p = sub.add_parser("inspect", help="topics, types, counts, duration and metadata of a recording")
    p.add_argument("recording")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_inspect)

    p = sub.add_parser("replay", help="open a recording in the app: play, seek, re-narrate")
    p.add_argument("recording")
    p.add_argument("--paused", action="store_true", help="start paused")
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("renarrate", help="the same behaviour, the narration regenerated in another frame")
    p.add_argument("recording")
    p.add_argument("--frame", required=True)
    p.add_argument("--llm", default="rules")
    p.add_argument("--out", required=True)
    p.add_argument("--transcript")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_renarrate)

    p = sub.add_parser("export", help="stimuli: per task, plan-view and front-view videos, subtitles per frame")
    p.add_argument("recording")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--frames", default="intentional,teleological,mechanistic")
    p.add_argument("--fps", type=int, default=10)
    p.add_argument("--size", default="640x480")
    p.add_argument("--llm", default="rules", help="narrator for the frames not recorded")
    p.add_argument("--burn-in", action="store_true", help="also write each framed item with its subtitles drawn in")
    p.add_argument(
        "--renderer", choices=("auto", "egl", "tiny"), default="auto", help="front view: auto = EGL if it starts"
    )
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("audit", help="manipulation check: every robot line in frame and grounded")
    p.add_argument("source", help="a recording (.mcap) or a transcript (.jsonl)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_audit)

    p = sub.add_parser(
        "prepare", help="evaluate a model's session prompts once and keep them, so first lines are the model's"
    )
    p.add_argument("--world", action="append", help="a world (repeatable; default: every world)")
    p.add_argument("--frames", default="intentional,teleological,mechanistic")
    p.add_argument("--llm", default="auto", help="language backend: auto (default) | embedded | gguf:PATH")
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    p.set_defaults(func=cmd_prepare)

    p = sub.add_parser("bench", help="run the benchmarks and print each figure beside its target")
    p.add_argument("--json", action="store_true")
    p.add_argument("--quick", action="store_true", help="fewer repetitions")
    p.add_argument("--only", help="comma-separated groups: sim,planner,language,app,export,...")
    p.set_defaults(func=cmd_bench)
    __import__("tui.cli_stimuli").cli_stimuli.register(sub)  # stimuli build|check

    from tui.cli_lab import register as register_lab
    from tui.cli_study import register as register_study

    register_lab(register_study(sub))  # serve, simulate, export; then lab and report
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or (argv[0].startswith("--") and argv[0] not in ("--help", "-h")):
        argv = ["run", *argv]  # no command: open the app
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except UsageError as exc:
        print(f"mentalist: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # Output piped into `head` and the like: not an error of ours.
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print("mentalist: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    # Run as tui.cli (not __main__), so that the UsageError the command modules raise is the one caught here.
    from tui.cli import main as _main

    sys.exit(_main())
