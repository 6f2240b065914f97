"""The Italian phrasings (prompts/phrasings.it.toml) against the rules phrasings.toml follows:
every section and case of the English file, every variant's fields those of an English variant,
and at every moment every variant passes the Italian audit (its frame, its numbers read back from
0,22) and says its situation's facts (prompts/situations.toml), and the frames' variants are
within +-20% of their mean length in words, as test_fact_parity checks the English file."""

from __future__ import annotations

import random
import re

import pytest

from core.language.audit import audit_utterance, line_facts
from core.language.rules.narrator import RulesNarrator, snapshot_fields
from core.language.rules.text import load_prompt
from core.language.situations import situation_facts
from core.language.types import SITUATIONS, Frame, Snapshot
from core.stimuli.matching import words
from tests.unit.language.test_fact_parity import DECISIONS, MOMENTS, TOLERANCE

FIELD = re.compile(r"\{(\w+)\}")


def test_the_italian_file_has_every_section_case_and_field_of_the_english_one() -> None:
    en, it = load_prompt("phrasings.toml"), load_prompt("phrasings.it.toml")
    for frame in Frame:
        assert set(it[frame.value]) == set(en[frame.value]), frame
        for situation, table in en[frame.value].items():
            assert set(it[frame.value][situation]) == set(table), (frame, situation)
            for case, variants in table.items():
                english = [set(FIELD.findall(v)) for v in variants]
                for v in it[frame.value][situation][case]:
                    assert set(FIELD.findall(v)) in english, (frame, situation, case, v)


# The questions about the past need an episodic memory that these moments do not hold (their lines fall back).
PRESENT = [s for s in SITUATIONS if not s.startswith("answer_past_")]


@pytest.mark.parametrize("situation", PRESENT)
def test_every_italian_variant_passes_the_italian_audit_and_says_its_facts(situation: str) -> None:
    narrator = RulesNarrator(language="it")
    checked = situation if situation in situation_facts().situations else None
    problems, said, lengths = [], 0, 0
    for m, state in MOMENTS.items():
        snapshot = Snapshot.from_dict(state)
        for d, decision in DECISIONS.items():
            if m == "no_places" and d == "unknown":
                continue  # no phrasing lists the places of a world that has none
            fields = snapshot_fields(snapshot, decision, random.Random(0), language="it")
            by_frame: dict[Frame, list[str]] = {}
            for frame in Frame:
                fallback = narrator._written(narrator.phrasings["fallback"][frame.value].format_map(fields))
                for text in narrator.variants(situation, frame, snapshot, decision, random.Random(0)):
                    if text == fallback:
                        continue
                    said += 1
                    by_frame.setdefault(frame, []).append(text)
                    assert not re.search(r"\d\.\d", text), text  # the Italian writing: 0,22
                    result = audit_utterance(text, frame, snapshot, checked, decision, language="it")
                    _, missing = line_facts(text, situation, snapshot, decision, language="it")
                    if not result.ok or missing:
                        problems.append(f"{frame.value} at {m}/{d}: {text!r}: {result.problems} {missing}")
            if len(by_frame) == len(Frame):  # every frame has a variant here: their lengths match
                lengths += 1
                counts = [(text, words(text)) for texts in by_frame.values() for text in texts]
                mean = sum(n for _, n in counts) / len(counts)
                problems += [
                    f"{n} words, mean {mean:.1f}: {t!r}" for t, n in counts if abs(n - mean) > TOLERANCE * mean
                ]
    assert said and lengths and not problems, "\n".join(sorted(set(problems)))
