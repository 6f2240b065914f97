"""Every shipped model prompt fits the engine's context with room for its reply: the context is sized
to the prompts (n_ctx 1536: the KV cache is 12 MB less than at 2048), so a prompt grown past it fails
here rather than falling back to the rules at run time. The narrator's user turns are the real ones
(every situation, frame and language, the fact-parity moments and decisions, both worlds' places),
counted by the embedded model's own tokenizer."""

from __future__ import annotations

import inspect
from dataclasses import replace

import pytest

from core.language.llm.engine import LocalEngine
from core.language.llm.model_file import embedded_model_path
from core.language.llm.prompts import (
    command_prompt,
    command_user_turn,
    llm_settings,
    narration_user_turn,
    narrator_prompt,
)
from core.language.types import SITUATIONS, Alternatives, Frame, Snapshot
from core.world import load_world, world_names
from tests.unit.language.test_fact_parity import DECISIONS, MOMENTS

TEMPLATE = 64  # the chat template's own tokens, generously
COMMAND = "could you please drive over to the shelf with the science books next to the big window " * 3


@pytest.fixture(scope="module")
def count():
    from llama_cpp import Llama

    vocab = Llama(model_path=str(embedded_model_path()), vocab_only=True, verbose=False)
    return lambda text: len(vocab.tokenize(text.encode(), add_bos=True, special=True))


def _user_turns(world: str, frame: Frame, language: str):
    w = load_world(world)
    target = max(w.waypoints, key=lambda wp: len(wp.name))
    for state in MOMENTS.values():
        state = dict(state, world=world, places=[wp.name for wp in w.waypoints])
        if state["target"]:
            state["target"] = {**state["target"], "id": target.id, "name": target.name}
        snapshot = Snapshot.from_dict(state)
        for decision in DECISIONS.values():
            if decision is not None and decision.target:
                decision = replace(decision, target=target.id)
            if isinstance(decision, Alternatives):
                two = w.waypoints[1:3]
                decision = replace(decision, options=tuple(p.id for p in two), option_names=tuple(p.name for p in two))
            for situation in SITUATIONS:
                yield narration_user_turn(situation, frame, snapshot, decision, language), snapshot


def test_every_prompt_and_its_longest_reply_fit_the_engines_context(count) -> None:
    n_ctx = inspect.signature(LocalEngine.__init__).parameters["n_ctx"].default
    reply = max(int(s.get("max_tokens", 60)) for s in llm_settings()["situations"].values())
    sizes: dict[str, int] = {}
    for world in world_names():
        for frame in Frame:
            for lang in ("en", "it"):
                prompt = narrator_prompt(frame, lang)
                prefix = sum(count(m["content"]) for m in prompt.messages(""))
                longest = max(count(user) for user, _ in _user_turns(world, frame, lang))
                sizes[f"narrator {frame.value} {lang} {world}"] = prefix + longest + TEMPLATE
        _, snapshot = next(_user_turns(world, Frame.INTENTIONAL, "en"))
        turn = command_user_turn(COMMAND, snapshot)
        sizes[f"command {world}"] = sum(count(m["content"]) for m in command_prompt(load_world(world)).messages(turn))
        sizes[f"command {world}"] += TEMPLATE
    assert max(sizes.values()) > 600  # the counting counts
    too_long = {name: n + reply for name, n in sizes.items() if n + reply > n_ctx}
    assert too_long == {}, (n_ctx, sizes)
