"""Local controller modelled on Nav2's Regulated Pure Pursuit (RPP).

It follows the global plan with a velocity-scaled lookahead, rotates in place
toward the path when the heading error is large, slows on tight curves and on
the approach, and refuses a command whose next second would drive the
footprint into a lidar return.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core.geometry import wrap_angle
from core.sim.simulator import MAX_LINEAR, SCAN_OFFSET
from core.world import Pose2D


@dataclass(frozen=True)
class RPPParams:
    """Regulated Pure Pursuit defaults, with the waffle's speed cap."""

    desired_linear_vel: float = MAX_LINEAR
    lookahead_dist: float = 0.6
    min_lookahead_dist: float = 0.3
    max_lookahead_dist: float = 0.9
    lookahead_time: float = 1.5
    rotate_to_heading_angular_vel: float = 1.8
    rotate_to_heading_min_angle: float = 0.785
    max_angular_accel: float = 3.2
    min_approach_linear_velocity: float = 0.05
    approach_velocity_scaling_dist: float = 1.0
    regulated_linear_scaling_min_radius: float = 0.9
    regulated_linear_scaling_min_speed: float = 0.25
    max_allowed_time_to_collision: float = 1.0
    footprint_radius: float = 0.19  # about the body centre, which is where the lidar sits
    xy_goal_tolerance: float = 0.25
    goal_approach_dist: float = 0.05  # keep driving until this close before turning to the goal heading
    yaw_goal_tolerance: float = 0.25


@dataclass(frozen=True)
class ControlOutput:
    linear: float
    angular: float
    blocked: bool = False  # the collision check refused the command
    at_goal_xy: bool = False


class RegulatedPurePursuit:
    """One control step from the believed pose, the plan and the latest scan."""

    def __init__(self, params: RPPParams | None = None) -> None:
        self.params = params or RPPParams()
        self._path = np.zeros((0, 2))
        self._closest = 0
        self._goal_yaw = 0.0
        self.xy_reached = False

    def set_plan(self, poses: list[tuple[float, float]], goal_yaw: float) -> None:
        self._path = np.asarray(poses, dtype=float).reshape(-1, 2)
        seg = np.hypot(*np.diff(self._path, axis=0).T) if len(self._path) > 1 else np.zeros(0)
        self._to_end = np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]])  # arc length from each point
        self._closest = 0
        self._goal_yaw = goal_yaw
        self.xy_reached = False

    @property
    def closest_index(self) -> int:
        """Index of the plan point the robot was last closest to."""
        return self._closest

    def distance_remaining(self, pose: Pose2D) -> float:
        """Path length from the robot's closest path point to the goal."""
        path = self._path
        if len(path) == 0:
            return 0.0
        i = self._closest
        return float(self._to_end[i]) + math.dist((pose.x, pose.y), path[i])

    def _update_closest(self, pose: Pose2D) -> None:
        path = self._path
        # Search ahead of the last closest point only, as RPP prunes the plan.
        end = min(len(path), self._closest + 40)
        seg = path[self._closest : end]
        d = np.hypot(seg[:, 0] - pose.x, seg[:, 1] - pose.y)
        self._closest += int(np.argmin(d))

    def _carrot(self, pose: Pose2D, lookahead: float) -> tuple[float, float]:
        path = self._path[self._closest :]
        d = np.hypot(path[:, 0] - pose.x, path[:, 1] - pose.y)
        beyond = np.nonzero(d >= lookahead)[0]
        if len(beyond) == 0:
            return tuple(path[-1])  # type: ignore[return-value]
        j = int(beyond[0])
        if j == 0:
            return tuple(path[0])  # type: ignore[return-value]
        # Interpolate between the last point inside and the first outside the circle.
        (x0, y0), (x1, y1) = path[j - 1], path[j]
        d0, d1 = d[j - 1], d[j]
        t = (lookahead - d0) / (d1 - d0) if d1 > d0 else 1.0
        return x0 + t * (x1 - x0), y0 + t * (y1 - y0)

    def compute(self, pose: Pose2D, current_linear: float, scan_points: np.ndarray | None) -> ControlOutput:
        """Velocity command for this cycle.

        ``scan_points`` are lidar returns as an (N, 2) array in the robot
        (base_footprint) frame, or None before the first scan.
        """
        p = self.params
        if len(self._path) == 0:
            return ControlOutput(0.0, 0.0)
        self._update_closest(pose)
        gx, gy = self._path[-1]
        to_goal = math.hypot(gx - pose.x, gy - pose.y)
        # Drive on to the end of the path, then latch (stateful, as Nav2's
        # SimpleGoalChecker); inside the tolerance with the goal behind us, latch too
        # rather than circle back for the last centimetres.
        if to_goal < p.xy_goal_tolerance:
            bearing = wrap_angle(math.atan2(gy - pose.y, gx - pose.x) - pose.yaw)
            if to_goal < p.goal_approach_dist or abs(bearing) > math.pi / 2:
                self.xy_reached = True
        if self.xy_reached:
            err = wrap_angle(self._goal_yaw - pose.yaw)
            w = math.copysign(min(p.rotate_to_heading_angular_vel, max(0.4, 2.0 * abs(err))), err)
            return ControlOutput(0.0, w, at_goal_xy=True)
        lookahead = min(max(abs(current_linear) * p.lookahead_time, p.min_lookahead_dist), p.max_lookahead_dist)
        cx_w, cy_w = self._carrot(pose, lookahead)
        c, s = math.cos(pose.yaw), math.sin(pose.yaw)
        dx, dy = cx_w - pose.x, cy_w - pose.y
        cx, cy = c * dx + s * dy, -s * dx + c * dy
        heading_err = math.atan2(cy, cx)
        if abs(heading_err) > p.rotate_to_heading_min_angle:
            w = math.copysign(p.rotate_to_heading_angular_vel, heading_err)
            return ControlOutput(0.0, w)
        dist2 = cx * cx + cy * cy
        curvature = 2.0 * cy / dist2 if dist2 > 1e-9 else 0.0
        v = p.desired_linear_vel
        if abs(curvature) > 1e-9:
            radius = 1.0 / abs(curvature)
            if radius < p.regulated_linear_scaling_min_radius:
                v = max(v * radius / p.regulated_linear_scaling_min_radius, p.regulated_linear_scaling_min_speed)
        remaining = self.distance_remaining(pose)
        if remaining < p.approach_velocity_scaling_dist:
            v = max(v * remaining / p.approach_velocity_scaling_dist, p.min_approach_linear_velocity)
        v = min(v, MAX_LINEAR)
        w = v * curvature
        if scan_points is not None and self._would_collide(v, w, scan_points):
            return ControlOutput(0.0, 0.0, blocked=True)
        return ControlOutput(v, w)

    def _would_collide(self, v: float, w: float, points: np.ndarray) -> bool:
        """Forward-simulate the command and test the footprint against the scan."""
        p = self.params
        if len(points) == 0 or v <= 0:
            return False
        near = points[np.hypot(points[:, 0], points[:, 1]) < v * p.max_allowed_time_to_collision + 0.5]
        if len(near) == 0:
            return False
        r2 = p.footprint_radius**2
        x = y = th = 0.0
        dt = 0.1
        for _ in range(int(p.max_allowed_time_to_collision / dt)):
            x += v * math.cos(th) * dt
            y += v * math.sin(th) * dt
            th += w * dt
            bx = x + math.cos(th) * SCAN_OFFSET[0]
            by = y + math.sin(th) * SCAN_OFFSET[0]
            if np.any((near[:, 0] - bx) ** 2 + (near[:, 1] - by) ** 2 < r2):
                return True
        return False


def scan_points_in_base(ranges: np.ndarray, angle_increment: float) -> np.ndarray:
    """Finite lidar returns as (N, 2) points in base_footprint."""
    angles = np.arange(len(ranges)) * angle_increment
    ok = np.isfinite(ranges)
    r = ranges[ok]
    a = angles[ok]
    return np.stack([SCAN_OFFSET[0] + r * np.cos(a), SCAN_OFFSET[1] + r * np.sin(a)], axis=1)
