"""Shared fixtures: worlds are parsed once per test process."""

from __future__ import annotations

import atexit
import functools
import os
import shutil
import tempfile
from pathlib import Path

import pytest

from core.world import World, load_world

# Evaluated prompts are kept between runs (core.paths.prompt_cache_dir): the tests
# keep theirs in a folder of their own per process, never in the user's cache.
os.environ["MENTALIST_CACHE_DIR"] = _CACHE = tempfile.mkdtemp(prefix="mentalist-test-cache-")
atexit.register(shutil.rmtree, _CACHE, ignore_errors=True)


@functools.cache
def world(name: str) -> World:
    return load_world(name)


@pytest.fixture(params=["bookstore", "small_house"])
def any_world(request) -> World:
    return world(request.param)


def record(path: Path, steps: list[dict], flush: float | None = None) -> Path:
    """A real scripted session in the small house (rules backend), recorded to ``path``."""
    from core.recording.writer import Recorder
    from core.session.scenario import parse_scenario
    from core.session.script import run_script

    scenario = parse_scenario({"world": "small_house", "seed": 0, "frame": "intentional", "steps": steps}, "test")
    with pytest.MonkeyPatch.context() as mp:
        if flush is not None:  # many small chunks, so that a cut file keeps a readable prefix
            mp.setattr(Recorder.__init__, "__kwdefaults__", {"flush_interval": flush})
        result = run_script(scenario, fast=True, out=path)
    assert result.recording_error is None
    return path
