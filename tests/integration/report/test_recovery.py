"""The analysis recovers what the bots put in: +20 points on intentional items, or nothing at all.

Simulated participants answer as ``mentalist study simulate`` bots do (core.study.synthetic), are
stored through the study database's real models, and the report is made by the real command.
"""

from __future__ import annotations

import json

import pytest

from core.study.analysis import term
from core.study.db import Database
from core.study.synthetic import Design, RaterModel, simulate_ratings, write_study
from tui.cli import main

DESIGN = Design(tasks=("task1", "task2", "task3", "task4"))
PARTICIPANTS = 40


def _report(tmp_path, effects: dict[str, float], seed: int, capsys) -> dict:
    url = f"sqlite:///{tmp_path / 'study.db'}"
    db = Database(url)
    write_study(db, simulate_ratings(DESIGN, PARTICIPANTS, RaterModel(effects=effects), seed=seed), seed=seed)
    db.close()
    capsys.readouterr()
    assert main(["study", "report", "--db", url, "--out", str(tmp_path / "report"), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads((tmp_path / "report" / "report.json").read_text())
    return printed


@pytest.mark.parametrize("seed", [11])
def test_an_intentional_effect_of_20_points_is_recovered(tmp_path, capsys, seed):
    report = _report(tmp_path, {"intentional": 20}, seed, capsys)
    model = report["model"]
    assert model["kind"] == "mixedlm" and model["reference"]["condition"] == "bare"
    t = term(model, "condition[intentional]")
    assert t is not None
    assert abs(t["estimate"] - 20) < 6, t
    assert t["p"] < 0.05 and t["ci_low"] > 0
    # the frames with no effect stay near 0
    for frame in ("teleological", "mechanistic"):
        other = term(model, f"condition[{frame}]")
        assert other is not None and abs(other["estimate"]) < 6, other
    assert report["counts"]["analysed"]["participants"] == PARTICIPANTS


@pytest.mark.parametrize("seed", [12])
def test_without_an_effect_the_intentional_ci_covers_zero(tmp_path, capsys, seed):
    report = _report(tmp_path, {}, seed, capsys)
    t = term(report["model"], "condition[intentional]")
    assert t is not None
    assert t["ci_low"] < 0 < t["ci_high"], t
    assert abs(t["estimate"]) < 6
