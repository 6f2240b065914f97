"""Prompt states put aside in files (core.language.llm.kv_states): the same words as states kept in memory."""

from __future__ import annotations

import random

import pytest

from core.language.llm.engine import LocalEngine
from core.language.llm.model_file import embedded_model_path
from core.language.llm.narrator import LLMNarrator
from core.language.types import Frame
from evaluation.language import sample_snapshots
from tests.conftest import world

# The model tests share one worker (see tests/integration/test_llm_embedded.py).
pytestmark = pytest.mark.xdist_group("llm")


@pytest.mark.slow
def test_states_put_aside_in_files_give_the_words_of_states_kept_in_memory(tmp_path):
    snap = sample_snapshots(world("bookstore"))[0][0]
    frames = [Frame.MECHANISTIC, Frame.INTENTIONAL, Frame.MECHANISTIC]
    said = {}
    for where in ("files", "memory"):
        folder = tmp_path / where if where == "files" else None
        engine = LocalEngine(embedded_model_path(), label=where, cache_dir=folder)
        try:
            narrator = LLMNarrator(engine, timeout=120.0)
            narrator.wait_cold = True
            lines = [narrator.narrate("answer_position", f, snap, None, random.Random(0)).text for f in frames]
            kept = list(engine._kv._states.values())
            assert engine._kv.switches >= 1  # the first frame came back to its state put aside
            if where == "files":
                assert kept and not any(isinstance(state, bytearray) for state, _ in kept)
                # The files are unlinked: the folder holds only the prompt store's states.
                assert {p.suffix for p in (tmp_path / where).iterdir()} <= {".kv", ".gguf"}
            else:
                assert kept and all(isinstance(state, bytearray) for state, _ in kept)
            said[where] = lines
        finally:
            engine.close()
    assert said["files"] == said["memory"]
    assert all(said["files"])
