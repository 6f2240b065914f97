"""The command layer in Italian: the rules interpreter reads prompts/rules_cues.it.toml and the worlds' [names.it].

The Italian set (evaluation/commands_it.toml) is scored by the real interpreter against the figures
measured when it was written (its first part tuned on once, its blind part never); English keeps
its decisions; a session in Italian (headless, as the lab runs it) moves the robot on "Vai alla cassa".
"""

from __future__ import annotations

import math
import random
import tomllib
from pathlib import Path

import pytest

from core.language.backends import make_backend, with_meaning
from core.language.locale import language_files
from core.language.rules.interpreter import RulesInterpreter
from core.session.builder import SessionConfig, build_session
from core.world import load_world
from evaluation.grounding import load_cases, outcome

SET = Path(__file__).resolve().parents[3] / "evaluation" / "commands_it.toml"
# Measured on the set as written (docs/languages.md): right answers out of the part's cases.
FLOORS = {"tuned": 46, "blind": 17}


def _cases() -> list[dict]:
    return tomllib.loads(SET.read_text(encoding="utf-8"))["case"]


def _score(part: str) -> tuple[int, int, list[str]]:
    rules, worlds = RulesInterpreter("it"), {}
    right, total, misses = 0, 0, []
    for c in _cases():
        if c.get("set", "tuned") != part:
            continue
        world = worlds.setdefault(c["world"], load_world(c["world"]))
        d = rules.interpret(c["say"], world, None, random.Random(0))
        ok = outcome(d) == c["expect"] and ("query" not in c or d.query == c["query"])
        total += 1
        right += ok
        if not ok:
            misses.append(f"{c['say']!r} -> {outcome(d)} {d.query} (expected {c['expect']} {c.get('query', '')})")
    return right, total, misses


@pytest.mark.parametrize("part", sorted(FLOORS))
def test_the_italian_commands_hold_their_measured_accuracy(part):
    right, total, misses = _score(part)
    assert total == (46 if part == "tuned" else 20)
    assert right >= FLOORS[part], misses


def test_the_set_is_read_by_the_shared_case_loader():
    cases = load_cases(SET)  # the format of the indirect-request sets
    assert len(cases) == 66 and {c.world for c in cases} == {"bookstore", "small_house"}


def test_every_place_is_reached_by_its_italian_name():
    rules = RulesInterpreter("it")
    for name in ("small_house", "bookstore"):
        world = load_world(name)
        for wp in world.waypoints:
            said = world.names_in("it")[wp.id]  # "la cassa", "l'ingresso"
            for text in (f"Raggiungi {said}", said):
                assert rules.interpret(text, world).target == wp.id, text


def test_italian_corrections_negations_and_typos():
    rules, house = RulesInterpreter("it"), load_world("small_house")
    assert rules.interpret("Vai alla scrivania, anzi no, al balcone", house).target == "balcony"
    assert rules.interpret("Non andare al letto, vai al divano", house).target == "sofa"
    assert rules.interpret("Non andare al letto", house).action == "stop"
    assert rules.interpret("vai al frigorifro", house).target == "fridge"
    # "casa" and "caso" share a stem: "a casa" must not read as "a caso" (a random place)
    assert rules.interpret("Vai a casa", load_world("bookstore")).action != "move"
    d = rules.interpret("Vai in garage", house)
    assert d.action == "chat" and d.query == "unknown_place" and d.mentioned == "garage"


def test_english_reads_as_before():
    rules, store, house = RulesInterpreter(), load_world("bookstore"), load_world("small_house")
    assert rules.interpret("Go to the cash desk", store).target == "cash"
    assert rules.interpret("Can you please go to the kitchen table?", house).target == "table"
    assert rules.interpret("Stop!", house).action == "stop"
    assert rules.interpret("Where are you going?", house).query == "goal"
    assert rules.interpret("take me to the kitchn table", house).target == "table"
    # English's file has no correction cue: the first place named stands, as before (the rules alone).
    assert rules.interpret("Go to the desk... no, actually the balcony", house).target == "desk"
    # The Italian cues are not English's: Italian words move no English robot.
    assert rules.interpret("Vai alla cassa", store).action != "move"


def test_the_cue_file_is_a_language_file():
    assert "prompts/rules_cues.it.toml" in language_files("it")  # so its sha256 is in a set's manifest
    assert not any("rules_cues" in rel for rel in language_files("en"))


def test_a_session_in_italian_reads_italian_and_the_robot_drives_to_the_cash_desk():
    # The semantic layer (English) wraps the rules as a model backend's would: the session in
    # Italian takes the Italian rules instead, whatever the backend.
    backend = with_meaning(make_backend("rules"))
    config = SessionConfig("bookstore", 0, "intentional", realtime=False, renderer="tiny", language="it")
    core = build_session(config, backend).core
    try:
        assert isinstance(core.interpreter, RulesInterpreter) and core.interpreter.language == "it"
        cash = core.world.waypoint("cash").pose
        start = math.hypot(core.robot.pose.x - cash.x, core.robot.pose.y - cash.y)
        decision = core.say("Vai alla cassa")
        assert decision.action == "move" and decision.target == "cash"
        assert core.agent.intention.parameters["target"] == "cash"
        for _ in range(200):
            core.tick()
        now = math.hypot(core.robot.pose.x - cash.x, core.robot.pose.y - cash.y)
        assert core.robot.navigator.active and now < start - 0.2, (start, now)
        said = [t["text"] for t in core.transcript if t.get("role") == "robot"]
        assert said and any("cassa" in s for s in said), said  # the robot answers in Italian
        d = core.say("Fermati!")
        assert d.action == "stop"
    finally:
        core.close()
