"""Nothing English in the robot's Italian lines: the places by the world's Italian names, the values
(status, position source, recovery, outcome, the controller's messages) in Italian words, and no
word of the English phrasings that Italian does not write too, but the identifiers the mechanistic
frame keeps (phrasings.it.toml [terms]).

The English words are derived as the guard derives them (core.language.wording.english_words): the
tokens of phrasings.toml and of the values English says as they are, less the Italian phrasings'
tokens and the kept identifiers. The first test checks that this subtraction hides nothing: every
token the two files share is a kept identifier or an Italian word spelled like an English one.
"""

from __future__ import annotations

import random
from dataclasses import replace
from pathlib import Path

import pytest

from core.errors import MentalistError
from core.language.audit import audit_utterance
from core.language.rules.narrator import RulesNarrator, snapshot_fields
from core.language.rules.text import load_prompt
from core.language.types import SITUATIONS, Alternatives, Frame, Snapshot
from core.language.wording import REQUIRED_VALUES, english_in, strings, tokens, values
from core.nav.costmap import Costmap
from core.nav.navigator import Navigator
from core.nav.planner import GridPlanner, PlanningError
from core.stimuli.study.design import load_study
from core.world import Pose2D, WorldError, load_world, parse_world, read_toml, world_named, world_names
from tests.unit.language.test_fact_parity import DECISIONS, MOMENTS

# Italian words spelled as English ones (a, in, no, so, me, serve, robot, ...): allowed in both.
HOMOGRAPHS = {"a", "all", "d", "i", "in", "me", "mobile", "no", "so", "serve", "base", "input", "robot", "far", "zero"}


def _english_place_words() -> set[str]:
    """The words of the worlds' English place names that no Italian name uses."""
    english, italian = set(), set()
    for name in world_names():
        w = load_world(name)
        english |= set().union(*(tokens(wp.name) for wp in w.waypoints))
        italian |= set().union(*(tokens(n) for n in w.names_in("it").values()))
    return {t for t in english - italian - HOMOGRAPHS if len(t) > 1}  # "children's": not the "s" of "13 s"


def test_the_italian_phrasings_share_with_english_only_identifiers_and_homographs() -> None:
    it = load_prompt("phrasings.it.toml")
    kept = {t.lower() for t in it["terms"]["kept"]}
    lines = strings({k: v for k, v in it.items() if k not in ("values", "terms")})
    shared = set().union(*map(tokens, lines)) & set().union(*map(tokens, strings(load_prompt("phrasings.toml"))))
    assert shared - kept - HOMOGRAPHS == set()
    assert not [t for t in lines if {v.lower() for v in REQUIRED_VALUES["status"]} & tokens(t)]  # no EXECUTING


@pytest.mark.parametrize("world", ["bookstore", "small_house"])
def test_every_italian_line_says_no_english_word_and_names_the_places_in_italian(world: str) -> None:
    narrator, w = RulesNarrator(language="it"), load_world(world)
    names, english_places = w.names_in("it"), _english_place_words()
    target = w.waypoints[1]
    said = 0
    for m, state in MOMENTS.items():
        state = dict(state, world=world, places=[wp.name for wp in w.waypoints])
        if state["target"]:
            state["target"] = {**state["target"], "id": target.id, "name": target.name}
        snapshot = Snapshot.from_dict(state)
        for d, decision in DECISIONS.items():
            if decision is not None and decision.target:
                decision = replace(decision, target=target.id)
            if isinstance(decision, Alternatives):  # the world's own two places
                two = w.waypoints[1:3]
                decision = replace(decision, options=tuple(p.id for p in two), option_names=tuple(p.name for p in two))
            for situation in SITUATIONS:
                for frame in Frame:
                    for text in narrator.variants(situation, frame, snapshot, decision, random.Random(0)):
                        said += 1
                        assert english_in(text, "it") == [], (m, d, situation, text)
                        assert not tokens(text) & english_places, (m, d, situation, text)
                        if said % 5 == 0:  # the Italian names pass the audit too (every line: test_phrasings_it)
                            assert audit_utterance(text, frame, snapshot, language="it").ok, (situation, text)
        fields = snapshot_fields(snapshot, None, random.Random(0), "it")
        assert fields["places"] == ", ".join(names[wp.id] for wp in w.waypoints)
        if snapshot.target is not None:
            assert fields["target_name"] == names[target.id]
    assert said > 1000


def test_the_values_are_said_in_italian_and_the_controllers_messages_are_translated() -> None:
    v = values("it")
    for kind, needed in REQUIRED_VALUES.items():
        for value in needed:
            assert english_in(v.word(kind, value), "it") == [], (kind, value)
    house = load_world("small_house")
    planner = GridPlanner(Costmap(house))
    messages = []
    for start, goal in (((100.0, 0.0), (0.0, 0.0)), ((house.spawn.x, house.spawn.y), (100.0, 100.0))):
        with pytest.raises(PlanningError) as exc:
            planner.plan(start, goal)
        messages.append(str(exc.value))
    nav = Navigator(Costmap(house))
    nav.navigate_to(Pose2D(100.0, 100.0), 0.0, house.spawn)  # refused at once: outside the map
    messages.append(nav.goal.error_msg)
    nav.navigate_to(Pose2D(house.waypoints[0].pose.x, house.waypoints[0].pose.y), 1.0, house.spawn)
    nav.cancel(2.0)
    messages.append(nav.goal.error_msg)
    for message in messages:
        said = v.error(message)
        assert said != v.other_error and not english_in(said, "it"), (message, said)
    assert v.error("a message no pattern knows") == v.other_error == "errore di navigazione"
    joined = v.contract("Vado a la cassa, poi A l'ingresso e su il letto")
    assert joined == "Vado alla cassa, poi All'ingresso e sul letto"


def _world_without(tmp_path: Path, place: str) -> Path:
    text = (Path(load_world("small_house").source)).read_text(encoding="utf-8")
    line = f'{place} = "{load_world("small_house").names_in("it")[place]}"\n'
    assert line in text
    path = tmp_path / "house.toml"
    path.write_text(text.replace(line, ""), encoding="utf-8")
    return path


def test_a_world_without_an_italian_name_for_a_place_is_refused_in_one_line(tmp_path: Path) -> None:
    world = _world_without(tmp_path, "fridge")
    study = tmp_path / "s.toml"
    study.write_text(
        'name = "s"\nlanguage = "it"\nseed = 1\nframes = ["intentional"]\nviews = ["plan"]\nllm = "rules"\n'
        f'[[task]]\nid = "a"\nworld = "{world}"\nsteps = [{{ say = "Go to the bed", it = "Vai al letto" }}]\n',
        encoding="utf-8",
    )
    with pytest.raises(MentalistError) as exc:
        load_study(study)
    message = str(exc.value)
    assert "\n" not in message and "'fridge'" in message and "[names.it]" in message and "small_house" in message
    data = read_toml(world, WorldError, "world file")
    data["names"]["it"]["sofa"] = ""
    data["names"]["it"]["garage"] = "il garage"
    with pytest.raises(WorldError) as bad:
        parse_world(data, str(world))
    assert "names.it" in str(bad.value) and "\n" not in str(bad.value)
    # English needs no table: the world's own names
    assert load_world(world).check_names("en")["fridge"] == "refrigerator"
    # a world file of the same name loaded from elsewhere does not replace the shipped one's names
    assert world_named("small_house").names_in("it")["fridge"] == "il frigorifero"


def test_the_italian_guard_refuses_english_swapped_pairs_and_other_places() -> None:
    from core.language.llm.guard import guard

    s = Snapshot.from_dict(MOMENTS["moving"])  # going to the wellness bookshelf, pose (0.08, 0.45)
    ok = "Credo di essere in (0,08; 0,45), diretto verso lo scaffale del benessere."
    assert guard(ok, Frame.INTENTIONAL, "answer_position", s, None, "it") is None
    cases = {
        "Credo di essere in (0,08; 0,45), the target is near.": "English words",
        "L'obiettivo attuale è lo scaffale del benessere. Il robot è in (-1,56; -1,59).": "as its own position",
        "Credo che lo scaffale del benessere si trovi in (0,08; 0,45), e intendo arrivarci.": "as the target's",
        "Credo di essere in (0,08; 0,45), diretto verso la cassa.": "names la cassa, not the target",
        "Credo di essere in (0,08; 0,45), e sono arrivato allo scaffale del benessere.": "claims arrival",
    }
    for text, why in cases.items():
        problem = guard(text, Frame.INTENTIONAL, "answer_position", s, None, "it")
        assert problem is not None and why in problem, (text, problem)


def test_the_audit_refuses_an_italian_line_that_says_english_outside_quotes() -> None:
    """A line in Italian that says English words outside quotes (an untranslated value, a stray word) is
    out of its frame, so `stimuli build` refuses it; quoted words are reported speech (the user's words,
    as the audit treats them in every check)."""
    w = load_world("bookstore")
    state = dict(MOMENTS[next(iter(MOMENTS))], world="bookstore", places=[wp.name for wp in w.waypoints])
    snapshot = Snapshot.from_dict(state)
    narrator = RulesNarrator(language="it")
    line = narrator.variants("answer_unknown_place", Frame.INTENTIONAL, snapshot, None, random.Random(0))[0]
    assert audit_utterance(line, Frame.INTENTIONAL, snapshot, language="it").in_frame, line
    quoted = "Temo di non sapere un posto chiamato “the poetry corner”. So la cassa."
    assert audit_utterance(quoted, Frame.INTENTIONAL, snapshot, language="it").in_frame  # reported speech
    stray = "Temo di non sapere un posto chiamato the poetry corner. So la cassa."
    result = audit_utterance(stray, Frame.INTENTIONAL, snapshot, language="it")
    assert not result.in_frame and not result.ok
    flagged = [p.split(": ")[-1].split(", ") for p in result.problems if "English words" in p]
    assert flagged and "the" in flagged[0], result.problems
