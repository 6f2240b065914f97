"""Headless drives: send the robot to a waypoint as fast as the machine allows."""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

from core.nav.robot import Robot, RobotConfig
from core.world import Pose2D, World


@dataclass(frozen=True)
class DriveReport:
    world: str
    waypoint: str
    seed: int
    status: str
    error_code: str
    error_msg: str
    sim_time: float
    wall_time: float
    real_time_factor: float
    truth: Pose2D
    belief: Pose2D
    odometry: Pose2D
    goal: Pose2D
    position_error: float  # truth to goal (m)
    belief_error: float  # truth to belief (m)
    odometry_error: float  # truth to raw wheel odometry (m)
    path_length: float  # metres actually driven (ground truth)
    plan_length: float
    recoveries: int
    contacts: list[str]

    def to_dict(self) -> dict:
        return asdict(self)


def drive_to(world: World, waypoint_id: str, *, seed: int = 0, timeout: float = 600.0) -> DriveReport:
    """Drive from the spawn to one waypoint and report how it went."""
    wp = world.waypoint(waypoint_id)
    with Robot(world, RobotConfig(seed=seed)) as robot:
        t0 = time.perf_counter()
        robot.goto(wp)
        plan_length = robot.navigator.plan.length if robot.navigator.plan else 0.0
        goal = robot.run_until_idle(timeout)
        wall = time.perf_counter() - t0
        assert goal is not None
        truth, belief, odom = robot.truth, robot.pose, robot.sim.odom.pose
        return DriveReport(
            world=world.name,
            waypoint=wp.id,
            seed=seed,
            status=goal.status.name,
            error_code=goal.error_code,
            error_msg=goal.error_msg,
            sim_time=robot.time,
            wall_time=wall,
            real_time_factor=robot.time / wall if wall > 0 else math.inf,
            truth=truth,
            belief=belief,
            odometry=odom,
            goal=wp.pose,
            position_error=math.hypot(truth.x - wp.pose.x, truth.y - wp.pose.y),
            belief_error=math.hypot(truth.x - belief.x, truth.y - belief.y),
            odometry_error=math.hypot(truth.x - odom.x, truth.y - odom.y),
            path_length=robot.travelled,
            plan_length=plan_length,
            recoveries=goal.feedback.number_of_recoveries,
            contacts=sorted(robot.touched),
        )
