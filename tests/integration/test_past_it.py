"""The questions about the past answered in Italian: a real session's errands and questions (the
scene of test_past), its chat re-narrated in every frame by the Italian phrasings; every answer
passes the Italian audit (frame, numbers read back from 0,22, the situation's facts)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from core.formats.stimulus_set import TRANSCRIPT
from core.language.audit import audit_utterance, known_situation
from core.language.rules.narrator import RulesNarrator
from core.language.types import Frame, Snapshot
from core.recording.reader import read_messages
from core.stimuli.renarrate import renarrate_lines
from evaluation.past import run_scene
from tests.integration.test_past import SCENE


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("past-it") / "s.mcap"
    run_scene(SCENE, Frame.INTENTIONAL, out=out)
    return out


@pytest.mark.parametrize("frame", list(Frame), ids=lambda f: f.value)
def test_every_past_answer_in_italian_passes_the_italian_audit(recording: Path, frame: Frame) -> None:
    chat = [m.payload for m in read_messages(recording, topics={"/chat"})]
    transitions = [m.payload for m in read_messages(recording, topics={"/bdi/transition"})]
    lines, problems = renarrate_lines(chat, frame, RulesNarrator(language="it"), transitions=transitions)
    assert not problems
    past = [x for x in lines if x["role"] == "robot" and str(x.get("situation")).startswith("answer_past_")]
    assert len({x["situation"] for x in past}) == len(SCENE.questions)  # every kind of question answered
    for x in past:
        snapshot = Snapshot.from_dict(x["state"])
        result = audit_utterance(x["text"], frame, snapshot, known_situation(x["situation"]), language="it")
        assert result.ok, (x["text"], result.problems)
        assert not re.search(r"\d\.\d", x["text"]), x["text"]


def test_an_italian_items_past_answers_quote_the_users_italian_words(recording: Path) -> None:
    """In a stimulus set, the user's lines of an Italian item show the study file's Italian text
    (core.stimuli.study.jobs.narrate): a past answer that quotes the request quotes that text, so no
    English reaches the participant even inside quotes."""
    from core.language.wording import english_in
    from core.stimuli.study.jobs import narrate

    chat = [m.payload for m in read_messages(recording, topics={"/chat"})]
    transitions = [m.payload for m in read_messages(recording, topics={"/bdi/transition"})]
    n_user = sum(1 for m in chat if m.get("role") == "user")
    texts = ["Vai allo scaffale fantasy.", "Vorrei pagare questo libro."]
    texts += [f"Domanda numero {i}?" for i in range(n_user - len(texts))]
    behaviour = {"chat": chat, "seed": 0, "transitions": transitions}
    done = narrate(behaviour, "intentional", "rules", language="it", user_text=texts)
    lines = [json.loads(x) for x in done["files"][TRANSCRIPT].decode().splitlines()]
    quoting = [x for x in lines if x["role"] == "robot" and "“" in x["text"]]
    assert any("“Vai allo scaffale fantasy”" in x["text"] for x in quoting), [x["text"] for x in quoting]
    for x in lines:
        if x["role"] == "robot":
            assert english_in(x["text"], "it") == [], x["text"]
            snapshot = Snapshot.from_dict(x["state"])
            situation = known_situation(x.get("situation"))
            assert audit_utterance(x["text"], Frame.INTENTIONAL, snapshot, situation, language="it").ok, x["text"]
