"""What a UI reads of a live session: :class:`SessionView`, read-only.

The app draws from this view and nothing else of the session's insides (never the robot,
its simulator or its navigator), so the core can change behind it; commands go the other
way, through :class:`core.session.session.Session` and its core.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from core.agent.bdi import Belief, Desire, Intention
from core.language.types import Frame, Snapshot
from core.session.state import plan_ahead
from core.world import Pose2D, World

if TYPE_CHECKING:
    from core.session.cycle import SessionCore


class SessionView:
    """A read-only window on a :class:`~core.session.cycle.SessionCore`, read live at each access."""

    def __init__(self, core: SessionCore) -> None:
        self._core = core

    @property
    def world(self) -> World:
        return self._core.world

    @property
    def time(self) -> float:
        """Simulation time (s)."""
        return self._core.time

    @property
    def frame(self) -> Frame:
        """The active explanation frame."""
        return self._core.frame

    @property
    def backend(self) -> str:
        """The language backend as the session shows it: its name, and the model when there is one."""
        return self._core.backend

    @property
    def notices(self) -> tuple[str, ...]:
        """Every notice so far, oldest first."""
        return tuple(self._core.notices)

    @property
    def recording(self) -> bool:
        """Whether a recorder is attached and still writing."""
        recorder = self._core.recorder
        return recorder is not None and not recorder.error

    @property
    def pose(self) -> Pose2D:
        """Where the robot believes it is (map frame)."""
        return self._core.robot.pose

    @property
    def plan(self) -> list[tuple[float, float]]:
        """The active goal's plan, start to goal (empty when no goal is active)."""
        return plan_ahead(self._core.robot.navigator)

    @property
    def target(self) -> str | None:
        """The label of the latest goal (kept after it ends), None before the first."""
        goal = self._core.robot.navigator.goal
        return goal.label if goal else None

    @property
    def beliefs(self) -> tuple[Belief, ...]:
        return self._core.agent.beliefs.all()

    @property
    def desires(self) -> tuple[Desire, ...]:
        return tuple(self._core.agent.desires)

    @property
    def intention(self) -> Intention | None:
        return self._core.agent.intention

    def snapshot(self) -> Snapshot:
        """The belief state now (navigation status, distance and time remaining...)."""
        return self._core.snapshot()

    def lidar_hits(self, every: int = 1) -> list[tuple[float, float]]:
        """The latest scan's returns in the map frame, every ``every``-th ray (empty before the first scan)."""
        robot = self._core.robot
        if robot.scan_points is None:
            return []
        pose = robot.pose
        c, s = math.cos(pose.yaw), math.sin(pose.yaw)
        return [(pose.x + c * px - s * py, pose.y + s * px + c * py) for px, py in robot.scan_points[::every]]

    def camera_image(self, width: int, height: int) -> np.ndarray:
        """The front camera's RGB image (height x width x 3, uint8), rendered now."""
        return self._core.camera_image(width, height)
