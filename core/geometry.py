"""Planar geometry shared by every stage: angle wrapping and yaw <-> quaternion."""

from __future__ import annotations

import math
from typing import Any


def wrap_angle(a: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def yaw_from_quaternion(q: Any) -> float:
    """The yaw of a quaternion with ``x, y, z, w`` attributes (a ROS ``geometry_msgs/Quaternion``)."""
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


def quaternion_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    """The (x, y, z, w) quaternion of a rotation by ``yaw`` about z."""
    half = 0.5 * yaw
    return (0.0, 0.0, math.sin(half), math.cos(half))
