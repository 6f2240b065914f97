"""The local controller: Regulated Pure Pursuit on a given plan."""

from __future__ import annotations

import math

import numpy as np

from core.nav.controller import RegulatedPurePursuit, RPPParams, scan_points_in_base
from core.sim.simulator import MAX_LINEAR, SCAN_OFFSET
from core.world import Pose2D


def straight(length: float = 3.0, step: float = 0.05) -> list[tuple[float, float]]:
    return [(i * step, 0.0) for i in range(round(length / step) + 1)]


def test_no_plan_no_motion() -> None:
    out = RegulatedPurePursuit().compute(Pose2D(0, 0, 0), 0.0, None)
    assert (out.linear, out.angular) == (0.0, 0.0)


def test_a_straight_path_ahead_is_driven_at_the_desired_speed() -> None:
    rpp = RegulatedPurePursuit()
    rpp.set_plan(straight(), 0.0)
    out = rpp.compute(Pose2D(0.0, 0.0, 0.0), MAX_LINEAR, None)
    assert out.linear == MAX_LINEAR
    assert abs(out.angular) < 1e-9
    assert abs(rpp.distance_remaining(Pose2D(0.0, 0.0, 0.0)) - 3.0) < 1e-9


def test_a_path_behind_is_first_turned_to_in_place() -> None:
    rpp = RegulatedPurePursuit()
    rpp.set_plan(straight(), 0.0)
    out = rpp.compute(Pose2D(0.0, 0.0, math.pi / 2), 0.0, None)
    assert out.linear == 0.0
    assert out.angular == -RPPParams().rotate_to_heading_angular_vel  # the path is to the right


def test_the_approach_slows_the_robot_down() -> None:
    rpp = RegulatedPurePursuit()
    rpp.set_plan(straight(), 0.0)
    far = rpp.compute(Pose2D(0.5, 0.0, 0.0), MAX_LINEAR, None).linear
    near = rpp.compute(Pose2D(2.6, 0.0, 0.0), MAX_LINEAR, None).linear
    assert near < far
    assert near >= RPPParams().min_approach_linear_velocity


def test_a_tight_curve_is_taken_slower_than_a_straight() -> None:
    arc = [(math.sin(a) * 0.5, 0.5 - math.cos(a) * 0.5) for a in np.linspace(0, math.pi, 60)]
    rpp = RegulatedPurePursuit()
    rpp.set_plan(arc + [(0.0 - i * 0.05, 1.0) for i in range(1, 60)], math.pi)
    out = rpp.compute(Pose2D(0.0, 0.0, 0.0), MAX_LINEAR, None)
    assert 0 < out.linear < MAX_LINEAR
    assert out.angular > 0  # turning left, toward the curve


def test_an_obstacle_in_the_next_second_blocks_the_command() -> None:
    rpp = RegulatedPurePursuit()
    rpp.set_plan(straight(), 0.0)
    wall = np.array([[0.25, y] for y in np.linspace(-0.3, 0.3, 13)])
    out = rpp.compute(Pose2D(0.0, 0.0, 0.0), MAX_LINEAR, wall)
    assert out.blocked and (out.linear, out.angular) == (0.0, 0.0)
    aside = wall + np.array([0.0, 2.0])
    assert not rpp.compute(Pose2D(0.0, 0.0, 0.0), MAX_LINEAR, aside).blocked


def test_at_the_goal_position_it_turns_to_the_goal_heading() -> None:
    rpp = RegulatedPurePursuit()
    rpp.set_plan(straight(), math.pi / 2)
    out = rpp.compute(Pose2D(3.0, 0.0, 0.0), 0.0, None)
    assert out.at_goal_xy and out.linear == 0.0 and out.angular > 0


def test_scan_points_drop_misses_and_sit_in_the_base_frame() -> None:
    ranges = np.full(360, np.inf)
    ranges[0] = 1.0  # straight ahead of the lidar
    points = scan_points_in_base(ranges, 2 * math.pi / 360)
    assert points.shape == (1, 2)
    # base_footprint is the body centre; the lidar sits SCAN_OFFSET from it.
    assert points[0, 1] == SCAN_OFFSET[1] and abs(points[0, 0] - (1.0 + SCAN_OFFSET[0])) < 1e-9
