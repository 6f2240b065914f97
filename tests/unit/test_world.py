"""Worlds are data: both worlds load, and a bad world file gets a clear error."""

from __future__ import annotations

import pytest

from core.nav.costmap import INSCRIBED, Costmap
from core.world import WorldError, load_world, world_names
from tests.conftest import world

REQUIRED = {
    "bookstore": {
        "wellness",
        "fantasy",
        "history",
        "science",
        "children",
        "cookbooks",
        "travel",
        "internet",
        "cash",
        "info_desk",
        "reading_area",
        "entrance",
    },
    "small_house": {
        "bed",
        "tv",
        "sofa",
        "sink",
        "table",
        "fridge",
        "stove",
        "wardrobe",
        "desk",
        "balcony",
        "gym",
        "front_door",
    },
}


def test_both_worlds_ship():
    assert {"bookstore", "small_house"} <= set(world_names())


@pytest.mark.parametrize("name", sorted(REQUIRED))
def test_required_waypoints_with_semantic_knowledge(name):
    w = world(name)
    assert REQUIRED[name] <= set(w.waypoint_ids)
    for wp in w.waypoints:
        assert wp.name and wp.description and wp.aliases, wp.id


@pytest.mark.parametrize("name", sorted(REQUIRED))
def test_every_goal_and_the_spawn_are_on_free_costmap_cells(name):
    w = world(name)
    cm = Costmap(w)
    assert cm.cost_at(w.spawn.x, w.spawn.y) < INSCRIBED
    for wp in w.waypoints:
        assert cm.cost_at(wp.pose.x, wp.pose.y) < INSCRIBED, wp.id


def test_paper_positions():
    b = world("bookstore")
    assert (b.waypoint("wellness").pose.x, b.waypoint("wellness").pose.y) == (-1.56, -1.59)
    assert (b.waypoint("fantasy").pose.x, b.waypoint("fantasy").pose.y) == (0.66, -4.39)
    assert (b.waypoint("internet").pose.x, b.waypoint("internet").pose.y) == (4.58, -5.64)
    h = world("small_house")
    assert (h.waypoint("bed").pose.x, h.waypoint("bed").pose.y) == (-4.40, 1.04)
    assert (h.waypoint("tv").pose.x, h.waypoint("tv").pose.y) == (0.62, -4.24)


GOOD = """
name = "t"
[bounds]
x = [-3.0, 3.0]
y = [-3.0, 3.0]
[spawn]
x = 0.0
y = 0.0
[[objects]]
name = "crate"
center = [2.0, 2.0]
size = [0.5, 0.5, 0.5]
[[waypoints]]
id = "corner"
name = "corner"
pose = [-2.0, -2.0, 90]
"""


def _write(tmp_path, text):
    path = tmp_path / "w.toml"
    path.write_text(text)
    return path


SHARED = """
[[waypoints]]
id = "door"
name = "door"
knowledge = ["the way out"]
pose = [-2.0, 2.0, 0]
[[shared_knowledge]]
places = ["corner", "door"]
knowledge = ["a crate", "boxes"]
"""


def test_shared_knowledge_is_each_places_alike(tmp_path):
    w = load_world(_write(tmp_path, GOOD + SHARED))
    assert w.waypoint("corner").knowledge == ("a crate", "boxes")
    assert w.waypoint("door").knowledge == ("the way out", "a crate", "boxes")


REQUESTS = """
[requests]
corner = ["I need somewhere to put this crate", "where do the boxes go?"]
"""


def test_requests_are_each_places_own_and_apart_from_its_knowledge(tmp_path):
    w = load_world(_write(tmp_path, GOOD + REQUESTS))
    corner = w.waypoint("corner")
    assert corner.requests == ("I need somewhere to put this crate", "where do the boxes go?")
    assert "where do the boxes go?" not in corner.knowledge
    assert load_world(_write(tmp_path, GOOD)).waypoint("corner").requests == ()
    # "none": requests for what no place has, scored with the unserved list
    w = load_world(_write(tmp_path, 'unserved = ["a pool"]\n' + GOOD + REQUESTS + 'none = ["is there a sauna?"]\n'))
    assert w.unserved == ("a pool", "is there a sauna?") and all(
        wp.requests != ("is there a sauna?",) for wp in w.waypoints
    )


def test_a_good_world_file_loads(tmp_path):
    w = load_world(_write(tmp_path, GOOD))
    assert w.waypoint("corner").pose.yaw == pytest.approx(1.5708, abs=1e-4)


@pytest.mark.parametrize(
    ("change", "expect"),
    [
        (lambda t: t.replace('name = "t"\n', ""), "w.toml: name: missing required field; add `name = ...`"),
        (lambda t: t.replace("x = [-3.0, 3.0]", 'x = "wide"'), "bounds.x: expected a list of 2 numbers"),
        (lambda t: t.replace("x = 0.0", 'x = "zero"'), "spawn.x: expected int or float"),
        (
            lambda t: t + '[[waypoints]]\nid = "corner"\nname = "again"\npose = [1, 1]\n',
            "duplicate waypoint id 'corner'",
        ),
        (lambda t: t.replace("pose = [-2.0, -2.0, 90]", "pose = [2.0, 2.0]"), "inside or touching 'crate'"),
        (lambda t: t.replace("pose = [-2.0, -2.0, 90]", "pose = [9.0, 2.0]"), "outside the bounds"),
        (lambda t: t.replace("size = [0.5, 0.5, 0.5]", "size = [0.5, -1, 0.5]"), "sizes must be positive"),
        (lambda t: t.replace('id = "corner"', 'id = "Corner Spot"'), "must be a lower-case identifier"),
        (lambda t: t.replace("[spawn]", "[spawn"), "not valid TOML"),
        (lambda t: t + SHARED.replace('"corner", "door"', '"corner"'), "places: expected a list of two"),
        (lambda t: t + SHARED.replace('"door"]', '"attic"]'), "shared_knowledge[0].places: no waypoint 'attic'"),
        (lambda t: t + SHARED.replace('["a crate", "boxes"]', "[]"), "shared_knowledge[0].knowledge: expected a list"),
        (lambda t: 'unserved = ["a pool", ""]\n' + t, "unserved: expected a list of non-empty strings"),
        (
            lambda t: t + REQUESTS.replace("corner =", "attic ="),
            "requests.attic: no waypoint 'attic'; choose among corner",
        ),
        (
            lambda t: t + REQUESTS.replace('"where do the boxes go?"', '""'),
            "requests.corner: expected a list of non-empty",
        ),
        (lambda t: t + "[requests]\ncorner = 'a crate'\n", "requests.corner: expected list"),
    ],
)
def test_bad_world_files_name_file_and_field(tmp_path, change, expect):
    path = _write(tmp_path, change(GOOD))
    with pytest.raises(WorldError) as err:
        load_world(path)
    assert str(path) in str(err.value)
    assert expect in str(err.value)


def test_unknown_world_and_missing_file(tmp_path):
    with pytest.raises(WorldError, match=r"unknown world 'moon'.*bookstore"):
        load_world("moon")
    with pytest.raises(WorldError, match="no such world file"):
        load_world(tmp_path / "absent.toml")


def test_binary_world_file(tmp_path):
    path = tmp_path / "bin.toml"
    path.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(WorldError, match="cannot read"):
        load_world(path)
