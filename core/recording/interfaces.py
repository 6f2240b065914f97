"""What a session needs of its recorder, declared: :class:`SessionRecorder`.

:class:`core.recording.writer.Recorder` is the one that writes MCAP files; a session is
handed any object of this shape (or None, to record nothing).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class SessionRecorder(Protocol):
    """Every call a session makes on its recorder; ``t`` is the simulation time in seconds.

    ``error`` is None while recording works; the first failure sets it (the recorder or the
    session, when a write raised), and from then on the session stops writing and goes on.
    """

    error: str | None

    def odom(
        self,
        t: float,
        topic: str,
        x: float,
        y: float,
        yaw: float,
        v: float,
        w: float,
        cov: Sequence[float] | np.ndarray | None = None,
        frame_id: str = "odom",
        child_frame_id: str = "base_footprint",
    ) -> None:
        """A pose with its covariance over (x, y, yaw) and its forward and yaw rates ("/odom", "/ground_truth")."""
        ...

    def tf(self, t: float, transforms: Sequence[tuple[str, str, float, float, float]]) -> None:
        """Transforms as (parent, child, x, y, yaw) ("/tf")."""
        ...

    def cmd_vel(self, t: float, linear_x: float, angular_z: float) -> None:
        """The velocity command ("/cmd_vel")."""
        ...

    def scan(self, t: float, ranges: np.ndarray | Sequence[float]) -> None:
        """A lidar scan, ``inf`` for no return ("/scan")."""
        ...

    def occupancy_grid(self, t: float, cost: np.ndarray, resolution: float, origin_x: float, origin_y: float) -> None:
        """The costmap as an occupancy grid, row = y ("/map")."""
        ...

    def plan(self, t: float, poses: Sequence[tuple[float, float]]) -> None:
        """The global plan ("/plan")."""
        ...

    def json(self, t: float, topic: str, payload: dict[str, Any]) -> None:
        """A JSON payload on ``topic`` ("/chat", "/events", "/bdi/state", ...): any value ``json_safe`` takes,
        converted (copied) by the recorder when it is called."""
        ...

    def close(self) -> None:
        """Finish the recording; safe to call more than once."""
        ...


__all__ = ["SessionRecorder"]
