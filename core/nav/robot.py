"""The robot stack: simulator, localization, costmap, planner, controller, navigator.

:meth:`Robot.step` advances one 20 Hz control cycle (12 physics ticks at
240 Hz): physics and odometry, the 5 Hz scan and its map fix, then the
navigator's command. Everything is driven by the simulation clock, never by
the wall clock, so runs are reproducible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from core.nav.controller import scan_points_in_base
from core.nav.costmap import Costmap
from core.nav.localization import Localizer
from core.nav.navigator import NavGoal, Navigator
from core.sim.simulator import PHYSICS_HZ, SCAN_EVERY, OdomNoise, Scan, Simulator
from core.world import Pose2D, Waypoint, World

CONTROL_EVERY = 12  # physics ticks per control cycle: 20 Hz
CONTROL_DT = CONTROL_EVERY / PHYSICS_HZ


@dataclass(frozen=True)
class RobotConfig:
    seed: int = 0
    odom_noise: OdomNoise = field(default_factory=OdomNoise)
    localization: bool = True
    renderer: str = "tiny"  # the camera's: "tiny", "egl" or "auto" (core.sim.renderer)


class Robot:
    """A simulated TurtleBot3 Waffle with its navigation stack, in one world."""

    def __init__(self, world: World, config: RobotConfig | None = None, *, costmap: Costmap | None = None) -> None:
        self.world = world
        self.config = config or RobotConfig()
        self.sim = Simulator(
            world, seed=self.config.seed, odom_noise=self.config.odom_noise, renderer=self.config.renderer
        )
        self.costmap = costmap or Costmap(world)
        self.navigator = Navigator(self.costmap)
        self.localizer = Localizer(self.costmap) if self.config.localization else None
        self.scan: Scan | None = None
        self.scan_points: np.ndarray | None = None
        self.cmd = (0.0, 0.0)
        self.travelled = 0.0
        self.touched: set[str] = set()
        self._last_truth = self.sim.ground_truth()

    def close(self) -> None:
        self.sim.close()

    def __enter__(self) -> Robot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def time(self) -> float:
        return self.sim.time

    @property
    def pose(self) -> Pose2D:
        """The robot's belief about its pose (map frame)."""
        odom = self.sim.odom.pose
        return self.localizer.pose(odom) if self.localizer else odom

    @property
    def position_sigma(self) -> float:
        """1-sigma uncertainty (m) of the believed position."""
        if self.localizer:
            return self.localizer.update_sigma(self.sim.odom.position_sigma)
        return self.sim.odom.position_sigma

    @property
    def truth(self) -> Pose2D:
        return self.sim.ground_truth()

    def goto(self, target: Waypoint | Pose2D, label: str = "") -> NavGoal:
        """Send a NavigateToPose goal to a waypoint or a pose."""
        if isinstance(target, Waypoint):
            pose, label = target.pose, label or target.id
        else:
            pose = target
        return self.navigator.navigate_to(pose, self.time, self.pose, label)

    def cancel(self) -> NavGoal | None:
        return self.navigator.cancel(self.time)

    def step(self) -> None:
        """One 20 Hz control cycle."""
        sim = self.sim
        sim.step(CONTROL_EVERY)
        if sim.tick % SCAN_EVERY == 0:
            self.scan = sim.scan()
            self.scan_points = scan_points_in_base(self.scan.ranges, self.scan.angle_increment)
            if self.localizer:
                self.localizer.correct(sim.odom.pose, sim.odom.position_sigma, self.scan_points)
        self.cmd = self.navigator.update(self.time, self.pose, sim.cmd_vel[0], self.scan_points)
        sim.set_cmd_vel(*self.cmd)
        truth = sim.ground_truth()
        self.travelled += math.hypot(truth.x - self._last_truth.x, truth.y - self._last_truth.y)
        self._last_truth = truth
        touching = sim.contacts()
        if touching:
            self.touched.update(touching)

    def run_until_idle(self, timeout: float = 600.0) -> NavGoal | None:
        """Step until the current goal ends (or ``timeout`` sim seconds pass)."""
        end = self.time + timeout
        while self.navigator.active and self.time < end:
            self.step()
        # Let the base come to rest so the reported final pose is the settled one.
        for _ in range(10):
            self.step()
        return self.navigator.goal
