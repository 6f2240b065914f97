"""Localization: scan matching against the known map corrects odometry drift."""

from __future__ import annotations

import functools
import math

import numpy as np

from core.nav.costmap import Costmap
from core.nav.localization import Localizer, compose, inverse
from core.sim.simulator import Simulator
from core.world import Pose2D
from tests.conftest import world


@functools.cache
def costmap(name: str) -> Costmap:
    return Costmap(world(name))


def scan_at(name: str, pose: Pose2D) -> np.ndarray:
    """Lidar returns, in the robot frame, of a real simulated scan taken at ``pose``."""
    from core.nav.controller import scan_points_in_base

    sim = Simulator(world(name), seed=0, spawn=pose)
    try:
        scan = sim.scan()
        return scan_points_in_base(scan.ranges, scan.angle_increment)
    finally:
        sim.close()


def test_compose_and_inverse_are_rigid_transforms() -> None:
    a = Pose2D(1.0, -2.0, 0.7)
    b = Pose2D(0.3, 0.4, -1.2)
    ident = compose(a, inverse(a))
    assert abs(ident.x) < 1e-12 and abs(ident.y) < 1e-12 and abs(ident.yaw) < 1e-12
    c = compose(compose(a, b), inverse(b))
    assert math.isclose(c.x, a.x) and math.isclose(c.y, a.y) and math.isclose(c.yaw, a.yaw)


def test_a_drifted_odometry_is_pulled_back_to_the_truth() -> None:
    truth = world("bookstore").spawn
    points = scan_at("bookstore", truth)
    loc = Localizer(costmap("bookstore"))
    drifted = Pose2D(truth.x + 0.12, truth.y - 0.08, truth.yaw + 0.04)  # odometry that has drifted
    assert loc.correct(drifted, 0.1, points)
    fixed = loc.pose(drifted)
    assert math.hypot(fixed.x - truth.x, fixed.y - truth.y) < 0.03
    assert abs(fixed.yaw - truth.yaw) < 0.02
    assert loc.fixes == 1 and loc.sigma >= loc.params.min_fix_sigma


def test_a_correction_too_far_from_the_guess_is_rejected() -> None:
    truth = world("small_house").spawn
    points = scan_at("small_house", truth)
    loc = Localizer(costmap("small_house"))
    far = Pose2D(truth.x + 3.0, truth.y + 2.0, truth.yaw)
    assert not loc.correct(far, 0.1, points)
    assert loc.rejected == 1 and loc.fixes == 0
    assert loc.map_to_odom == Pose2D(0.0, 0.0, 0.0)  # untouched


def test_uncertainty_grows_with_odometry_and_falls_after_a_fix() -> None:
    truth = world("bookstore").spawn
    points = scan_at("bookstore", truth)
    loc = Localizer(costmap("bookstore"))
    assert loc.update_sigma(0.05) == 0.05
    assert loc.update_sigma(0.2) == 0.2
    assert loc.correct(truth, 0.2, points)
    after = loc.sigma
    assert after < 0.2
    assert loc.update_sigma(0.25) > after  # grows again with the odometry since the fix
