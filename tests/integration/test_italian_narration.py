"""The robot's lines of an Italian study, from the real producers: the small Italian study built by
the real builder (evaluation/small_study_it.toml, the build tests/integration/study/test_study_italian.py
shares), and the model narrator in Italian with the real embedded model (SmolLM2-135M).

No robot line says an English word of the phrasings (core.language.wording.english_words) or of the
worlds' English place names; the places are named by the worlds' Italian names. A model line the
Italian guard refuses falls back to the Italian phrasings, and the line shows no trace of it.
"""

from __future__ import annotations

import random
from collections.abc import Iterator

import pytest

from core.formats.transcript import read_transcript
from core.language.audit import audit_utterance, known_situation
from core.language.backends import Backend, make_backend
from core.language.llm.guard import guard
from core.language.llm.narrator import LLMNarrator
from core.language.types import Frame, Snapshot
from core.language.wording import english_in, tokens
from core.paths import source_root
from core.world import load_world
from evaluation.language import narration_cases
from tests.support.study_build import SEGMENT, built_set
from tests.unit.language.test_italian_words import _english_place_words

pytestmark = pytest.mark.xdist_group("llm")  # one model process at a time (see test_llm_embedded)

STUDY_IT = source_root() / "evaluation" / "small_study_it.toml"


def test_the_italian_builds_robot_lines_say_no_english_word_and_italian_place_names() -> None:
    out, _ = built_set(STUDY_IT, workers=2, segment_frames=SEGMENT)
    english_places = _english_place_words()
    italian = {
        "table": load_world("small_house").names_in("it")["table"],
        "cash": load_world("bookstore").names_in("it")["cash"],
    }
    robot = 0
    for transcript in sorted(out.glob("*/*/transcript.jsonl")):
        task = transcript.parent.parent.name
        lines = [x for x in read_transcript(transcript) if x["role"] == "robot"]
        robot += len(lines)
        for line in lines:
            text = line["text"]
            assert line["language"] == "it" and english_in(text, "it") == [], text
            assert not tokens(text) & english_places, text
            snapshot, situation = Snapshot.from_dict(line["state"]), known_situation(line["situation"])
            result = audit_utterance(text, line["frame"], snapshot, situation, language="it")
            assert result.ok, (text, result.problems)
        # the task's place, said by its Italian name (without its article after a preposition: "alla cassa")
        name = italian[task].split(" ", 1)[-1].removeprefix("l'")
        assert any(name in x["text"] for x in lines), (task, [x["text"] for x in lines])
    assert robot >= 8


@pytest.fixture(scope="module")
def backend() -> Iterator[Backend]:
    b = make_backend("embedded", decision_timeout=60.0, narration_timeout=60.0)
    yield b
    b.close()


def test_the_italian_model_narrator_says_guarded_italian_or_the_italian_phrasings(backend: Backend) -> None:
    assert isinstance(backend.narrator, LLMNarrator)
    narrator = backend.narrator.in_language("it")
    narrator.wait_cold = True  # acceptance is about the words: the prompt is evaluated, not skipped
    house = load_world("small_house")
    cases = narration_cases(house, ["move", "answer_position", "arrived"], pairs=1)
    frame = Frame.INTENTIONAL
    sources = []
    for i, (situation, snapshot, decision) in enumerate(cases[:3]):
        utt = narrator.narrate(situation, frame, snapshot, decision, random.Random(i))
        sources.append(utt.source)
        assert utt.language == "it" and utt.source in ("llm", "fallback"), utt
        assert english_in(utt.text, "it") == [], utt.text
        assert audit_utterance(utt.text, frame, snapshot, situation, decision, language="it").ok, utt.text
        if utt.source == "llm":
            assert guard(utt.text, frame, situation, snapshot, decision, "it") is None
        else:  # the Italian phrasings' line, the refusals kept beside it, never in it
            assert utt.rejected, utt
            assert utt.text in narrator.rules.variants(situation, frame, snapshot, decision, random.Random(0))
            assert not {"fallback", "rules", "llm", "guard"} & tokens(utt.text)
    # the English narrator, on the same engine, still speaks English
    assert backend.narrator.language == "en" and narrator.rules.language == "it"
    print("Italian model lines:", sources)
