"""Scripted sessions: play a scenario through the session core, record it."""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from core.session.builder import SessionConfig, build_session
from core.session.scenario import Scenario
from core.session.session import Session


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
    seed = scenario.seed if seed is None else seed
    seed = 0 if seed is None else seed
    frame = frame or scenario.frame or "intentional"
    config = SessionConfig(
        scenario.world,
        seed,
        frame,
        llm=llm,
        record_to=Path(out) if out is not None else None,
        transcript=Path(transcript) if transcript is not None else None,
        scenario=scenario.name,
        realtime=not fast,
        wait_for_model=fast,
    )
    session = build_session(config)
    core = session.core
    t0 = time.perf_counter()

    async def main() -> list[int]:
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
        core.backend,
        core.time,
        time.perf_counter() - t0,
        core.transcript,
        core.notices,
        timeouts,
        str(out) if out else None,
        rec_error,
    )
