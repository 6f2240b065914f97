"""Navigation modelled on Nav2: every waypoint, tours, failures, cancel and preemption."""

from __future__ import annotations

import math

import pytest

from core.geometry import wrap_angle
from core.nav.drive import drive_to
from core.nav.robot import Robot, RobotConfig
from core.nav.status import GoalStatus
from core.world import Box, Pose2D

from .conftest import world

XY_TOL, YAW_TOL = 0.25, 0.25
CASES = [(w, wp.id) for w in ("bookstore", "small_house") for wp in world(w).waypoints]


@pytest.mark.parametrize(("world_name", "waypoint"), CASES)
def test_every_waypoint_is_reached_from_the_spawn(world_name, waypoint):
    r = drive_to(world(world_name), waypoint, seed=0)
    assert r.status == "SUCCEEDED", r.error_msg
    assert r.position_error < XY_TOL
    assert abs(wrap_angle(r.truth.yaw - r.goal.yaw)) < YAW_TOL + 0.05
    assert r.contacts == []
    assert r.recoveries == 0


@pytest.mark.slow
@pytest.mark.parametrize("world_name", ["bookstore", "small_house"])
def test_a_tour_through_every_waypoint_in_a_row(world_name):
    """The belief stays within a bounded error of the truth over the whole tour."""
    w = world(world_name)
    worst_belief, worst_odom = 0.0, 0.0
    with Robot(w, RobotConfig(seed=1)) as robot:
        for wp in w.waypoints:
            robot.goto(wp)
            while robot.navigator.active:
                robot.step()
                t, b, o = robot.truth, robot.pose, robot.sim.odom
                worst_belief = max(worst_belief, math.hypot(t.x - b.x, t.y - b.y))
                worst_odom = max(worst_odom, math.hypot(t.x - o.x, t.y - o.y))
            goal = robot.navigator.goal
            assert goal.status == GoalStatus.SUCCEEDED, (wp.id, goal.error_msg)
            t = robot.truth
            assert math.hypot(t.x - wp.pose.x, t.y - wp.pose.y) < XY_TOL, wp.id
        assert robot.touched == set()
        travelled = robot.travelled
    print(
        f"{world_name}: tour {travelled:.1f} m, worst belief error {worst_belief:.3f} m, "
        f"raw wheel odometry drift up to {worst_odom:.3f} m"
    )
    assert worst_belief < 0.15
    assert travelled > 40


def _robot(name="bookstore", **kw):
    return Robot(world(name), RobotConfig(**kw))


def test_goal_inside_furniture_is_aborted_at_once_with_a_reason():
    with _robot() as robot:
        goal = robot.goto(Pose2D(1.41, -1.45, 0.0))  # bookshelf_a_1's centre
        assert goal.status == GoalStatus.ABORTED
        assert goal.error_code == "GOAL_OCCUPIED" and "obstacle" in goal.error_msg
        assert robot.time == 0.0


def test_goal_outside_the_map_is_aborted_at_once():
    with _robot() as robot:
        goal = robot.goto(Pose2D(40.0, 0.0, 0.0))
        assert goal.status == GoalStatus.ABORTED and goal.error_code == "GOAL_OUTSIDE_MAP"


def test_unreachable_goal_is_aborted_quickly(tmp_path):
    # A free pocket sealed by a ring of crates: on the map, but no way in.
    text = (
        'name = "sealed"\n[bounds]\nx = [-4.0, 4.0]\ny = [-4.0, 4.0]\n[spawn]\nx = -3.0\ny = -3.0\n'
        + "".join(
            f'[[objects]]\nname = "ring_{i}"\ncenter = [{x}, {y}]\nsize = [{sx}, {sy}, 1.0]\n'
            for i, (x, y, sx, sy) in enumerate(
                [(2.0, 0.8, 2.0, 0.2), (2.0, 3.2, 2.0, 0.2), (0.9, 2.0, 0.2, 2.6), (3.1, 2.0, 0.2, 2.6)]
            )
        )
        + '[[waypoints]]\nid = "pocket"\nname = "pocket"\npose = [2.0, 2.0]\n'
    )
    path = tmp_path / "sealed.toml"
    path.write_text(text)
    from core.world import load_world

    w = load_world(path)
    with Robot(w) as robot:
        goal = robot.goto(w.waypoint("pocket"))
        assert goal.status == GoalStatus.ABORTED and goal.error_code == "NO_VALID_PATH"
        assert "cannot be reached" in goal.error_msg


def test_cancel_stops_the_robot():
    with _robot() as robot:
        robot.goto(world("bookstore").waypoint("internet"))
        for _ in range(100):
            robot.step()
        goal = robot.cancel()
        assert goal.status == GoalStatus.CANCELED
        for _ in range(40):
            robot.step()
        v, w = robot.sim.ground_truth_twist()
        assert abs(v) < 0.01 and abs(w) < 0.05
        assert robot.cancel() is None  # nothing left to cancel


def test_a_new_goal_replaces_the_running_one_mid_route():
    events = []
    with _robot() as robot:
        robot.navigator.subscribe(events.append)
        first = robot.goto(world("bookstore").waypoint("internet"))
        for _ in range(120):
            robot.step()
        second = robot.goto(world("bookstore").waypoint("cash"))
        assert second.goal_id != first.goal_id
        goal = robot.run_until_idle(200)
        assert goal.status == GoalStatus.SUCCEEDED and goal.label == "cash"
    kinds = [(e.goal.goal_id, e.kind) for e in events]
    assert (first.goal_id, "canceled") in kinds
    assert kinds[-1] == (second.goal_id, "succeeded")


def test_feedback_every_cycle():
    with _robot() as robot:
        robot.goto(world("bookstore").waypoint("fantasy"))
        seen = []
        for _ in range(60):
            robot.step()
            seen.append(robot.navigator.goal.feedback)
        assert seen[-1].navigation_time > seen[0].navigation_time
        assert seen[-1].distance_remaining < seen[0].distance_remaining
        assert all(f.estimated_time_remaining >= 0 for f in seen)


def test_boxed_in_robot_recovers_then_aborts_in_bounded_time():
    w = world("small_house")
    with Robot(w) as robot:
        s = w.spawn
        # Crates the map does not know, all around the robot.
        for i, (dx, dy, sx, sy) in enumerate(
            [(0.45, 0, 0.1, 1.0), (-0.5, 0, 0.1, 1.0), (0, 0.45, 1.0, 0.1), (0, -0.45, 1.0, 0.1)]
        ):
            robot.sim.add_obstacle(Box(f"crate_{i}", "crate", s.x + dx, s.y + dy, sx, sy, 0.5))
        robot.goto(w.waypoint("tv"))
        goal = robot.run_until_idle(300)
        assert goal.status == GoalStatus.ABORTED
        assert goal.error_code == "RECOVERIES_EXHAUSTED"
        assert goal.feedback.number_of_recoveries == robot.navigator.params.max_recoveries
        assert goal.ended_at - goal.accepted_at < 150
