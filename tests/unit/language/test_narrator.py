"""The rules narrator: phrasings as data, every number from the snapshot, one formatting function."""

from __future__ import annotations

import random
import subprocess
import sys

import pytest

from core.language.rules.narrator import PRECISION, RulesNarrator, format_number, snapshot_fields, template_fields
from core.language.types import (
    QUERIES,
    SITUATIONS,
    Alternatives,
    Decision,
    EpisodeState,
    Frame,
    NavState,
    PoseState,
    Snapshot,
    TargetState,
    Utterance,
)

PLACES = ("wellness bookshelf", "fantasy bookshelf", "cash desk", "internet point")


def moving(**over: object) -> Snapshot:
    """The paper's bookstore moment: driving to the wellness shelf."""
    base = dict(
        t=12.0,
        world="bookstore",
        pose=PoseState(-0.72, -0.62, 1.57),
        confidence=0.95,
        position_source="odometry",
        target=TargetState("wellness", "wellness bookshelf", -1.56, -1.59, 3.14159),
        nav=NavState("EXECUTING", 3.41, 15.4, 4.2, 0),
        cmd_vel_linear=0.22,
        cmd_vel_angular=-0.31,
        places=PLACES,
    )
    base.update(over)
    return Snapshot(**base)  # type: ignore[arg-type]


def idle(**over: object) -> Snapshot:
    return moving(target=None, nav=NavState("IDLE"), cmd_vel_linear=0.0, cmd_vel_angular=0.0, **over)


@pytest.fixture(scope="module")
def narrator() -> RulesNarrator:
    return RulesNarrator()


def test_format_number_fixed_precision() -> None:
    assert format_number(-0.7249, "coord") == "-0.72"
    assert format_number(1.5708, "yaw") == "1.57"
    assert format_number(0.22, "velocity") == "0.22"
    assert format_number(0.953, "percent") == "95"
    assert format_number(1.7, "percent") == "100"  # a fraction, clamped
    assert format_number(3.414, "distance") == "3.41"
    assert format_number(15.4, "seconds") == "15"
    assert format_number(2, "count") == "2"
    assert format_number(-1.56, "coord", decimals=1) == "-1.6"


@pytest.mark.parametrize("value", [-0.0, -0.001, -0.004999, -1e-12])
def test_negative_zero_prints_without_sign(value: float) -> None:
    assert format_number(value, "coord") == "0.00"
    assert format_number(value, "velocity") == "0.00"
    assert format_number(value, "seconds") == "0"


def test_non_finite_is_never_a_number() -> None:
    assert format_number(float("nan"), "coord") == "n/a"
    assert format_number(float("inf"), "distance") == "n/a"
    with pytest.raises(ValueError, match="unknown number kind"):
        format_number(1.0, "furlongs")


def test_every_situation_and_frame_has_three_or_more_variants(narrator: RulesNarrator) -> None:
    for frame in Frame:
        for situation in SITUATIONS:
            table = narrator.phrasings[frame.value][situation]
            assert sum(len(v) for v in table.values()) >= 3, (frame, situation)
    assert {f"answer_{q}" for q in QUERIES} <= set(SITUATIONS)


def test_templates_use_only_known_fields(narrator: RulesNarrator) -> None:
    snap = moving(nav=NavState("ABORTED", 3.41, 15.4, 4.2, 2, "no path"), recovery="spin")
    known = set(snapshot_fields(snap, Decision("chat", query="unknown_place", mentioned="pool")))
    known |= set(snapshot_fields(snap, Alternatives("chat", query="clarify", option_names=("TV", "bedroom TV"))))
    # A question about the past: its episode's fields (an aborted errand, so its reason too) and a foil.
    ep = EpisodeState(1, "wellness", "wellness bookshelf", 0.0, 9.0, "aborted", words="go", reason="no path")
    contrast = Alternatives("chat", query="past_contrast", options=("wellness", "cash"), option_names=("", "cash desk"))
    known |= set(snapshot_fields(moving(episodes=(ep,)), contrast))
    for frame in Frame:
        for situation in SITUATIONS:
            for case, templates in narrator.phrasings[frame.value][situation].items():
                for t in templates:
                    assert template_fields(t) <= known, (frame, situation, case, t)


def test_an_episode_s_recorded_form_is_its_whole_dataclass_and_reads_back() -> None:
    from dataclasses import asdict

    ep = EpisodeState(3, "cash", "cash desk", 4.0, 19.5, "succeeded", words="pay", questions=("why?", "where?"))
    assert ep.to_dict() == {**asdict(ep), "questions": ["why?", "where?"]}
    assert list(ep.to_dict()) == list(asdict(ep))  # the recorded JSON's key order
    assert EpisodeState.from_dict(ep.to_dict()) == ep


def test_narrate_returns_a_rules_utterance(narrator: RulesNarrator) -> None:
    snap = moving()
    u = narrator.narrate("answer_position", Frame.MECHANISTIC, snap, None, random.Random(3))
    assert isinstance(u, Utterance)
    assert (u.frame, u.situation, u.source, u.snapshot) == (Frame.MECHANISTIC, "answer_position", "rules", snap)


def test_choice_follows_the_rng(narrator: RulesNarrator) -> None:
    snap = moving()
    a = [narrator.narrate("move", "intentional", snap, None, random.Random(s)).text for s in range(20)]
    b = [narrator.narrate("move", "intentional", snap, None, random.Random(s)).text for s in range(20)]
    assert a == b
    assert len(set(a)) >= 3


def test_mechanistic_twist_is_the_published_cmd_vel(narrator: RulesNarrator) -> None:
    snap = moving()
    texts = narrator.variants("answer_state", Frame.MECHANISTIC, snap)
    twist = [t for t in texts if "linear.x=" in t]
    assert twist
    for t in twist:
        assert "linear.x=0.22" in t and "angular.z=-0.31" in t
        assert "linear.x=-1.56" not in t  # never the target coordinate (the paper's slip)


def test_numbers_are_the_snapshot_values_exactly(narrator: RulesNarrator) -> None:
    snap = moving(pose=PoseState(-0.7249, -0.0001, 1.5708))
    said = " ".join(narrator.variants("answer_position", f, snap)[0] for f in Frame)
    assert "-0.72" in said and "1.57" in said
    assert "-0.00" not in said


def test_intentional_position_reads_like_the_paper(narrator: RulesNarrator) -> None:
    texts = narrator.variants("answer_position", Frame.INTENTIONAL, moving())
    assert any("I believe I'm at (-0.72, -0.62)" in t and "95%" in t and "odometry" in t for t in texts)


def test_teleological_goal_reads_like_the_paper(narrator: RulesNarrator) -> None:
    texts = narrator.variants("move", Frame.TELEOLOGICAL, moving())
    assert "The goal of this movement is to reach the wellness bookshelf at (-1.56, -1.59)." in texts


def test_active_and_idle_cases_differ(narrator: RulesNarrator) -> None:
    busy = narrator.variants("answer_goal", Frame.INTENTIONAL, moving())
    free = narrator.variants("answer_goal", Frame.INTENTIONAL, idle())
    assert all("wellness" in t for t in busy)
    assert not any("wellness" in t for t in free)


def test_distance_and_eta_only_when_known(narrator: RulesNarrator) -> None:
    fresh = moving(nav=NavState("ACCEPTED", 0.0, 0.0))
    for frame in Frame:
        for t in narrator.variants("move", frame, fresh):
            assert " 0.00 m" not in t and "eta=0 s" not in t


def test_unknown_place_names_it_and_lists_places(narrator: RulesNarrator) -> None:
    d = Decision("chat", query="unknown_place", mentioned="swimming pool")
    for frame in Frame:
        for t in narrator.variants("answer_unknown_place", frame, idle(), d):
            assert "“swimming pool”" in t
            assert "cash desk" in t


def test_unknown_place_without_a_name_still_lists_places(narrator: RulesNarrator) -> None:
    d = Decision("chat", query="unknown_place")
    for frame in Frame:
        for t in narrator.variants("answer_unknown_place", frame, idle(), d):
            assert "cash desk" in t


def test_user_words_are_sanitised_before_repeating(narrator: RulesNarrator) -> None:
    d = Decision("chat", query="unknown_place", mentioned='{x} "quoted"\n' + "z" * 100)
    for frame in Frame:
        for t in narrator.variants("answer_unknown_place", frame, idle(), d):
            assert "{x}" not in t and "\n" not in t and "z" * 50 not in t


def test_invalid_input_suggests_an_example_command(narrator: RulesNarrator) -> None:
    for frame in Frame:
        for t in narrator.variants("answer_invalid", frame, idle(), rng=random.Random(0)):
            assert "“" in t  # an example, quoted
    assert any(
        "understand" in t for t in narrator.variants("answer_invalid", Frame.INTENTIONAL, idle(), rng=random.Random(0))
    )


def test_no_places_falls_back_gracefully(narrator: RulesNarrator) -> None:
    snap = idle(places=())
    for frame in Frame:
        for situation in SITUATIONS:
            for t in narrator.variants(situation, frame, snap, Decision("chat", query="other")):
                assert "{" not in t and t.strip()


def test_target_known_only_from_the_decision(narrator: RulesNarrator) -> None:
    snap = idle()
    texts = narrator.variants("move_same", Frame.INTENTIONAL, snap, Decision("move", target="cash"))
    assert any("cash" in t for t in texts)


def test_same_situation_differs_by_frame_only_in_words(narrator: RulesNarrator) -> None:
    snap = moving()
    texts = {f: set(narrator.variants("answer_position", f, snap)) for f in Frame}
    assert texts[Frame.INTENTIONAL].isdisjoint(texts[Frame.MECHANISTIC])
    for f in Frame:
        assert all("-0.72" in t for t in texts[f])


def test_unknown_situation_is_an_error(narrator: RulesNarrator) -> None:
    with pytest.raises(ValueError, match="unknown situation"):
        narrator.narrate("dance", Frame.INTENTIONAL, moving())


def test_missing_phrasings_are_reported() -> None:
    with pytest.raises(ValueError, match="lack situations"):
        RulesNarrator({"intentional": {}, "teleological": {}, "mechanistic": {}})


def test_precision_table_covers_every_kind_used() -> None:
    assert set(PRECISION) == {"coord", "yaw", "velocity", "distance", "percent", "seconds", "count"}


def test_language_core_never_imports_the_ui() -> None:
    code = (
        "import sys, core.language.rules.interpreter, core.language.rules.narrator, core.language.audit; "
        "bad = [m for m in ('textual', 'rich') if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr
