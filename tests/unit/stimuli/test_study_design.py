"""Study files: the shipped ones load; a bad one gets file / task / field / fix and exit status 2."""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import pytest

from core.stimuli.study.design import StudyError, load_study
from tui.cli import main

ROOT = Path(__file__).resolve().parents[3]
GOOD = """
name = "t"
frames = ["intentional", "mechanistic"]
views = ["plan"]
fps = 5
size = "160x120"
[[task]]
id = "a"
world = "small_house"
steps = [{say = "Go to the kitchen table"}, {until = "arrived", timeout = 60}]
"""


def test_paper_study_has_both_worlds_four_tasks_three_frames_two_views() -> None:
    study = load_study(ROOT / "studies" / "paper.toml")
    assert len(study.tasks) >= 4
    assert {t.scenario.world for t in study.tasks} == {"bookstore", "small_house"}
    assert study.frames == ("intentional", "teleological", "mechanistic")
    assert study.views == ("plan", "front")
    assert {"paper_bookstore", "paper_small_house"} <= {t.source for t in study.tasks}  # the paper's dialogues
    assert study.llm == "rules" and study.design == "between" and len(study.sha256) == 64


def test_inline_and_scenario_tasks_and_seed_precedence(tmp_path: Path) -> None:
    (tmp_path / "mine.toml").write_text('world = "bookstore"\n[[steps]]\nsay = "Go to the cash"\n')
    path = tmp_path / "s.toml"
    path.write_text(GOOD + '[[task]]\nid = "b"\nscenario = "mine.toml"\nseed = 7\n', encoding="utf-8")
    study = load_study(path)
    a, b = study.tasks
    assert (a.source, a.seed, a.scenario.world) == ("inline", 0, "small_house")
    assert (b.source, b.seed, b.scenario.world) == ("mine.toml", 7, "bookstore")
    assert study.conditions == ("bare", "intentional", "mechanistic")


BAD = [
    # (what to change, words the one-line message must hold)
    (GOOD.replace("[[task]]", "colour = 1\n[[task]]"), ["colour", "unknown key"]),
    (GOOD.replace('"mechanistic"]', '"poetic"]'), ["frames", "unknown frame", "e.g."]),
    (GOOD.replace('"160x120"', '"161x120"'), ["size", "even", "e.g."]),
    (GOOD.replace("fps = 5", "fps = 0"), ["fps", "1 to 60"]),
    (GOOD.replace('views = ["plan"]', 'views = ["side"]'), ["views", "plan or front"]),
    (GOOD.replace('name = "t"', 'name = "t"\ndesign = "mixed"'), ["design", "between", "within"]),
    (GOOD.replace('name = "t"', 'name = "t"\nllm = "gpt5"'), ["llm", "unknown backend", "rules"]),
    (GOOD.replace('name = "t"', 'name = "t"\nburn_in = "yes"'), ["burn_in", "true or false"]),
    (GOOD.replace('name = "t"', 'name = "t"\nllm = "gguf:nope.gguf"'), ["llm", "nope.gguf", "no such model"]),
    (GOOD.replace('"small_house"', '"castle"'), ["task a", "world", "castle"]),
    (GOOD.replace('say = "Go to the kitchen table"', "say = 3"), ["task a", "steps[0].say", "string"]),
    (GOOD.replace("timeout = 60", "timeout = -1"), ["task a", "steps[1].timeout", "positive"]),
    (GOOD + '[[task]]\nid = "a"\nscenario = "paper_bookstore"\n', ["task a", "id", "two tasks"]),
    (GOOD + '[[task]]\nid = "b"\nscenario = "no_such"\n', ["task b", "scenario", "no_such", "shipped scenarios"]),
    (GOOD + '[[task]]\nid = "c"\nscenario = "paper_bookstore"\nsteps = []\n', ["task c", "either scenario"]),
    (GOOD + '[[task]]\nid = "bare"\nscenario = "paper_bookstore"\n', ["task bare", "id", "folder name"]),
    (GOOD + '[[task]]\nid = "x y"\nscenario = "paper_bookstore"\n', ["task[1].id", "letters"]),
    (GOOD.split("[[task]]")[0], ["task", "at least one"]),
    ('name = "t"\n[[task]\n', ["not valid TOML", "fix the syntax"]),
]


@pytest.mark.parametrize(("text", "words"), BAD, ids=[f"bad{i}" for i in range(len(BAD))])
def test_bad_study_file_gets_one_clear_line_and_exit_2(
    text: str, words: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(StudyError):
        load_study(path)
    assert main(["stimuli", "build", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert err.startswith(f"mentalist: {path}: ")
    for word in words:
        assert word in err, (word, err)
    assert not (tmp_path / "out").exists()  # nothing built from a bad file


def test_missing_and_binary_study_files_in_a_real_process(tmp_path: Path) -> None:
    binary = tmp_path / "b.toml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    for path, word in ((tmp_path / "none.toml", "no such study file"), (binary, "UTF-8")):
        run = subprocess.run(
            [sys.executable, "-m", "tui.cli", "stimuli", "build", str(path), "--out", str(tmp_path / "o")],
            capture_output=True,
            text=True,
            cwd=ROOT,
        )
        assert run.returncode == 2, run.stderr
        assert word in run.stderr and "Traceback" not in run.stderr


def test_check_of_a_folder_that_is_not_a_set_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["stimuli", "check", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no manifest.json" in err and "Traceback" not in err


def test_a_video_is_cut_into_segments_by_its_length_alone() -> None:
    from core.stimuli.study.jobs import spans

    assert spans(1, 200) == [[0, 1]]
    assert spans(200, 200) == [[0, 200]]
    assert spans(201, 200) == [[0, 100], [100, 201]]
    cut = spans(1266, 200)
    assert len(cut) == 7 and cut[0][0] == 0 and cut[-1][1] == 1266
    assert all(a[1] == b[0] for a, b in itertools.pairwise(cut))
    assert max(b - a for a, b in cut) - min(b - a for a, b in cut) <= 1 and max(b - a for a, b in cut) <= 200
