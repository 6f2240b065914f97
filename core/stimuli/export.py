"""Stimulus export: one folder per task of a recording, with both videos and every frame's words.

A *task* runs from a user command that started a goal (a ``/chat`` user line whose decision is
``move``, followed by ``goal_accepted``) to the end of that goal (``goal_reached``,
``goal_aborted``, ``goal_canceled``), or to the next command that started a goal, or to the end
of the recording. Each task folder holds::

    plan_view.mp4  front_view.mp4      the bare item: video only (H.264, yuv420p)
    trajectory.png                     the task's path over the map
    <frame>/transcript.json            the task's chat in that frame
    <frame>/subtitles.srt, .vtt        the same, timed to the videos
    manifest.json                      what, where from, and a sha256 of every other file

The bare item and the framed items share the two videos (the manifest's ``items`` says which
files make each); nothing is copied. The whole chat of the session, in each frame, is written
once in ``session/<frame>.jsonl`` beside the task folders and referenced (with its sha256) from
every task manifest; ``manifest.json`` at the top lists the tasks.

Frames other than the recorded one are re-narrated from the recorded belief snapshots
(:mod:`core.stimuli.renarrate`); a frame the whole recording was narrated in keeps the recorded lines.
Videos start at the task's command (video time 0) and run ``tail`` seconds past the goal's end
when the recording has them before the next task, so the robot's report of the outcome shows.

A recording cut short is exported as far as its damage: its last task ends there with outcome
``truncated`` and the result and manifests say ``"truncated": reason``.
"""

from __future__ import annotations

import json
import math
import os
import queue
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from core.language.types import Frame
from core.recording.recorder import read_messages, read_metadata
from core.stimuli.renarrate import renarrate_lines, sha256_file
from core.world import World, WorldError, load_world

Progress = Callable[[int, int, str], None]

FORMAT = "mentalist-stimuli/1"
TOPICS = {"/ground_truth", "/plan", "/chat", "/events", "/map", "/bdi/transition"}
CUE_MAX = 4.0  # s: the longest a subtitle stays up
CUE_GAP = 1.0  # s: a cue ends at the next line said at least this much later (same-moment lines overlap)
FRONT_BLOCK = 10  # frames a render worker does in one go (blocks alternate between workers)
QUEUE_FRAMES = 60  # front frames a worker may render ahead of the encoder (bounds the memory)


class ExportError(Exception):
    """The export could not write its output (the message says where and why)."""


@dataclass
class Task:
    """One task of a session: a command, the goal it started, and how that ended."""

    index: int
    command: str
    target: str | None
    start: float
    end: float = math.inf
    outcome: str = "open"  # reached | aborted | canceled | superseded | truncated | recording_ended
    detail: str = ""
    goal_ids: list[int] = field(default_factory=list)
    chat_start: int = 0  # index in the chat of the command line
    chat_end: int = 0  # one past the task's last chat line
    video_end: float = 0.0

    @property
    def folder(self) -> str:
        """The task folder's name: index and target (made safe for a path: it comes from the file)."""
        safe = re.sub(r"[^A-Za-z0-9_-]+", "_", self.target or "none")[:40]
        return f"task_{self.index:02d}_{safe}"


@dataclass
class _Recorded:
    """What an export needs from a recording, read in one pass."""

    metadata: dict[str, str]
    times: np.ndarray  # /ground_truth log times
    poses: np.ndarray  # N x 3: x, y, yaw (map)
    plans: list[tuple[float, list[tuple[float, float]]]]
    chat: list[dict[str, Any]]
    events: list[dict[str, Any]]
    transitions: list[dict[str, Any]]
    grid: Any
    end: float
    truncated: str | None


def _yaw(q: Any) -> float:
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


def _read(src: Path) -> _Recorded:
    """The topics an export uses, as far as the recording is readable."""
    metadata = read_metadata(src)  # raises RecordingError for a file that is not MCAP at all
    times: list[float] = []
    poses: list[tuple[float, float, float]] = []
    plans: list[tuple[float, list[tuple[float, float]]]] = []
    chat: list[dict[str, Any]] = []
    events: list[dict[str, Any]] = []
    transitions: list[dict[str, Any]] = []
    grid = None
    last = 0.0
    stream = read_messages(src, topics=TOPICS)
    for m in stream:
        last = max(last, m.t)
        if m.topic == "/ground_truth":
            p = m.msg.pose.pose
            times.append(m.t)
            poses.append((p.position.x, p.position.y, _yaw(p.orientation)))
        elif m.topic == "/plan":
            plans.append((m.t, [(q.pose.position.x, q.pose.position.y) for q in m.msg.poses]))
        elif m.topic == "/map":
            grid = grid if grid is not None else m.msg
        elif m.payload is not None:
            {"/chat": chat, "/events": events, "/bdi/transition": transitions}[m.topic].append(m.payload)
    report = stream.report
    truncated = (report.reason or "cut short") if report.truncated else None
    if report.truncated and report.last_t is not None:
        last = max(last, report.last_t)
    arr = np.asarray(poses, dtype=float).reshape(-1, 3)
    if len(arr):
        arr[:, 2] = np.unwrap(arr[:, 2])  # so that interpolation turns the short way
    return _Recorded(metadata, np.asarray(times), arr, plans, chat, events, transitions, grid, last, truncated)


def find_tasks(chat: Sequence[dict[str, Any]], events: Sequence[dict[str, Any]], end: float) -> list[Task]:
    """The tasks of a session from its ``/events`` (goals) and ``/chat`` (the command lines).

    ``end`` is the recording's last time: a task still open then ends there.
    """
    tasks: list[Task] = []
    pending: dict[str, Any] | None = None
    current: Task | None = None
    seen_goals: set[int] = set()
    for ev in events:
        kind, payload, t = ev.get("type"), ev.get("payload") or {}, float(ev.get("t", 0.0))
        if kind == "user_input":
            decision = payload.get("decision") or {}
            pending = {"t": t, "text": str(payload.get("text", "")), "target": decision.get("target")}
            if decision.get("action") != "move":
                pending = None
        elif kind == "goal_accepted":
            goal_id = payload.get("goal_id")
            if goal_id in seen_goals:
                continue  # "accepted" then "executing": one goal
            seen_goals.add(goal_id)
            if current is not None and pending is None and current.target == payload.get("target"):
                current.goal_ids.append(goal_id)  # the same task's goal sent again
                continue
            start = pending["t"] if pending else t
            if current is not None and current.outcome == "open":
                current.end, current.outcome = start, "superseded"
            current = Task(
                len(tasks) + 1,
                pending["text"] if pending else "",
                payload.get("target") or (pending or {}).get("target"),
                start,
                goal_ids=[goal_id],
            )
            tasks.append(current)
            pending = None
        elif kind == "goal_rejected":
            pending = None
        elif kind in ("goal_reached", "goal_aborted", "goal_canceled"):
            if current is None or current.outcome != "open" or payload.get("goal_id") not in current.goal_ids:
                continue
            current.end = t
            current.outcome = {"goal_reached": "reached", "goal_aborted": "aborted", "goal_canceled": "canceled"}[kind]
            if payload.get("preempted"):
                current.outcome = "superseded"
            code = payload.get("error_code")
            current.detail = str(payload.get("detail") or (code if code not in (None, "NONE") else ""))
    for task in tasks:
        if task.outcome == "open":
            task.end, task.outcome = end, "recording_ended"
    # The chat lines of each task: from its command line to the next task's command line.
    starts = []
    for task in tasks:
        idx = next(
            (
                i
                for i, line in enumerate(chat)
                if line.get("role") == "user"
                and abs(float(line.get("t", 0.0)) - task.start) < 1e-6
                and line.get("text") == task.command
            ),
            None,
        )
        if idx is None:  # no command line (a goal the robot started itself): from the first line at start
            idx = next((i for i, line in enumerate(chat) if float(line.get("t", 0.0)) >= task.start - 1e-6), len(chat))
        starts.append(idx)
    for i, task in enumerate(tasks):
        task.chat_start = starts[i]
        task.chat_end = starts[i + 1] if i + 1 < len(tasks) else len(chat)
    return tasks


def _sample(rec: _Recorded, times: np.ndarray) -> np.ndarray:
    """Ground-truth poses at ``times`` (linear interpolation, clamped to the recorded span)."""
    out = np.empty((len(times), 3))
    for k in range(3):
        out[:, k] = np.interp(times, rec.times, rec.poses[:, k])
    out[:, 2] = (out[:, 2] + math.pi) % (2 * math.pi) - math.pi
    return out


def _timestamp(t: float, sep: str) -> str:
    ms = max(0, round(t * 1000))
    h, rem = divmod(ms, 3_600_000)
    m, rem = divmod(rem, 60_000)
    s, ms = divmod(rem, 1000)
    return f"{h:02d}:{m:02d}:{s:02d}{sep}{ms:03d}"


def cues(lines: Sequence[dict[str, Any]], start: float) -> list[tuple[float, float, str]]:
    """Subtitle cues (start, end, text) in video time (0 = ``start``) for chat lines in order.

    A cue lasts until the next line said at least CUE_GAP later, and at most CUE_MAX; lines said
    at the same moment (a command and its immediate reply) overlap and show together.
    """
    out = []
    times = [float(line.get("t", 0.0)) for line in lines]
    for i, line in enumerate(lines):
        t = times[i]
        nxt = next((u for u in times[i + 1 :] if u >= t + CUE_GAP), math.inf)
        who = "USER" if line.get("role") == "user" else "ROBOT"
        text = " ".join(str(line.get("text", "")).split())
        out.append((t - start, min(t + CUE_MAX, nxt) - start, f"{who}: {text}"))
    return out


def srt(cue_list: Sequence[tuple[float, float, str]]) -> str:
    """SubRip text for the cues."""
    blocks = [
        f"{i}\n{_timestamp(a, ',')} --> {_timestamp(b, ',')}\n{text}\n" for i, (a, b, text) in enumerate(cue_list, 1)
    ]
    return "\n".join(blocks)


def vtt(cue_list: Sequence[tuple[float, float, str]]) -> str:
    """WebVTT text for the cues (cue text escaped as WebVTT requires)."""

    def esc(s: str) -> str:
        return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")

    blocks = [f"{_timestamp(a, '.')} --> {_timestamp(b, '.')}\n{esc(text)}\n" for a, b, text in cue_list]
    return "WEBVTT\n\n" + "\n".join(blocks)


def _write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, ensure_ascii=False, indent=2, allow_nan=False) + "\n", encoding="utf-8")


def _jsonl(lines: Sequence[dict[str, Any]]) -> str:
    return "".join(json.dumps(line, ensure_ascii=False, allow_nan=False) + "\n" for line in lines)


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


class _FrontFrames:
    """Front-view images in frame order, rendered by worker processes (or here, with ``workers=0``).

    The frames of all tasks are cut into blocks of FRONT_BLOCK that alternate between the
    workers (``python -m core.stimuli.render``, see :func:`core.stimuli.render.serve_front`). A thread per worker
    reads its images into a bounded queue, so a worker renders at most QUEUE_FRAMES ahead of the
    encoder. A worker that fails leaves its blocks to this process.
    """

    def __init__(
        self,
        world: World,
        world_ref: str,
        render_size: tuple[int, int],
        workers: int,
        poses: list[np.ndarray],
        renderer: Any = None,
    ) -> None:
        import subprocess
        import tempfile
        import threading

        from core.sim.renderer import RendererChoice

        self.renderer = renderer if renderer is not None else RendererChoice("tiny")  # render: the choice, probed
        self.world = world
        self.render_size = render_size
        self.failed: str | None = None
        self.rendered = 0
        self._local: Any = None
        self._procs: list[Any] = []
        self._queues: list[queue.Queue[np.ndarray | None]] = []
        self._tmp = tempfile.TemporaryDirectory(prefix="mentalist-front-")
        blocks = [p[lo : lo + FRONT_BLOCK] for p in poses for lo in range(0, len(p), FRONT_BLOCK)]
        self.workers = min(max(0, int(workers)), len(blocks))
        self._owner = [b % self.workers for b in range(len(blocks))] if self.workers else []
        self._block = 0
        w, h = render_size
        nbytes = w * h * 3
        # The worker must import this very `core` package, wherever the caller's cwd is.
        root = str(Path(__file__).resolve().parents[2])
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)}
        for k in range(self.workers):
            mine = [blk for b, blk in enumerate(blocks) if b % self.workers == k]
            path = Path(self._tmp.name) / f"poses_{k}.npy"
            np.save(path, np.concatenate(mine) if mine else np.empty((0, 3)))
            errors = open(Path(self._tmp.name) / f"stderr_{k}.txt", "wb")  # noqa: SIM115 - closed with the dir
            proc = subprocess.Popen(
                _worker_command(world_ref, w, h, path, self.renderer.name),
                stdout=subprocess.PIPE,
                stderr=errors,
                stdin=subprocess.DEVNULL,
                env=env,
            )
            q: queue.Queue[np.ndarray | None] = queue.Queue(maxsize=QUEUE_FRAMES)
            threading.Thread(target=_pump, args=(proc.stdout, nbytes, (h, w, 3), q), daemon=True).start()
            self._procs.append((proc, errors))
            self._queues.append(q)

    def frames(self, poses: np.ndarray) -> Any:
        """The images for the next task's poses (tasks in the order they were given), in order."""
        from core.stimuli.render import FrontCamera

        for lo in range(0, len(poses), FRONT_BLOCK):
            block = poses[lo : lo + FRONT_BLOCK]
            owner = self._owner[self._block] if self.workers else None
            self._block += 1
            for pose in block:
                image = None
                if owner is not None and self.failed is None:
                    image = self._queues[owner].get()
                    if image is None:
                        self.failed = self._why(owner)
                        self._stop()  # the other workers' frames would now come out of order
                if image is None:
                    if self._local is None:
                        self._local = FrontCamera(self.world, *self.render_size, self.renderer)
                    image = self._local.render(*map(float, pose))
                self.rendered += 1
                yield image

    def _why(self, k: int) -> str:
        proc, errors = self._procs[k]
        code = proc.wait()
        errors.flush()
        tail = Path(errors.name).read_text(errors="replace").strip().splitlines()[-1:] if errors.name else []
        return f"front-view worker {k} stopped early (exit code {code}{': ' + tail[0] if tail else ''})"

    def _stop(self) -> None:
        for proc, _ in self._procs:
            if proc.poll() is None:
                proc.terminate()
        for q in self._queues:  # unblock the pump threads, so that they see the end and exit
            while True:
                try:
                    q.get_nowait()
                except queue.Empty:
                    break

    def close(self) -> None:
        """Stop the workers and remove their files."""
        self._stop()
        for proc, errors in self._procs:
            proc.wait()
            errors.close()
        self._tmp.cleanup()
        if self._local is not None:
            self._local.close()


def _worker_command(world_ref: str, width: int, height: int, poses: Path, renderer: str = "tiny") -> list[str]:
    """The command line of one front-view render worker (see core.stimuli.render.serve_front)."""
    import sys

    return [sys.executable, "-m", "core.stimuli.render", world_ref, str(width), str(height), str(poses), renderer]


def _pump(stream: Any, nbytes: int, shape: tuple[int, int, int], q: queue.Queue[np.ndarray | None]) -> None:
    """Read fixed-size images from a worker's stdout into ``q``; None marks its end."""
    try:
        while len(data := stream.read(nbytes)) == nbytes:
            q.put(np.frombuffer(data, dtype=np.uint8).reshape(shape))
    except (OSError, ValueError):
        pass
    finally:
        q.put(None)


def export(
    src: Path,
    out_dir: Path,
    frames: Sequence[str] = ("intentional", "teleological", "mechanistic"),
    fps: int = 10,
    size: tuple[int, int] = (640, 480),
    progress: Progress | None = None,
    *,
    llm: str = "rules",
    tail: float = 2.0,
    front_scale: float = 1.0,
    workers: int = 2,
    renderer: str = "auto",
    burn_in: bool = False,
    plan_clock: bool = False,
) -> dict[str, Any]:
    """Export every task of the recording ``src`` as stimuli under ``out_dir`` (see the module doc).

    ``frames`` are the explanation frames to write words for; ``fps`` and ``size`` (even width
    and height) are the videos'. ``progress(done, total, label)`` is called as frames are
    encoded. ``llm`` is the narrator for the re-narrated frames; ``tail`` the seconds shown past
    a goal's end; ``front_scale`` the front camera's render size relative to ``size`` (1: native,
    the default; less is upscaled bilinearly); ``workers`` the processes that render the front
    view (0: all in this process); ``renderer`` the front camera's ("auto": EGL where it starts,
    see core.sim.renderer; the manifest names the one used); ``burn_in`` also writes each framed
    item's videos with its subtitles drawn in (``<frame>/plan_view.mp4``, ``<frame>/front_view.mp4``);
    ``plan_clock`` draws the video time on the plan view.

    Returns the top-level manifest plus ``out_dir`` and ``timings``.

    Raises:
        RecordingError: ``src`` is missing, empty or not an MCAP file.
        ExportError: ``out_dir`` cannot be written.
        ValueError: an unknown frame, or a size or fps that cannot be encoded.
    """
    from core.language.backends import make_backend
    from core.stimuli.render import PlanView, VideoWriter, yuv_size

    t_start = time.perf_counter()
    src, out_dir = Path(src), Path(out_dir)
    width, height = yuv_size(size)
    fps = int(fps)
    if fps < 1:
        raise ValueError(f"fps must be a positive integer, got {fps}")
    if isinstance(frames, str):  # one frame named alone, not a string of letters
        frames = [frames]
    want = list(dict.fromkeys(Frame.parse(str(f)) for f in frames))
    rec = _read(src)
    meta = rec.metadata
    t_read = time.perf_counter()
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExportError(f"{out_dir}: cannot create the output folder: {exc}") from exc

    tasks = find_tasks(rec.chat, rec.events, rec.end)
    if rec.truncated and tasks and tasks[-1].outcome == "recording_ended":
        tasks[-1].outcome = "truncated"
    notes: list[str] = []
    for i, task in enumerate(tasks):
        limit = tasks[i + 1].start if i + 1 < len(tasks) else rec.end
        task.end = min(task.end, rec.end)
        task.video_end = max(task.end, min(task.end + tail, limit))
    if len(rec.times) == 0:
        if tasks:
            notes.append("no /ground_truth poses were readable: no videos")
        tasks = []

    world_ref = meta.get("world", "")
    world: World | None
    try:
        world = load_world(world_ref) if world_ref else None
    except WorldError as exc:
        world = None
        notes.append(f"world {world_ref!r} not found ({exc}); plan view drawn from /map, no front view")

    # Every frame's words for the whole session, re-narrated where the recording did not say them.
    backend = make_backend(llm)
    try:
        seed = int(meta.get("seed", "0"))
    except ValueError:
        seed = 0
    recorded_frames = sorted({str(line.get("frame")) for line in rec.chat if line.get("role") == "robot"})
    chats: dict[str, list[dict[str, Any]]] = {}
    narration: dict[str, dict[str, Any]] = {}
    for frame in want:
        if recorded_frames in ([frame.value], []):
            chats[frame.value] = [dict(line) for line in rec.chat]
            narration[frame.value] = {"source": "recorded", "backend": meta.get("language_backend", "")}
        else:
            lines, problems = renarrate_lines(rec.chat, frame, backend.narrator, seed, rec.transitions)
            chats[frame.value] = lines
            narration[frame.value] = {"source": "renarrated", "backend": backend.describe(), "problems": problems}
            notes.extend(problems)
    session_dir = out_dir / "session"
    session_files: dict[str, dict[str, str]] = {}
    for frame, lines in chats.items():
        path = session_dir / f"{frame}.jsonl"
        _safe_write(path, _jsonl(lines))
        session_files[frame] = {"file": f"../session/{frame}.jsonl", "sha256": sha256_file(path)}

    t_words = time.perf_counter()
    # Video frame times, poses and the expected work, for the progress bar.
    plans = []
    for task in tasks:
        n = max(1, round((task.video_end - task.start) * fps))
        times = task.start + np.arange(n) / fps
        plans.append((task, times, _sample(rec, times)))
    total = 2 * sum(len(t) for _, t, _ in plans) or 1
    done = 0

    def tick(label: str, k: int = 1) -> None:
        nonlocal done
        done += k
        if progress is not None:
            progress(min(done, total), total, label)

    source = {"file": src.name, "sha256": sha256_file(src)}
    render_size = (
        max(16, 2 * round(width * front_scale / 2)),
        max(16, 2 * round(height * front_scale / 2)),
    )
    front = None
    choice = None
    if world is not None and plans:
        from core.sim.renderer import choose  # render: EGL where it starts, the choice named in the manifest

        choice = choose(renderer)
        if choice.notice:
            notes.append(choice.notice)
        front = _FrontFrames(world, world_ref, render_size, workers, [poses for _, _, poses in plans], choice)
    plan_view = PlanView((width, height), world, rec.grid, _extent(rec))
    task_entries = []
    sheet_rows: list[tuple[str, Any, Any]] = []  # render: the contact sheet, a frame of each view per task
    timing = {"plan_s": 0.0, "front_s": 0.0}
    try:
        for task, times, poses in plans:
            folder = out_dir / task.folder
            _clear_ours(folder)
            folder.mkdir(parents=True, exist_ok=True)
            plan_for = _plan_lookup(rec.plans, task)
            target = _target_xy(world, task.target)
            trail_pts = [(float(x), float(y)) for x, y, _ in poses]
            # Both videos are encoded frame by frame in step, so that progress moves evenly.
            plan_writer = VideoWriter(folder / "plan_view.mp4", fps, (width, height))
            front_writer = VideoWriter(folder / "front_view.mp4", fps, (width, height)) if front else None
            front_iter = front.frames(poses) if front else None
            burned = (
                _burn_in_writers(folder, want, chats, task, fps, (width, height), front is not None) if burn_in else []
            )
            current_plan: Any = None
            canvas: Any = None
            for k, t in enumerate(times):
                t0 = time.perf_counter()
                plan = plan_for(float(t))
                if canvas is None or plan is not current_plan:
                    current_plan = plan
                    canvas = plan_view.base(plan or (), target)
                    plan_view.trail(canvas, trail_pts[: k + 1])
                else:
                    plan_view.trail(canvas, trail_pts[k - 1 : k + 1])
                img = canvas.copy()
                plan_view.robot(img, *map(float, poses[k]))
                if plan_clock:  # render: the optional time stamp
                    plan_view.timestamp(img, k / fps)
                plan_rgb = np.asarray(img)
                plan_writer.write(plan_rgb)
                timing["plan_s"] += time.perf_counter() - t0
                tick(f"task {task.index}/{len(tasks)}: plan view")
                front_rgb = None
                if front_iter is not None and front_writer is not None:
                    t0 = time.perf_counter()
                    front_rgb = next(front_iter)
                    front_writer.write(front_rgb)
                    timing["front_s"] += time.perf_counter() - t0
                    tick(f"task {task.index}/{len(tasks)}: front view")
                for captions, plan_out, front_out in burned:  # render: --burn-in
                    plan_out.write(captions.burn(plan_rgb, k / fps))
                    if front_out is not None and front_rgb is not None:
                        front_out.write(captions.burn(front_rgb, k / fps))
                if k == len(times) // 2:
                    label = f"Task {task.index}: {task.command or task.target} ({task.outcome})"
                    sheet_rows.append((label, img, None if front_rgb is None else front_rgb.copy()))
            plan_frames = plan_writer.close()
            front_frames = front_writer.close() if front_writer else 0
            for _, plan_out, front_out in burned:
                plan_out.close()
                if front_out is not None:
                    front_out.close()
            if front_writer is None:
                tick(f"task {task.index}/{len(tasks)}: no front view", len(times))
            final = canvas.copy() if canvas is not None else plan_view.base()
            plan_view.trail(final, trail_pts)
            plan_view.robot(final, trail_pts[0][0], trail_pts[0][1], float(poses[0][2]), color=(150, 150, 150))
            plan_view.robot(final, *map(float, poses[-1]))
            plan_view.caption(final, f"Task {task.index}: {task.command or task.target} ({task.outcome})")
            final.save(folder / "trajectory.png")
            entry = _write_task(
                folder,
                task,
                rec,
                meta,
                source,
                want,
                chats,
                narration,
                session_files,
                fps,
                (width, height),
                plan_frames,
                front_frames,
                render_size if front else None,
                world is not None,
                choice.name if front and choice else None,
                bool(burned),
            )
            task_entries.append(entry)
    except OSError as exc:
        raise ExportError(f"{out_dir}: writing the export failed: {exc}") from exc
    finally:
        if front is not None:
            front.close()
            if front.failed:
                notes.append(f"{front.failed}; the rest was rendered in the main process")

    if sheet_rows:  # render: the contact sheet
        from core.stimuli.contact_sheet import contact_sheet

        contact_sheet(sheet_rows, out_dir / "contact_sheet.png")
    total_s = time.perf_counter() - t_start
    n_frames = sum(len(t) for _, t, _ in plans)
    manifest = {
        **_manifest_header(source, meta),
        "frames": [f.value for f in want],
        "narration": narration,
        "fps": fps,
        "size": [width, height],
        "front_render_size": list(render_size) if front else None,
        "renderer": choice.name if front and choice else None,  # render: "egl" or "tiny"
        "burn_in": bool(burn_in),
        "contact_sheet": "contact_sheet.png" if sheet_rows else None,
        "session": session_files,
        "tasks": task_entries,
        "truncated": rec.truncated,
        "notes": notes,
    }
    _safe_write(out_dir / "manifest.json", json.dumps(_top_level(manifest), ensure_ascii=False, indent=2) + "\n")
    return {
        **manifest,
        "out_dir": str(out_dir),
        "timings": {
            "total_s": total_s,
            "read_s": t_read - t_start,
            "words_s": t_words - t_read,
            "videos_s": time.perf_counter() - t_words,
            "frames_per_view": n_frames,
            "plan_view_fps": n_frames / timing["plan_s"] if timing["plan_s"] else None,
            "front_view_wait_and_encode_s": timing["front_s"],
            "front_frames_rendered": front.rendered if front is not None else 0,
            "overall_fps_per_view": n_frames / total_s if total_s else None,
        },
    }


def _clear_ours(folder: Path) -> None:
    """Remove what an earlier export wrote in ``folder`` (only our names), so the manifest lists no stale files."""
    names = ["plan_view.mp4", "front_view.mp4", "trajectory.png", "manifest.json"]
    names += [f"{f.value}/{n}" for f in Frame for n in ("transcript.json", "subtitles.srt", "subtitles.vtt")]
    names += [f"{f.value}/{n}" for f in Frame for n in ("plan_view.mp4", "front_view.mp4")]  # render: burn-in
    for name in names:
        (folder / name).unlink(missing_ok=True)


def _top_level(manifest: dict[str, Any]) -> dict[str, Any]:
    top = dict(manifest)
    top["session"] = {f: {**v, "file": v["file"].removeprefix("../")} for f, v in manifest["session"].items()}
    top["tasks"] = [
        {k: e[k] for k in ("index", "folder", "command", "target", "start", "end", "outcome", "duration")}
        for e in manifest["tasks"]
    ]
    return top


def _manifest_header(source: Any, meta: dict[str, str]) -> dict[str, Any]:
    """What every manifest (the top level's and each task's) says about the recording."""
    return {
        "format": FORMAT,
        "source": source,
        "world": meta.get("world", ""),
        "seed": meta.get("seed", ""),
        "scenario": meta.get("scenario", ""),
        "recorded_frame": meta.get("frame", ""),
        "language": _language(meta),
    }


def _language(meta: dict[str, str]) -> dict[str, str]:
    return {
        "backend": meta.get("language_backend", ""),
        "model": meta.get("language_model", ""),
        "model_sha256": meta.get("language_model_sha256", ""),
    }


def _safe_write(path: Path, text: str) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise ExportError(f"{path}: cannot write: {exc}") from exc


def _extent(rec: _Recorded) -> tuple[float, float, float, float] | None:
    if not len(rec.poses):
        return None
    xs, ys = rec.poses[:, 0], rec.poses[:, 1]
    return float(xs.min()) - 2, float(xs.max()) + 2, float(ys.min()) - 2, float(ys.max()) + 2


def _target_xy(world: World | None, target: str | None) -> tuple[float, float] | None:
    if world is None or not target:
        return None
    wp = next((w for w in world.waypoints if w.id == target), None)
    return (wp.pose.x, wp.pose.y) if wp else None


def _plan_lookup(
    plans: list[tuple[float, list[tuple[float, float]]]], task: Task
) -> Callable[[float], list[tuple[float, float]] | None]:
    """The plan shown at time t: the latest made for this task so far (the first one from the start:
    the planner runs in the tick after the command)."""
    mine = [(t, poses) for t, poses in plans if task.start - 1e-6 <= t <= task.end + 1e-6]

    def at(t: float) -> list[tuple[float, float]] | None:
        current = mine[0][1] if mine else None
        for tp, poses in mine:
            if tp <= t + 1e-9:
                current = poses
            else:
                break
        return current

    return at


def _write_task(
    folder: Path,
    task: Task,
    rec: _Recorded,
    meta: dict[str, str],
    source: dict[str, str],
    want: list[Frame],
    chats: dict[str, list[dict[str, Any]]],
    narration: dict[str, dict[str, Any]],
    session_files: dict[str, dict[str, str]],
    fps: int,
    size: tuple[int, int],
    plan_frames: int,
    front_frames: int,
    render_size: tuple[int, int] | None,
    has_world: bool,
    renderer: str | None = None,
    burned_in: bool = False,
) -> dict[str, Any]:
    """Write one task's transcripts, subtitles and manifest; returns its entry for the index."""
    items: dict[str, Any] = {"bare": {"plan_view": "plan_view.mp4"}}
    if front_frames:
        items["bare"]["front_view"] = "front_view.mp4"
    for frame in want:
        lines = _task_lines(chats, frame, task)
        fdir = folder / frame.value
        _write_json(
            fdir / "transcript.json",
            {
                "frame": frame.value,
                "task": task.index,
                "video_start": task.start,
                "narration": narration[frame.value],
                "session_transcript": session_files[frame.value]["file"].replace("../", "../../"),
                "lines": lines,
            },
        )
        cue_list = cues(lines, task.start)
        (fdir / "subtitles.srt").write_text(srt(cue_list), encoding="utf-8")
        (fdir / "subtitles.vtt").write_text(vtt(cue_list), encoding="utf-8")
        items[frame.value] = {
            **items["bare"],
            "transcript": f"{frame.value}/transcript.json",
            "subtitles_srt": f"{frame.value}/subtitles.srt",
            "subtitles_vtt": f"{frame.value}/subtitles.vtt",
            "utterances": sum(1 for line in lines if line.get("role") == "robot"),
        }
        if burned_in:  # render: the same item with its subtitles drawn into the videos
            items[frame.value]["burned_in"] = {
                view: f"{frame.value}/{view}.mp4" for view in ("plan_view", "front_view") if view in items["bare"]
            }
    duration = plan_frames / fps
    entry = {
        "index": task.index,
        "folder": task.folder,
        "command": task.command,
        "target": task.target,
        "start": task.start,
        "end": _finite(task.end),
        "outcome": task.outcome,
        "duration": duration,
    }
    manifest = {
        **_manifest_header(source, meta),
        "task": {
            "index": task.index,
            "command": task.command,
            "target": task.target,
            "goal_ids": task.goal_ids,
            "start": task.start,
            "end": _finite(task.end),
            "outcome": task.outcome,
            "detail": task.detail,
            "task_duration": _finite(task.end - task.start),
        },
        "video": {
            "start": task.start,
            "end": task.start + duration,
            "duration": duration,
            "fps": fps,
            "size": list(size),
            "codec": "h264",
            "pix_fmt": "yuv420p",
            "plan_view": {"file": "plan_view.mp4", "frames": plan_frames, "map": "world" if has_world else "/map"},
            "front_view": (
                {
                    "file": "front_view.mp4",
                    "frames": front_frames,
                    "render_size": list(render_size or size),
                    "renderer": renderer,
                }
                if front_frames
                else None
            ),
        },
        "frames": [f.value for f in want],
        "items": items,
        "session_transcripts": session_files,
        # The damage that cut this task short, if it did; the recording's state beside it.
        "truncated": rec.truncated if task.outcome == "truncated" else None,
        "recording_truncated": rec.truncated,
    }
    manifest["files"] = {
        p.relative_to(folder).as_posix(): sha256_file(p)
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != "manifest.json"
    }
    _write_json(folder / "manifest.json", manifest)
    return entry


def _task_lines(chats: dict[str, list[dict[str, Any]]], frame: Frame, task: Task) -> list[dict[str, Any]]:
    """The chat lines of ``task`` in ``frame`` shown in its videos, with their video times."""
    return [
        {**line, "video_t": round(float(line.get("t", 0.0)) - task.start, 6)}
        for line in chats[frame.value][task.chat_start : task.chat_end]
        if float(line.get("t", 0.0)) <= task.video_end + 1e-6
    ]


def _burn_in_writers(
    folder: Path,
    want: list[Frame],
    chats: dict[str, list[dict[str, Any]]],
    task: Task,
    fps: int,
    size: tuple[int, int],
    with_front: bool,
) -> list[tuple[Any, Any, Any]]:
    """render: per frame, its captions and the writers of ``<frame>/plan_view.mp4`` (and front_view.mp4)."""
    from core.stimuli.captions import Captions
    from core.stimuli.render import VideoWriter

    out = []
    for frame in want:
        (folder / frame.value).mkdir(parents=True, exist_ok=True)
        captions = Captions(cues(_task_lines(chats, frame, task), task.start), size)
        plan = VideoWriter(folder / frame.value / "plan_view.mp4", fps, size)
        front = VideoWriter(folder / frame.value / "front_view.mp4", fps, size) if with_front else None
        out.append((captions, plan, front))
    return out


__all__ = ["FORMAT", "ExportError", "Task", "cues", "export", "find_tasks", "srt", "vtt"]
