"""The global planner: Dijkstra on the inflated costmap, as NavFn plans."""

from __future__ import annotations

import functools
import math

import pytest

from core.nav.costmap import INSCRIBED, Costmap
from core.nav.planner import GridPlanner, PlanningError
from tests.conftest import world


@functools.cache
def planner(name: str) -> GridPlanner:
    return GridPlanner(Costmap(world(name)))


def test_a_plan_joins_start_and_goal_through_free_cells_only() -> None:
    w = world("bookstore")
    p = planner("bookstore")
    start, goal = (w.spawn.x, w.spawn.y), (w.waypoint("fantasy").pose.x, w.waypoint("fantasy").pose.y)
    plan = p.plan(start, goal)
    assert plan.poses[0] == start and plan.poses[-1] == goal
    assert all(p.costmap.cost_at(x, y) < INSCRIBED for x, y in plan.poses)
    # Neighbouring points are one cell apart (8-connected), and the length is their sum.
    steps = [math.dist(a, b) for a, b in zip(plan.poses, plan.poses[1:], strict=False)]
    assert max(steps) <= 0.05 * math.sqrt(2) + 0.03
    assert plan.length == pytest.approx(sum(steps))
    assert plan.length >= math.dist(start, goal)


def test_the_plan_keeps_away_from_furniture_where_there_is_room() -> None:
    w = world("small_house")
    p = planner("small_house")
    plan = p.plan((w.spawn.x, w.spawn.y), (w.waypoint("bed").pose.x, w.waypoint("bed").pose.y))
    clearance = [p.costmap.clearance(x, y) for x, y in plan.poses[5:-5]]
    # NavFn's cost weighting pushes the path off the inscribed radius (0.22 m) into open space.
    assert min(clearance) > 0.22
    assert sorted(clearance)[len(clearance) // 2] > 0.35


def test_goals_outside_the_map_or_inside_furniture_are_refused_with_a_code() -> None:
    w = world("bookstore")
    p = planner("bookstore")
    with pytest.raises(PlanningError) as outside:
        p.plan((w.spawn.x, w.spawn.y), (w.x_max + 5, 0.0))
    assert outside.value.code == "GOAL_OUTSIDE_MAP"
    # A box whose centre lies farther than the goal tolerance from any free cell.
    big = next(b for b in w.boxes if min(b.sx, b.sy) / 2 + 0.22 > p.tolerance + 0.1 and b.kind != "wall")
    with pytest.raises(PlanningError) as occupied:
        p.plan((w.spawn.x, w.spawn.y), (big.x, big.y))
    assert occupied.value.code == "GOAL_OCCUPIED"
    assert "obstacle" in str(occupied.value) or "too close" in str(occupied.value)


def test_a_goal_near_an_obstacle_snaps_to_a_free_cell_within_the_tolerance() -> None:
    w = world("bookstore")
    p = planner("bookstore")
    wp = w.waypoint("wellness").pose
    # Walk from the waypoint toward the nearest box until the costmap calls it lethal-inflated.
    x, y = wp.x, wp.y
    while p.costmap.cost_at(x, y) < INSCRIBED:
        x -= 0.01
    plan = p.plan((w.spawn.x, w.spawn.y), (x, y))
    assert math.dist(plan.poses[-1], (x, y)) <= p.tolerance
    assert p.costmap.cost_at(*plan.poses[-1]) < INSCRIBED
