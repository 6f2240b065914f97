"""Benchmarks: commands that print figures, each beside its target.

``mentalist bench`` runs them all in one process so that ratios (full stack
against physics alone) are measured under the same load on a noisy machine.
"""

from __future__ import annotations

import itertools
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from bench.figures import Figure, figure
from core.world import load_world

# The simulator's and the navigation's modules (pybullet, scipy.ndimage: ~55 MB) are imported by the
# benchmarks that use them, not here: the language group's peak RSS is the language layers'.


def bench_sim(quick: bool = False) -> list[Figure]:
    """Physics-only speed against the full stack (sim + lidar + localization + planner + controller)."""
    from core.nav.robot import Robot, RobotConfig
    from core.sim.simulator import PHYSICS_HZ, Simulator

    world = load_world("bookstore")
    steps = PHYSICS_HZ * (10 if quick else 30)
    with Simulator(world) as sim:
        sim.set_cmd_vel(0.2, 0.4)  # circles in the open: contacts with the floor only
        t0 = time.perf_counter()
        sim.step(steps)
        physics_wall = time.perf_counter() - t0
    physics_rate = steps / physics_wall
    physics_rtf = physics_rate / PHYSICS_HZ

    goals = ["wellness", "fantasy", "internet"] if quick else ["wellness", "fantasy", "internet", "cash", "entrance"]
    with Robot(world, RobotConfig(seed=0)) as robot:
        t0 = time.perf_counter()
        for wp in goals:
            robot.goto(world.waypoint(wp))
            while robot.navigator.active:
                robot.step()
        stack_wall = time.perf_counter() - t0
        stack_rtf = robot.time / stack_wall
    return [
        figure("sim", "physics-only steps/s (240 Hz)", physics_rate, "steps/s"),
        figure("sim", "physics-only real-time factor", physics_rtf, "x"),
        figure("sim", "full stack real-time factor", stack_rtf, "x"),
        figure("sim", "full stack / physics-only RTF", stack_rtf / physics_rtf, "ratio", ">= 0.5"),
    ]


def bench_planner(quick: bool = False) -> list[Figure]:
    """Plan time between every pair of waypoints (and the spawn), both worlds."""
    from core.nav.costmap import Costmap
    from core.nav.planner import GridPlanner

    times: list[float] = []
    for name in ("bookstore", "small_house"):
        world = load_world(name)
        planner = GridPlanner(Costmap(world))
        points = [(world.spawn.x, world.spawn.y)] + [(w.pose.x, w.pose.y) for w in world.waypoints]
        pairs = list(itertools.permutations(points, 2))
        if quick:
            pairs = pairs[::4]
        for a, b in pairs:
            t0 = time.perf_counter()
            planner.plan(a, b)
            times.append((time.perf_counter() - t0) * 1e3)
    times.sort()
    return [
        figure("planner", f"plan time median ({len(times)} plans)", statistics.median(times), "ms"),
        figure("planner", "plan time p95", times[int(0.95 * (len(times) - 1))], "ms"),
        figure("planner", "plan time max", times[-1], "ms", "< 20"),
    ]


def long_recording(minutes: float, path: Path) -> Path:
    """A recording of ``minutes`` of sim time with a new random goal whenever the robot is idle."""
    from core.language.backends import make_backend
    from core.session.builder import build_core

    if path.exists():
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".partial.mcap")
    core = build_core(
        "bookstore",
        seed=0,
        frame="intentional",
        backend=make_backend("rules"),
        out=tmp,
        scenario=f"bench {minutes:g} min",
    )
    while core.time < minutes * 60:
        if not core.robot.navigator.active:
            core.say("Go to a random place, your choice.")
        core.tick()
    core.close()
    tmp.rename(path)
    return path


def bench_replay(quick: bool = False) -> list[Figure]:
    """Open a long recording and seek anywhere in it."""
    import random

    from core.recording.replay import Replay

    minutes = 5 if quick else 30
    path = long_recording(minutes, Path(tempfile.gettempdir()) / "mentalist-bench" / f"session-{minutes}min.mcap")
    rng = random.Random(0)
    worst, times = 0.0, []
    for _ in range(10 if quick else 25):
        t0 = time.perf_counter()
        replay = Replay(path)
        replay.state_at(rng.uniform(replay.start, replay.end))
        dt = (time.perf_counter() - t0) * 1e3
        times.append(dt)
        worst = max(worst, dt)
    return [
        figure("replay", f"open + seek, {minutes}-min recording, median", statistics.median(times), "ms"),
        figure("replay", f"open + seek, {minutes}-min recording, worst", worst, "ms", "< 100"),
    ]


BENCHMARKS: dict[str, Callable[[bool], list[Figure]]] = {
    "sim": bench_sim,
    "planner": bench_planner,
    "replay": bench_replay,
}


# Benchmarks whose modules pull in heavier dependencies (video, models, statsmodels), by name: each is
# imported only when it runs, so that one group's figures (the language group's peak RSS above all)
# never count another's imports. In the order they run.
OPTIONAL = {
    "export": "bench.export:bench_export",
    "stimuli": "bench.stimuli:bench_stimuli",
    "render": "bench.render:bench_render",
    "study": "bench.study:bench_study",
    "report": "bench.report:bench_report",
    "grounding": "bench.grounding:bench_grounding",
    "past": "bench.past:bench_past",
    "language": "bench.language:bench_language",
}


def _register_optional(only: list[str] | None = None) -> None:
    import importlib

    for name, where in OPTIONAL.items():
        if name in BENCHMARKS or (only and name not in only):
            continue
        module, _, function = where.partition(":")
        try:
            BENCHMARKS[name] = getattr(importlib.import_module(module), function)
        except ImportError:
            if name != "language":  # the language benchmark needs the optional model extra
                raise


def run_benchmarks(
    quick: bool = False,
    only: list[str] | None = None,
    extra: dict[str, Callable[[bool], list[Figure]]] | None = None,
) -> list[Figure]:
    """Run the benchmarks (those named in ``only``, or all) and return their figures, in order.

    ``extra`` adds benchmarks that live outside core (the app's, which needs Textual). A missed
    target is a figure like any other: the caller prints it.
    """
    _register_optional(only)
    figures: list[Figure] = []
    for name, fn in {**BENCHMARKS, **(extra or {})}.items():
        if only and name not in only:
            continue
        figures.extend(fn(quick))
    return figures
