"""The work of one item, as pure functions: inputs in, file bytes out.

Each job returns ``{"files": {name: bytes}, "info": {...}, "log": {...}}``; it writes nothing
where the build can see it (the driver writes the files, so a job may run in this process, a
pool worker or a Ray worker on another machine). ``info`` is deterministic and may go into
item files; ``log`` holds wall-clock figures (times, model latencies) for the build log only.

* :func:`simulate` plays a task's scripted session once, with the study's backend making the
  decisions and narrating, and returns its behaviour (``behaviour.json``) and its recording.
* :func:`narrate` re-narrates that behaviour's chat in one frame with the study's backend
  (:func:`core.stimuli.renarrate.renarrate_lines`): its transcript (the subtitles come once every
  frame is narrated: :func:`core.stimuli.matching.match_set`).
* :func:`render` draws one view's video (``plan``, ``front``) or the trajectory figure; given a
  frame's subtitle cues, the same video with them burned in (the study's ``burn_in``).
"""

from __future__ import annotations

import itertools
import math
import re
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from core.formats.behaviour import Behaviour
from core.formats.stimulus_set import TRAJECTORY, TRANSCRIPT, VIEW_FILES
from core.formats.transcript import WALL_CLOCK_FIELDS, transcript_bytes

BEHAVIOUR_TOPICS = {"/ground_truth", "/plan", "/chat", "/events", "/bdi/transition"}
RENDERS = ("plan", "front", "trajectory")
BEHAVIOUR_FILE = "behaviour.json"
RENDER_FILES = {**VIEW_FILES, "trajectory": TRAJECTORY}
_BACKENDS: dict[str, Any] = {}  # one backend per model spec and process: a model loads once
_CAMERA: dict[tuple[str, int, int, str], Any] = {}  # this process's front camera (one at most), by what it draws


def _yaw(q: Any) -> float:
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


def _split_wall_clock(line: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    kept = {k: v for k, v in line.items() if k not in WALL_CLOCK_FIELDS}
    return kept, {k: line[k] for k in WALL_CLOCK_FIELDS if k in line}


def read_behaviour(recording: Path) -> tuple[Behaviour, list[dict[str, Any]]]:
    """A recording's behaviour (poses, plans, chat, events, transitions) and its lines' latencies."""
    from core.recording.reader import read_messages, read_metadata

    meta = {k: v for k, v in read_metadata(recording).items() if k != "created_unix"}
    poses: list[list[float]] = []
    plans: list[list[Any]] = []
    chat: list[dict[str, Any]] = []
    events: list[dict[str, Any]] = []
    transitions: list[dict[str, Any]] = []
    latencies: list[dict[str, Any]] = []
    end = 0.0
    for m in read_messages(recording, topics=BEHAVIOUR_TOPICS):
        end = max(end, m.t)
        if m.topic == "/ground_truth":
            p = m.msg.pose.pose
            poses.append([m.t, p.position.x, p.position.y, _yaw(p.orientation)])
        elif m.topic == "/plan":
            plans.append([m.t, [[q.pose.position.x, q.pose.position.y] for q in m.msg.poses]])
        elif m.payload is not None and m.topic == "/chat":
            line, wall = _split_wall_clock(m.payload)
            chat.append(line)
            if wall:
                latencies.append({"t": line.get("t"), **wall})
        elif m.payload is not None:
            (events if m.topic == "/events" else transitions).append(m.payload)
    behaviour = Behaviour(
        world=meta.get("world", ""),
        seed=int(meta.get("seed", "0") or 0),
        end=end,
        metadata=meta,
        poses=poses,
        plans=plans,
        chat=chat,
        events=events,
        transitions=transitions,
    )
    return behaviour, latencies


def scenario_of(spec: dict[str, Any]) -> Any:
    """The scenario a task spec (:meth:`StudyTask.spec`) describes."""
    from core.session.scenario import parse_scenario

    steps = [{s["kind"]: s["value"], "timeout": s["timeout"]} for s in spec["steps"]]
    data = {"name": spec["id"], "world": spec["world"], "seed": spec["seed"], "steps": steps}
    return parse_scenario(data, f"task {spec['id']}")


def check_model(loaded: str, declared: str, where: str) -> None:
    """Raise unless this worker's model file is the one the build declared (its sha256, ``declared``;
    "" when no model file is involved): a node on which the embedded model's Q8_0 copy cannot be kept
    loads the shipped file, whose words are not the declared model's (core.language.llm.requantize)."""
    if declared and loaded != declared:
        raise RuntimeError(
            f"{where}: this worker loaded a model file with sha256 {loaded[:12] or '(none)'}, the build "
            f"declares {declared[:12]}; give it a writable $MENTALIST_CACHE_DIR (for the Q8_0 copy) "
            "or build with the same model file everywhere"
        )


def simulate(spec: dict[str, Any], llm: str, frame: str, model_sha256: str = "") -> dict[str, Any]:
    """Play the task's session once (fast, reproducible: the sim waits for the model)."""
    from core.session.script import run_script

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="mentalist-study-sim-") as tmp:
        rec = Path(tmp) / "recording.mcap"
        result = run_script(scenario_of(spec), frame=frame, seed=spec["seed"], llm=llm, fast=True, out=rec)
        if result.recording_error:
            raise RuntimeError(f"task {spec['id']}: the recording failed: {result.recording_error}")
        behaviour, latencies = read_behaviour(rec)
        check_model(behaviour.metadata.get("language_model_sha256", ""), model_sha256, f"task {spec['id']}")
        recording = rec.read_bytes()
    info = {
        "sim_time": round(result.sim_time, 6),
        "timeouts": result.timeouts,
        "user_lines": sum(1 for line in behaviour.chat if line.get("role") == "user"),
        "robot_lines": sum(1 for line in behaviour.chat if line.get("role") == "robot"),
    }
    log = {"wall_s": time.perf_counter() - t0, "backend": result.backend, "latencies": latencies}
    files = {BEHAVIOUR_FILE: behaviour.to_bytes(), "recording.mcap": recording}
    return {"files": files, "info": info, "log": log}


def study_backend(llm: str) -> Any:
    """This process's backend for ``llm``, built once (a model is loaded once per process)."""
    if llm not in _BACKENDS:
        from core.language.backends import make_backend
        from core.session.builder import FAST_TIMEOUT

        # A build has no participant waiting: let every line take the time a cold prompt needs
        # rather than fall back to the rules on a wall-clock timeout (which would not reproduce).
        backend = make_backend(llm, decision_timeout=FAST_TIMEOUT, narration_timeout=FAST_TIMEOUT)
        for layer in (backend.interpreter, backend.narrator):
            if hasattr(layer, "wait_cold"):
                layer.wait_cold = True
        _BACKENDS[llm] = backend
    return _BACKENDS[llm]


def narrate(
    behaviour: dict[str, Any],
    frame: str,
    llm: str,
    backend: Any = None,
    model_sha256: str = "",
    language: str = "en",
    user_text: list[str] | None = None,
) -> dict[str, Any]:
    """The task's whole chat in ``frame``, every robot line regenerated by the study's backend
    (``backend``, or this process's :func:`study_backend`), which must load the declared model file.
    ``language``: the item's; another than English is said by the backend's narrator in it (its prompts or phrasings).
    ``user_text``: the study file's text in that language of each say step, in order: the user's lines
    show it (``text``) and keep the English words the command layer read (``command``)."""
    from core.language.past import quotable
    from core.stimuli.renarrate import renarrate_lines

    t0 = time.perf_counter()
    backend = backend if backend is not None else study_backend(llm)
    check_model(backend.model_hash, model_sha256, f"narrating in {frame}")
    narrator = backend.narrator if language == "en" else backend.narrator.in_language(language)
    lines, problems = renarrate_lines(
        behaviour["chat"], frame, narrator, behaviour["seed"], behaviour.get("transitions", ())
    )
    kept, latencies = [], []
    said, shown = iter(user_text or ()), {}  # shown: the English words quoted -> the language's text
    for line in lines:
        line, wall = _split_wall_clock(line)
        if language != "en" and line.get("role") == "robot":
            line = {**line, "text": _requoted(str(line.get("text", "")), shown), "language": language}
        elif user_text is not None and line.get("role") == "user":
            text = next(said, None)
            if text is None:
                raise ValueError(f"the chat has more user lines than the task's {len(user_text)} say step text(s)")
            shown[quotable(str(line.get("text", "")))] = quotable(text)
            line = {**line, "text": text, "command": line.get("text", ""), "language": language}
        kept.append(line)
        if wall and line.get("role") == "robot":
            latencies.append({"t": line.get("t"), **wall})
    # The subtitles come once every frame is narrated: each line shown as long in every frame
    # (core.stimuli.matching.match_set).
    files = {TRANSCRIPT: transcript_bytes(kept)}
    sources: dict[str, int] = {}
    for line in kept:
        if line.get("role") == "robot":
            sources[str(line.get("source"))] = sources.get(str(line.get("source")), 0) + 1
    info = {"robot_lines": sum(sources.values()), "sources": sources, "problems": problems}
    return {"files": files, "info": info, "log": {"wall_s": time.perf_counter() - t0, "latencies": latencies}}


def _requoted(text: str, shown: dict[str, str]) -> str:
    """A robot line with the user's words it quotes back (“...”, core.language.past.quotable) in the
    language the user's lines are shown in, where the study file gave them."""
    return re.sub(r"“([^”]*)”", lambda m: f"“{shown.get(m.group(1), m.group(1))}”", text) if shown else text


def _targets(events: list[dict[str, Any]]) -> list[tuple[float, float, str | None]]:
    """(start, end, waypoint id) of every goal, from its acceptance to its end."""
    out: list[tuple[float, float, str | None]] = []
    open_goals: dict[Any, tuple[float, str | None]] = {}
    for ev in events:
        kind, payload, t = ev.get("type"), ev.get("payload") or {}, float(ev.get("t", 0.0))
        gid = payload.get("goal_id")
        if kind == "goal_accepted" and gid not in open_goals:
            open_goals[gid] = (t, payload.get("target"))
        elif kind in ("goal_reached", "goal_aborted", "goal_canceled") and gid in open_goals:
            start, target = open_goals.pop(gid)
            out.append((start, t, target))
    out += [(start, math.inf, target) for start, target in open_goals.values()]
    return out


def frame_times(end: float, fps: int, start: float = 0.0) -> np.ndarray:
    """The video frame times: from ``start`` (the session's start, or an export task's command) to ``end``."""
    times = np.arange(max(1, round((end - start) * fps))) / fps
    return start + times if start else times


def video_frames(behaviour: dict[str, Any], fps: int) -> int:
    """The frames of a video of ``behaviour`` (a render input: its ``start``, 0 by default, to its ``end``)."""
    return len(frame_times(float(behaviour["end"]), fps, float(behaviour.get("start", 0.0))))


def _poses_at(behaviour: dict[str, Any], times: np.ndarray) -> np.ndarray:
    arr = np.asarray(behaviour["poses"], dtype=float).reshape(-1, 4)
    out = np.empty((len(times), 3))
    if not len(arr):
        spawn = _world(behaviour).spawn
        out[:] = (spawn.x, spawn.y, spawn.yaw)
        return out
    yaw = np.unwrap(arr[:, 3])  # so that interpolation turns the short way
    for k, col in enumerate((arr[:, 1], arr[:, 2], yaw)):
        out[:, k] = np.interp(times, arr[:, 0], col)
    out[:, 2] = (out[:, 2] + math.pi) % (2 * math.pi) - math.pi
    return out


def _world(behaviour: dict[str, Any]) -> Any:
    """The behaviour's world; None for an export whose world is not there (``world`` empty)."""
    from core.world import load_world

    return load_world(behaviour["world"]) if behaviour["world"] else None


def front_camera(world: str, size: tuple[int, int], renderer: str) -> Any:
    """This process's front camera in ``world`` at ``size``, kept from one job to the next: the
    segments a worker renders in a row share its PyBullet client, EGL context and compiled shaders.

    One camera at a time: the one before is closed first. With two EGL clients alive in one
    process, the first draws wrongly once the second exists (measured: a small-house front view
    came out with the bookstore's floor and a black slab), so a worker that moves to another
    world or size starts afresh, as a new process would. Its image is a function of the pose
    alone (:meth:`core.stimuli.render.FrontCamera.render`), so what it drew for an earlier job
    does not change a later one's frames.
    """
    from core.stimuli.render import FrontCamera
    from core.world import load_world

    key = (world, int(size[0]), int(size[1]), renderer)
    camera = _CAMERA.get(key)
    if camera is None:
        for old in _CAMERA.values():
            old.close()
        _CAMERA.clear()
        camera = FrontCamera(load_world(world), key[1], key[2], renderer)
        if camera.renderer != renderer:
            camera.close()
            raise RuntimeError(
                f"the {renderer} renderer did not start in this worker ({camera.render_notice}); "
                "its front view would differ from the other workers'"
            )
        _CAMERA[key] = camera
    return camera


def close_cameras() -> None:
    """Close this process's front camera (a job run in the driver's own process leaves it open)."""
    for camera in _CAMERA.values():
        camera.close()
    _CAMERA.clear()


def spans(frames: int, most: int) -> list[list[int]]:
    """A video of ``frames`` frames cut into segments of at most ``most``, as even as can be.

    The cut depends on the video alone (never on the number of workers), so a set built by any
    number of workers joins the same segments into the same bytes.
    """
    count = max(1, math.ceil(frames / max(1, most)))
    bounds = [round(i * frames / count) for i in range(count + 1)]
    return [[a, b] for a, b in itertools.pairwise(bounds)]


def render(
    behaviour: dict[str, Any],
    what: str,
    fps: int,
    size: tuple[int, int],
    renderer: str = "tiny",
    cues: list[Any] | None = None,
    span: list[int] | None = None,
    title: str | None = None,
) -> dict[str, Any]:
    """One view's video of the behaviour (``plan``, ``front``), or the ``trajectory`` figure.

    The video runs from the behaviour's ``start`` (0, the session's start, unless an export's task
    says otherwise) to its ``end``. The front view is rendered at ``size`` itself by ``renderer``
    (``egl`` or ``tiny``, chosen by the driver for every worker alike: a worker where it does not
    start fails the job rather than make other bytes). ``cues`` (start, end, text in video
    seconds): the video with them burned in. ``span`` (first, end): only those frames of the
    video, a segment that :func:`core.stimuli.video.concat_mp4` joins to the others (see
    :func:`spans`). ``title``: a caption under the trajectory figure.
    """
    from core.stimuli.captions import Captions

    t0 = time.perf_counter()
    times = frame_times(float(behaviour["end"]), fps, float(behaviour.get("start", 0.0)))
    poses = _poses_at(behaviour, times)
    first, stop = (int(span[0]), int(span[1])) if span is not None else (0, len(times))
    if not 0 <= first < stop <= len(times):
        raise ValueError(f"frames {first}..{stop} are not within the video's {len(times)}")
    if what not in RENDERS:
        raise ValueError(f"unknown render {what!r}: one of {', '.join(RENDERS)}")
    name = RENDER_FILES[what]
    captions = Captions([tuple(c) for c in cues], size) if cues is not None else None
    with tempfile.TemporaryDirectory(prefix="mentalist-study-render-") as tmp:
        path = Path(tmp) / name
        if what == "trajectory":
            _draw_trajectory(path, behaviour, size, poses, title)
        else:
            from core.stimuli.render import VideoWriter

            draw = _plan_frames if what == "plan" else _front_frames
            frames = draw(behaviour, size, renderer, times, poses, first, stop)
            with VideoWriter(path, fps, size) as writer:
                for k, rgb in zip(range(first, stop), frames, strict=True):
                    writer.write(captions.burn(rgb, k / fps) if captions is not None else rgb)
        data = path.read_bytes()
    info = {"frames": stop - first if what != "trajectory" else 1, "duration": (stop - first) / fps}
    return {"files": {name: data}, "info": info, "log": {"wall_s": time.perf_counter() - t0}}


def _plan_view(behaviour: dict[str, Any], size: tuple[int, int]) -> Any:
    """The plan view's drawer: the world's map, or (an export without its world) the driven extent."""
    from core.stimuli.render import PlanRenderer

    extent = behaviour.get("extent")
    return PlanRenderer(size, _world(behaviour), extent=tuple(extent) if extent else None)


def _draw_trajectory(
    path: Path, behaviour: dict[str, Any], size: tuple[int, int], poses: np.ndarray, title: str | None
) -> None:
    view = _plan_view(behaviour, size)
    img = view.base()
    view.trail(img, [(float(x), float(y)) for x, y, _ in poses])
    view.robot(img, float(poses[0][0]), float(poses[0][1]), float(poses[0][2]), color=(150, 150, 150))
    view.robot(img, *map(float, poses[-1]))
    if title:
        view.caption(img, title)
    img.save(path, format="PNG")


def _plan_frames(
    behaviour: dict[str, Any], size: tuple[int, int], renderer: str, times: Any, poses: Any, first: int, stop: int
) -> Any:
    """The plan view's frames ``first`` to ``stop``: the map, the current plan and goal, the trail, the robot."""
    view = _plan_view(behaviour, size)
    world = view.world
    targets = _targets(behaviour["events"])
    xy = {w.id: (w.pose.x, w.pose.y) for w in world.waypoints} if world is not None else {}
    plans = behaviour["plans"]
    trail = [(float(x), float(y)) for x, y, _ in poses]
    key, canvas, p = None, None, 0
    for k in range(first, stop):
        t = times[k]
        while p < len(plans) and plans[p][0] <= t + 1e-9:
            p += 1
        target = next((xy.get(g) for a, b, g in targets if a <= t + 1e-9 <= b + 1e-9), None)
        if canvas is None or (p, target) != key:
            key = (p, target)
            canvas = view.base(plans[p - 1][1] if p else (), target)
            view.trail(canvas, trail[: k + 1])
        else:
            view.trail(canvas, trail[k - 1 : k + 1])
        img = canvas.copy()
        view.robot(img, *map(float, poses[k]))
        yield np.asarray(img)


def _front_frames(
    behaviour: dict[str, Any], size: tuple[int, int], renderer: str, times: Any, poses: Any, first: int, stop: int
) -> Any:
    """The front camera's frames ``first`` to ``stop``, at the recorded poses."""
    camera = front_camera(behaviour["world"], size, renderer)
    for k in range(first, stop):
        x, y, yaw = poses[k]
        yield camera.render(float(x), float(y), float(yaw))


__all__ = [
    "BEHAVIOUR_FILE",
    "RENDERS",
    "RENDER_FILES",
    "close_cameras",
    "frame_times",
    "front_camera",
    "narrate",
    "read_behaviour",
    "render",
    "simulate",
    "spans",
    "video_frames",
]
