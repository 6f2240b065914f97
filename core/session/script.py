"""Scripted sessions: play a scenario through the session core, record it."""

from __future__ import annotations

import asyncio
import platform
import time
from dataclasses import dataclass, field
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

from core.language.backends import Backend, make_backend
from core.session.scenario import Scenario
from core.session.session import Session, SessionCore
from core.world import load_world

FAST_TIMEOUT = 60.0  # s a model call may take in a fast scripted run


@dataclass
class ScriptResult:
    scenario: str
    world: str
    seed: int
    frame: str
    backend: str
    sim_time: float
    wall_time: float
    transcript: list[dict[str, Any]]
    notices: list[str] = field(default_factory=list)
    timeouts: list[int] = field(default_factory=list)  # indexes of `until` steps that timed out
    recording: str | None = None
    recording_error: str | None = None


def _version(pkg: str) -> str:
    try:
        return importlib_metadata.version(pkg)
    except importlib_metadata.PackageNotFoundError:
        return "not installed"


def session_metadata(
    world: str, seed: int, frame: str, backend: Backend, scenario: str = "", policy: str = "fixed"
) -> dict[str, str]:
    """The recording's metadata record: what a study needs to reproduce the session."""
    return {
        "world": world,
        "seed": str(seed),
        "frame": frame,
        "frame_policy": policy,
        "frames": "intentional,teleological,mechanistic",
        "language_backend": backend.name,
        "language_model": backend.model,
        "language_model_sha256": backend.model_hash,
        "scenario": scenario,
        "mentalist_version": _version("mentalist"),
        "pybullet_version": _version("pybullet"),
        "mcap_version": _version("mcap"),
        "python_version": platform.python_version(),
        "created_unix": f"{time.time():.0f}",
    }


def build_core(
    world_name: str,
    *,
    seed: int,
    frame: str,
    backend: Backend,
    out: str | Path | None = None,
    transcript: str | Path | None = None,
    scenario: str = "",
) -> SessionCore:
    """A session core with its recorder, ready to tick."""
    from core.recording.writer import Recorder
    from core.session.session import FramePolicy

    world = load_world(world_name)
    policy = FramePolicy(frame, seed)
    recorder = None
    if out is not None:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        recorder = Recorder(
            out, session_metadata(world.name, seed, policy.initial.value, backend, scenario, policy.mode)
        )
    return SessionCore(
        world,
        interpreter=backend.interpreter,
        narrator=backend.narrator,
        seed=seed,
        frame=frame,
        recorder=recorder,
        transcript=transcript,
        backend=backend.describe(),
        language=backend,
    )


async def play(session: Session, scenario: Scenario) -> list[int]:
    """Play the steps; returns the indexes of `until` steps that timed out."""
    core = session.core
    timeouts = []
    for i, step in enumerate(scenario.steps):
        if step.kind == "say":
            await session.say(step.value)
        elif step.kind == "wait":
            await session.wait_sim(step.value)
        elif step.kind == "frame":
            core.set_frame(step.value, cause="scenario")
        elif step.kind == "until":
            ok = await session.wait_until(lambda: not core.robot.navigator.active, step.timeout)
            if not ok:
                timeouts.append(i)
                core.notice(f"step {i}: the goal did not end within {step.timeout:.0f} s of sim time")
    # Let the last unprompted report (arrival) be said and recorded.
    await session.wait_sim(0.5)
    return timeouts


def run_script(
    scenario: Scenario,
    *,
    frame: str | None = None,
    seed: int | None = None,
    llm: str = "rules",
    fast: bool = True,
    out: str | Path | None = None,
    transcript: str | Path | None = None,
) -> ScriptResult:
    """Run a scenario headless and return its transcript."""
    if fast:
        # As fast as possible the sim waits for the model anyway: let it take the
        # time a cold prompt needs instead of falling back to the rules.
        backend = make_backend(llm, decision_timeout=FAST_TIMEOUT, narration_timeout=FAST_TIMEOUT)
        for layer in (backend.interpreter, backend.narrator):
            if hasattr(layer, "wait_cold"):
                layer.wait_cold = True
    else:
        backend = make_backend(llm)
    seed = scenario.seed if seed is None else seed
    seed = 0 if seed is None else seed
    frame = frame or scenario.frame or "intentional"
    core = build_core(
        scenario.world, seed=seed, frame=frame, backend=backend, out=out, transcript=transcript, scenario=scenario.name
    )
    t0 = time.perf_counter()

    async def main() -> list[int]:
        session = Session(core, realtime=not fast)
        if fast:
            session.decision_timeout = session.narration_timeout = FAST_TIMEOUT + 5
        session.start()
        try:
            return await play(session, scenario)
        finally:
            await session.stop()

    timeouts = asyncio.run(main())
    rec_error = core.recorder.error if core.recorder else None
    return ScriptResult(
        scenario.name,
        scenario.world,
        seed,
        core.policy.initial.value,
        backend.describe(),
        core.time,
        time.perf_counter() - t0,
        core.transcript,
        core.notices,
        timeouts,
        str(out) if out else None,
        rec_error,
    )
