"""Scenario files: a scripted session as data, and the runner that plays one.

```toml
world = "bookstore"        # required
seed = 0                   # optional
frame = "intentional"      # optional starting frame
[[steps]]
say = "Go to wellness bookshelf."
[[steps]]
wait = 2.0                 # seconds of sim time
[[steps]]
until = "arrived"          # the current goal ends (succeeded, aborted or canceled)
timeout = 120
[[steps]]
frame = "mechanistic"      # switch frame
```
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from core.language.types import Frame
from core.session.policy import DRAW_WORDS

STEP_KINDS = ("say", "wait", "until", "frame")
UNTIL_CONDITIONS = ("arrived",)
MAX_SAY = 100_000


class ScenarioError(ValueError):
    """A scenario file is missing or malformed; the message names the file, the step and the fix."""


@dataclass(frozen=True)
class Step:
    kind: str  # say | wait | until | frame
    value: Any
    timeout: float = 120.0


@dataclass(frozen=True)
class Scenario:
    name: str
    world: str
    seed: int | None
    frame: str | None
    steps: tuple[Step, ...]
    source: str


def scenarios_dir() -> Path:
    return Path(str(resources.files("scenarios")))


def scenario_names() -> list[str]:
    return sorted(p.stem for p in scenarios_dir().glob("*.toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a scenario by path, or by the name of one shipped in ``scenarios/``."""
    path = Path(name_or_path)
    if not path.exists() and path.suffix != ".toml" and (scenarios_dir() / f"{name_or_path}.toml").exists():
        path = scenarios_dir() / f"{name_or_path}.toml"
    if not path.exists():
        shipped = ", ".join(scenario_names())
        raise ScenarioError(f"{path}: no such scenario file (shipped scenarios: {shipped})")
    from core.world import read_toml

    return parse_scenario(read_toml(path, ScenarioError, "scenario file"), str(path))


def parse_scenario(data: dict[str, Any], source: str = "<scenario>") -> Scenario:
    """Validate a decoded scenario table."""
    from core.world import WorldError, load_world

    def fail(place: str, message: str) -> None:
        raise ScenarioError(f"{source}: {place}: {message}")

    world = data.get("world")
    if not isinstance(world, str) or not world:
        fail("world", 'missing or not a string; add e.g. world = "bookstore"')
    try:
        load_world(world)
    except WorldError as exc:
        fail("world", str(exc))
    seed = data.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        fail("seed", f"expected an integer, got {seed!r}")
    frame = data.get("frame")
    if frame is not None:
        _check_frame(frame, "frame", fail)
    unknown = set(data) - {"world", "seed", "frame", "steps", "name", "description"}
    if unknown:
        fail(", ".join(sorted(unknown)), "unknown key(s); allowed: world, seed, frame, name, description, steps")
    raw_steps = data.get("steps", [])
    if not isinstance(raw_steps, list) or not raw_steps:
        fail("steps", "a scenario needs at least one [[steps]] entry")
    steps = []
    for i, raw in enumerate(raw_steps):
        place = f"steps[{i}]"
        if not isinstance(raw, dict):
            fail(place, "each step must be a table ([[steps]])")
        kinds = [k for k in STEP_KINDS if k in raw]
        extra = set(raw) - {*STEP_KINDS, "timeout"}
        if extra:
            fail(place, f"unknown key(s) {sorted(extra)}; a step has one of say, wait, until, frame")
        if len(kinds) != 1:
            fail(place, f"a step needs exactly one of say, wait, until, frame (got {kinds or 'none'})")
        kind = kinds[0]
        value = raw[kind]
        timeout = raw.get("timeout", 120.0)
        if isinstance(timeout, bool) or not isinstance(timeout, int | float) or not 0 < timeout < math.inf:
            fail(f"{place}.timeout", f"expected a positive number of seconds, got {timeout!r}")
        if kind == "say":
            if not isinstance(value, str):
                fail(f"{place}.say", f"expected a string, got {type(value).__name__}")
            if len(value) > MAX_SAY:
                fail(f"{place}.say", f"longer than {MAX_SAY} characters; shorten it")
        elif kind == "wait":
            if isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value < 1e6:
                fail(f"{place}.wait", f"expected seconds of sim time (0 to 1e6), got {value!r}")
            value = float(value)
        elif kind == "until":
            if value not in UNTIL_CONDITIONS:
                fail(f"{place}.until", f"unknown condition {value!r}; use one of {', '.join(UNTIL_CONDITIONS)}")
        else:
            _check_frame(value, f"{place}.frame", fail)
        steps.append(Step(kind, value, float(timeout)))
    name = data.get("name") if isinstance(data.get("name"), str) else Path(source).stem
    return Scenario(name, world, seed, frame, tuple(steps), source)


def _check_frame(value: Any, place: str, fail) -> None:
    if not isinstance(value, str):
        fail(place, f"expected a frame name, got {value!r}")
    if place == "frame" and value.strip().lower() in DRAW_WORDS:
        return  # drawn per session from the seed
    try:
        Frame.parse(value)
    except ValueError as exc:
        fail(place, str(exc))
