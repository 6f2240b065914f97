"""Benchmark of the front view's renderers: moderngl (light baked once) against PyBullet's EGL plugin and TinyRenderer.

Three figures, each in CPU seconds (user + system, the process and its children) beside the wall
time, because other work shares the machine's cores and stretches the wall clock:

- *front frames per CPU-second*: the same frames for every renderer, the front view of the 56 s
  export task (small house, "Go to the desk", see ``bench/export.py``) at 10 fps, 640x480, every
  ``STRIDE``-th frame. Each renderer draws them in a child process of its own with one llvmpipe
  thread (``LP_NUM_THREADS=1``), as a build's render worker does; the start-up (the client, the
  bake, the first frame's shader compiles) is timed apart. Target: moderngl at least 10x the EGL plugin.
  Every frame is drawn (each pose is nudged 1 mm, so none is the pose just drawn). Beside it, moderngl
  over every frame of the task as the export asks for them, where a still robot's pose reuses the
  image just drawn (drawn / asked, and CPU per asked frame), and the CPU of each of moderngl's passes
  with two floors of llvmpipe (a clear with its read-back, one full-screen pass of one texel fetch).
- *export of the 56 s task*, both views, 640x480, 10 fps, two workers, with moderngl (and with the
  EGL plugin beside it). Target: under 10 s on 2 cores.
- *``studies/paper.toml`` from nothing*: ``mentalist stimuli build studies/paper.toml`` into an
  empty folder with the baked light maps removed first. Target: under 60 s on 2 cores. Not in
  ``--quick`` (it takes a minute or more).
"""

from __future__ import annotations

import json
import math
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.figures import Figure, figure

GROUP = "render"
STRIDE = 4  # every 4th frame of the task's 10 fps video: 140 frames of the 56 s task
SIZE = (640, 480)
RENDERERS = ("moderngl", "pybullet-egl", "tiny")


def _cpu() -> float:
    """CPU seconds of this process and its waited-for children so far (user + system)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _recording(tmp: Path, quick: bool) -> Path:
    """The export benchmark's recording (not timed)."""
    from bench.export import _scenario
    from core.session.scenario import parse_scenario
    from core.session.script import run_script

    src = tmp / "session.mcap"
    run_script(parse_scenario(_scenario(quick), "bench_render"), fast=True, out=src)
    return src


def _poses(src: Path, stride: int = STRIDE) -> list[list[float]]:
    """The front view's poses of the recording's first task, at the export's 10 fps, every ``stride``-th."""
    from core.stimuli.recorded import Recorded
    from core.stimuli.study import jobs
    from core.stimuli.tasks import find_tasks

    rec = Recorded.read(src)
    task = find_tasks(rec.chat, rec.events, rec.end)[0]
    times = jobs.frame_times(min(task.end + 2.0, rec.end), 10, task.start)  # as the export's video of it
    return [[float(v) for v in pose] for pose in rec.sample(times[::stride])]


def _frames_child(renderer: str, poses: list[list[float]], nudge: bool = True) -> dict[str, float]:
    """Draw ``poses`` with ``renderer`` in a child process; its start-up and per-frame CPU and wall times.

    ``nudge``: each pose moved 1 mm first, so that no frame is the pose just drawn and every one is
    drawn (the per-frame figure); without it the camera reuses the image of a pose it has just drawn
    (the robot standing still), as a build does. ``drawn`` counts the frames drawn after the first.
    """
    code = (
        "import json, sys, time\n"
        "from core.stimuli.render import FrontCamera\n"
        "from core.world import load_world\n"
        "req = json.load(sys.stdin)\n"
        "c0, t0 = time.process_time(), time.perf_counter()\n"
        "cam = FrontCamera(load_world('small_house'), *req['size'], req['renderer'])\n"
        "cam.render(*req['poses'][0])\n"
        "c1, t1 = time.process_time(), time.perf_counter()\n"
        "for pose in req['poses'][1:]:\n"
        "    cam.render(pose[0] + req['nudge'], pose[1], pose[2])\n"
        "c2, t2 = time.process_time(), time.perf_counter()\n"
        "print('RESULT', json.dumps({'renderer': cam.renderer, 'start_cpu': c1 - c0, 'start_wall': t1 - t0,"
        " 'cpu': c2 - c1, 'wall': t2 - t1, 'frames': len(req['poses']) - 1, 'drawn': cam.rendered - 1}))\n"
    )
    request = {"renderer": renderer, "size": list(SIZE), "poses": poses, "nudge": 1e-3 if nudge else 0.0}
    return _child(code, request, renderer)


def _child(code: str, request: dict, what: str) -> dict:
    """Run ``code`` in a child process with one llvmpipe thread, ``request`` on its stdin; its RESULT line."""
    from core.paths import source_root

    env = {**os.environ, "LP_NUM_THREADS": "1", "PYTHONPATH": str(source_root())}
    done = subprocess.run(
        [sys.executable, "-c", code], input=json.dumps(request), capture_output=True, text=True, env=env, timeout=900
    )
    line = next((ln for ln in done.stdout.splitlines() if ln.startswith("RESULT ")), None)
    if line is None:
        raise RuntimeError(f"the {what} frames failed: {done.stderr[-400:]}")
    return json.loads(line[len("RESULT ") :])


def pass_costs(pose: list[float]) -> list[Figure]:
    """CPU ms of each pass of one moderngl frame (640x480, one llvmpipe thread) and llvmpipe's floors."""
    code = (
        "import json, math, sys\n"
        "import numpy as np\n"
        "from core.sim import moderngl_renderer as gl\n"
        "from core.sim.simulator import CAMERA_HFOV, camera_eye\n"
        "from core.world import load_world\n"
        "req = json.load(sys.stdin)\n"
        "(w, h), pose = req['size'], req['pose']\n"
        "eye, target = camera_eye(*pose)\n"
        "view = gl.look_at(np.asarray(eye), np.asarray(target), np.array([0.0, 0.0, 1.0]))\n"
        "vfov = 2 * math.degrees(math.atan(math.tan(CAMERA_HFOV / 2) * h / w))\n"
        "scene = gl.Scene(load_world('small_house'))\n"
        "costs = scene.pass_costs(view, gl.perspective(vfov, w / h, 0.02, 30.0), w, h, req['repeat'])\n"
        "print('RESULT', json.dumps(costs))\n"
    )
    costs = _child(code, {"size": list(SIZE), "pose": pose, "repeat": 30}, "moderngl pass")
    what = f"{SIZE[0]}x{SIZE[1]}, one llvmpipe thread, CPU"
    return [figure(GROUP, f"moderngl {name} ({what})", ms, "ms") for name, ms in costs.items()]


def front_frames(poses: list[list[float]], every: list[list[float]]) -> list[Figure]:
    """Frames per CPU-second of each renderer over the same poses, every one drawn, and moderngl's ratio to
    the EGL plugin's; then moderngl over ``every`` frame of the task as the export asks for them, the image of
    a pose just drawn reused (the robot standing still): drawn / asked, and CPU per asked frame."""
    figures, rate = [], {}
    for renderer in RENDERERS:
        got = _frames_child(renderer, poses)
        if got["renderer"] != renderer:
            continue  # it fell back here: no figure under its name
        rate[renderer] = got["drawn"] / got["cpu"]
        what = f"{renderer} {SIZE[0]}x{SIZE[1]}"
        figures += [
            figure(GROUP, f"front frames per CPU-second ({what})", rate[renderer], "fps/cpu"),
            figure(GROUP, f"front frames per wall-second ({what})", got["drawn"] / got["wall"], "fps"),
            figure(GROUP, f"start-up CPU, first frame included ({renderer})", got["start_cpu"], "s"),
        ]
    if "moderngl" in rate and "pybullet-egl" in rate:
        ratio = rate["moderngl"] / rate["pybullet-egl"]
        figures += [
            figure(
                GROUP,
                f"front frames per CPU-second, moderngl / pybullet-egl ({len(poses)} frames, every one drawn)",
                ratio,
                "x",
                ">= 10",
            ),
            figure(GROUP, "CPU a frame for 10x the EGL plugin (moderngl's budget)", 100 / rate["pybullet-egl"], "ms"),
        ]
    got = _frames_child("moderngl", every, nudge=False)
    if got["renderer"] == "moderngl":
        asked = got["frames"]
        figures += [
            figure(
                GROUP, f"front frames of the task drawn / asked (moderngl, {asked} asked)", got["drawn"] / asked, ""
            ),
            figure(
                GROUP,
                "front frames asked per CPU-second, a still pose reused (moderngl)",
                asked / got["cpu"],
                "fps/cpu",
            ),
        ]
    return figures


QUALITY_POSES = {
    "small_house": [(1.0, 1.0, 1.0), (2.0, 1.5, 0.3), (3.0, 2.0, 2.5)],
    "bookstore": [(0.5, 1.0, -1.57), (2.0, 0.5, 0.0), (3.5, 1.0, 1.2)],
}


def _psnr(a: Any, b: Any) -> float:
    import numpy as np

    mse = float(np.mean((a.astype(float) - b.astype(float)) ** 2))
    return 10 * math.log10(255**2 / mse)


def _quality_main() -> None:
    """In a child: each renderer's 640x480 frames against its own 4x4-supersampled frames (2560x1920 drawn
    without a post-filter, box-filtered down), PSNR over the whole frame and over the geometric edges
    (pixels within one of a jump of over 5% in moderngl's depth: silhouettes and creases, not texture)."""
    import numpy as np

    from core.sim import moderngl_renderer as gl
    from core.stimuli.render import FrontCamera
    from core.world import load_world

    w, h, k = *SIZE, 4
    rows: dict[str, list[tuple[float, float]]] = {}
    masks: dict[tuple, Any] = {}
    for renderer, variants in (("moderngl", ("FXAA", "no AA")), ("pybullet-egl", ("as drawn",))):
        for world, poses in QUALITY_POSES.items():
            for variant in variants:
                small, big = (
                    FrontCamera(load_world(world), w, h, renderer),
                    FrontCamera(load_world(world), w * k, h * k, renderer),
                )
                if small.renderer != renderer:
                    continue
                for pose in poses:
                    gl.FXAA = variant != "no AA"
                    image = small.render(*pose)
                    if (world, pose) not in masks and renderer == "moderngl":
                        scene = small.sim._scene
                        with scene.ctx:
                            raw = scene._target(w, h)[0].read(components=1, attachment=-1, dtype="f4")
                        d = np.frombuffer(raw, dtype="f4").reshape(h, w)  # top row first (drawn mirrored)
                        z = 0.02 * 30.0 / (30.0 - d * (30.0 - 0.02))  # metres (the projection's near and far)
                        jump = np.zeros((h, w), dtype=bool)
                        for axis in (0, 1):
                            other = np.roll(z, 1, axis=axis)
                            jump |= np.abs(other - z) / np.minimum(other, z) > 0.05
                        jump[0, :] = jump[:, 0] = False
                        masks[(world, pose)] = (
                            jump
                            | np.roll(jump, 1, 0)
                            | np.roll(jump, -1, 0)
                            | np.roll(jump, 1, 1)
                            | np.roll(jump, -1, 1)
                        )
                    gl.FXAA = False
                    ref = big.render(*pose).reshape(h, k, w, k, 3).astype(float).mean(axis=(1, 3))
                    edge = masks[(world, pose)]
                    rows.setdefault(f"{renderer}, {variant}", []).append(
                        (_psnr(image, ref), _psnr(image[edge], ref[edge]))
                    )
                small.close()
                big.close()
    gl.FXAA = True
    out = {name: [float(np.mean([r[i] for r in got])) for i in (0, 1)] for name, got in rows.items()}
    out["edge share"] = [float(np.mean([m.mean() for m in masks.values()]))] * 2
    print("RESULT", json.dumps(out))


def edge_quality() -> list[Figure]:
    """Anti-aliasing against a 4x4-supersampled frame: PSNR of moderngl with FXAA, without, and the EGL plugin."""
    got = _child("from bench.render import _quality_main; _quality_main()", {}, "quality")
    share = got.pop("edge share")[0]
    n = sum(len(p) for p in QUALITY_POSES.values())
    figures = []
    for name, (whole, edge) in got.items():
        what = f"{name}, {n} frames of both worlds, against 4x4 supersampling"
        figures.append(figure(GROUP, f"PSNR at geometric edges ({share:.1%} of pixels), {what}", edge, "dB"))
        figures.append(figure(GROUP, f"PSNR over the frame, {what}", whole, "dB"))
    return figures


def export_task(src: Path, tmp: Path, renderer: str, target: str = "") -> list[Figure]:
    """The recording's export (both views, 640x480, 10 fps, 2 workers) with ``renderer``: wall and CPU seconds."""
    from core.stimuli.export import export

    c0, t0 = _cpu(), time.perf_counter()
    result = export(src, tmp / f"export-{renderer}", ("intentional",), fps=10, size=SIZE, workers=2, renderer=renderer)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    if result["renderer"] != renderer:
        return []
    duration = float(result["tasks"][0]["duration"]) if result["tasks"] else 0.0
    what = f"{duration:.0f} s task, both views, 640x480, 2 workers, {renderer}"
    return [
        figure(GROUP, f"export {what}: wall", wall, "s", target),
        figure(GROUP, f"export {what}: CPU", cpu, "s"),
    ]


def paper_from_nothing(tmp: Path) -> list[Figure]:
    """``mentalist stimuli build studies/paper.toml`` into an empty folder, no light map baked before."""
    from core.paths import source_root
    from core.sim.moderngl_renderer import cache_dir

    shutil.rmtree(cache_dir(), ignore_errors=True)
    out = tmp / "paper"
    study = source_root() / "studies" / "paper.toml"
    c0, t0 = _cpu(), time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "tui.cli", "stimuli", "build", str(study), "--out", str(out), "--quiet", "--json"],
        capture_output=True,
        text=True,
        cwd=source_root(),
        timeout=1800,
    )
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    if done.returncode != 0:
        raise RuntimeError(f"the paper build failed: {done.stderr[-600:]}")
    summary = json.loads(done.stdout)
    renderer = json.loads((out / "manifest.json").read_text()).get("renderer")
    what = f"{summary['items']} items, {summary['workers']} workers, {renderer}"
    return [
        figure(GROUP, f"studies/paper.toml from nothing ({what}): wall", wall, "s", "< 60"),
        figure(GROUP, f"studies/paper.toml from nothing ({what}): CPU", cpu, "s"),
    ]


def bench_render(quick: bool = False) -> list[Figure]:
    """The front view's renderers compared on the same frames, the export of the 56 s task, the paper's set."""
    with tempfile.TemporaryDirectory(prefix="mentalist-bench-render-") as name:
        tmp = Path(name)
        src = _recording(tmp, quick)
        poses = _poses(src)
        figures = front_frames(poses, _poses(src, 1))
        figures += pass_costs(poses[len(poses) // 2])
        figures += export_task(src, tmp, "moderngl", "" if quick else "< 10")
        if not quick:
            figures += export_task(src, tmp, "pybullet-egl")
            figures += paper_from_nothing(tmp)
            figures += edge_quality()
        load = os.getloadavg()[0]
        figures.append(figure(GROUP, "load average (1 min) at the end", load, ""))
    return figures


__all__ = ["bench_render"]
