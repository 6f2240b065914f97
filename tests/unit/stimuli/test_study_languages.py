"""A study file's languages: one (``language``) or several (``languages``), the say steps' screen
text per language, and a task's IST pair per language; each mistake is one line naming the place."""

from __future__ import annotations

from pathlib import Path

import pytest

from core.stimuli.study.design import StudyError, load_study
from core.stimuli.study.lists import make_lists
from core.stimuli.subtitles import cues, speaker_labels

ROOT = Path(__file__).resolve().parents[3]
HEAD = """
name = "t"
frames = ["intentional", "mechanistic"]
views = ["plan"]
fps = 5
size = "160x120"
"""
TASK = """
[[task]]
id = "a"
world = "small_house"
steps = [{say = "Go to the kitchen table", it = "Vai al tavolo della cucina"}, {until = "arrived", timeout = 60}]
"""


def _load(tmp_path: Path, text: str):
    path = tmp_path / "s.toml"
    path.write_text(text, encoding="utf-8")
    return load_study(path)


def _refused(tmp_path: Path, text: str) -> str:
    with pytest.raises(StudyError) as info:
        _load(tmp_path, text)
    message = str(info.value)
    assert "\n" not in message and str(tmp_path / "s.toml") in message
    return message


def test_one_language_or_several_and_each_say_steps_text(tmp_path: Path) -> None:
    one = _load(tmp_path, HEAD + 'language = "it"\n' + TASK)
    assert one.languages == ("it",) and one.language == "it"
    assert one.tasks[0].say_text == {"it": ("Vai al tavolo della cucina",)}
    assert one.item("a", "intentional", "it") == "a/intentional"  # one language: the items keep their names
    two = _load(tmp_path, HEAD + 'languages = ["en", "it"]\n' + TASK)
    assert two.languages == ("en", "it") and two.language == "en"
    assert two.item("a", "bare", "it") == "a/it/bare"
    english = _load(tmp_path, HEAD + TASK)  # an English study may carry the texts for a later one
    assert english.languages == ("en",) and english.tasks[0].say_text == {}
    paper = load_study(ROOT / "studies" / "paper.toml")
    assert paper.languages == ("en",)
    assert len(load_study(ROOT / "evaluation" / "small_study_bilingual.toml").tasks[1].say_text["it"]) == 2


def test_a_study_file_in_a_language_refuses_what_it_lacks(tmp_path: Path) -> None:
    both = _refused(tmp_path, HEAD + 'language = "it"\nlanguages = ["en", "it"]\n' + TASK)
    assert "languages" in both and "not both" in both
    bare = TASK.replace(', it = "Vai al tavolo della cucina"', "")
    missing = _refused(tmp_path, HEAD + 'languages = ["en", "it"]\n' + bare)
    assert "task a: step 1 (say 'Go to the kitchen table')" in missing and "no 'it' text" in missing
    assert 'it = "..."' in missing
    scenario = '[[task]]\nid = "b"\nscenario = "paper_bookstore"\n'
    assert "say_text" in _refused(tmp_path, HEAD + 'language = "it"\n' + scenario)
    short = scenario + 'say_text = { it = ["Vai allo scaffale del benessere."] }\n'
    assert "1 text(s) for the scenario's 5 say step(s)" in _refused(tmp_path, HEAD + 'language = "it"\n' + short)
    assert "twice" in _refused(tmp_path, HEAD + 'languages = ["it", "it"]\n' + TASK)
    assert "xx" in _refused(tmp_path, HEAD + 'languages = ["en", "xx"]\n' + TASK)
    unknown = _refused(tmp_path, HEAD + TASK.replace("it = ", "de = "))
    assert "task a: step 1: de" in unknown
    pair = 'ist_mentalistic = "It wanted to."\nist_mechanistic = "It was programmed to."\n'
    ist = _refused(tmp_path, HEAD + 'languages = ["en", "it"]\n' + TASK + pair)
    assert "task a: ist_mentalistic" in ist and 'en = "...", it = "..."' in ist


def test_lists_of_several_languages_repeat_the_design_and_subtitles_name_speakers_in_the_language() -> None:
    one = make_lists(["a", "b"], ["intentional"], ("plan",), "between", 1)
    two = make_lists(["a", "b"], ["intentional"], ("plan",), "between", 1, ("en", "it"))
    assert len(two) == 2 * len(one) and {r.language for r in one} == {"en"}
    n = max(r.list_id for r in one)
    for lang, offset in (("en", 0), ("it", n)):
        mine = [r for r in two if r.language == lang]
        assert [(r.list_id - offset, r.position, r.task, r.condition) for r in mine] == [
            (r.list_id, r.position, r.task, r.condition) for r in one
        ]
        assert {r.group for r in mine} == {f"{lang}/intentional"} and all(f"/{lang}/" in r.item for r in mine)
    assert speaker_labels("it") == {"user": "UTENTE", "robot": "ROBOT"}
    lines = [{"t": 0.0, "role": "user", "text": "Vai"}, {"t": 0.0, "role": "robot", "text": "Vado"}]
    assert [c[2] for c in cues(lines, 0.0, language="it")] == ["UTENTE: Vai", "ROBOT: Vado"]
    assert [c[2] for c in cues(lines, 0.0)] == ["USER: Vai", "ROBOT: Vado"]
