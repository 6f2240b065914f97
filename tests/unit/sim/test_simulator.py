"""The simulated Waffle: limits, odometry, sensors, quiet and deterministic."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np

from core.nav.robot import Robot, RobotConfig
from core.sim.simulator import MAX_ANGULAR, MAX_LINEAR, SCAN_MAX, SCAN_MIN, OdomNoise, Simulator
from tests.conftest import world


def test_twist_is_clamped_and_tracked():
    with Simulator(world("small_house")) as sim:
        assert sim.set_cmd_vel(1.0, -5.0) == (MAX_LINEAR, -MAX_ANGULAR)
        assert sim.set_cmd_vel(float("nan"), 0.3) == (0.0, 0.0)
        sim.set_cmd_vel(0.26, 0.0)
        sim.step(240 * 2)
        v, _ = sim.ground_truth_twist()
        assert abs(v - 0.26) < 0.005


def test_acceleration_is_limited():
    with Simulator(world("small_house")) as sim:
        sim.set_cmd_vel(0.26, 0.0)
        sim.step(24)  # 0.1 s at 1.0 m/s^2 reaches 0.1 m/s, not 0.26
        assert sim.cmd_vel[0] == np.float64(sim.cmd_vel[0])
        assert 0.09 < sim.cmd_vel[0] < 0.11


def test_spin_in_place_reaches_the_angular_limit():
    with Simulator(world("small_house")) as sim:
        sim.set_cmd_vel(0.0, MAX_ANGULAR)
        sim.step(240)
        _, w = sim.ground_truth_twist()
        assert abs(w - MAX_ANGULAR) < 0.05


def test_odometry_drifts_from_truth_but_not_without_noise():
    w = world("small_house")
    drifts = {}
    for k in (0.0, 0.01):
        with Simulator(w, odom_noise=OdomNoise(k)) as sim:
            sim.set_cmd_vel(0.2, 0.3)
            sim.step(240 * 5)
            t, o = sim.ground_truth(), sim.odom
            drifts[k] = math.hypot(t.x - o.x, t.y - o.y)
            assert o.position_sigma >= 0
    assert drifts[0.0] < 0.03  # wheel slip alone, no encoder noise
    assert drifts[0.01] > drifts[0.0]


def test_lidar_has_360_rays_within_range():
    with Simulator(world("bookstore")) as sim:
        scan = sim.scan()
        assert scan.ranges.shape == (360,)
        finite = scan.ranges[np.isfinite(scan.ranges)]
        assert len(finite) > 50
        assert finite.min() >= SCAN_MIN and finite.max() <= SCAN_MAX


def test_camera_image_on_demand():
    with Simulator(world("bookstore")) as sim:
        img = sim.camera_image(160, 120)
        assert img.shape == (120, 160, 3) and img.dtype == np.uint8
        assert img.std() > 5  # not a blank frame


def test_same_seed_same_run_bit_identical():
    def run(seed):
        with Robot(world("bookstore"), RobotConfig(seed=seed)) as robot:
            robot.goto(world("bookstore").waypoint("wellness"))
            poses = []
            for _ in range(200):
                robot.step()
                t = robot.truth
                poses.append((t.x, t.y, t.yaw, robot.pose.x, robot.pose.y))
            return poses

    a, b, c = run(3), run(3), run(4)
    assert a == b
    assert a != c


def test_nothing_reaches_stdout_or_stderr():
    code = (
        "from core.world import load_world\n"
        "from core.sim.simulator import Simulator\n"
        "s = Simulator(load_world('bookstore'))\n"
        "s.step(10); s.scan(); s.camera_image(32, 24); s.close()\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout == "" and out.stderr == ""
