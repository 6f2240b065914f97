"""A Nav2-style global costmap: a 0.05 m occupancy grid with an inflation layer."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt

from core.world import World

LETHAL = 254
INSCRIBED = 253
FREE = 0


@dataclass(frozen=True)
class CostmapParams:
    """Parameters from turtlebot3_navigation2's waffle.yaml (global costmap)."""

    resolution: float = 0.05
    robot_radius: float = 0.22
    inflation_radius: float = 0.55
    cost_scaling_factor: float = 3.0


class Costmap:
    """Occupancy from the world's boxes, inflated for a circular robot.

    ``cost[row, col]`` with row = y index and col = x index; cell (0, 0) is
    the south-west corner at ``origin``.
    """

    def __init__(self, world: World, params: CostmapParams | None = None) -> None:
        self.world = world
        self.params = params or CostmapParams()
        res = self.params.resolution
        margin = 0.2
        self.origin = (world.x_min - margin, world.y_min - margin)
        self.width = math.ceil((world.width + 2 * margin) / res)
        self.height = math.ceil((world.height + 2 * margin) / res)
        xs = self.origin[0] + (np.arange(self.width) + 0.5) * res
        ys = self.origin[1] + (np.arange(self.height) + 0.5) * res
        occupied = np.zeros((self.height, self.width), dtype=bool)
        for box in world.boxes:
            _rasterize(occupied, box, xs, ys, res)
        self.occupied = occupied
        # Distance (m) from each cell centre to the nearest occupied cell.
        self.distance = distance_transform_edt(~occupied) * res
        p = self.params
        cost = np.where(
            self.distance <= p.inflation_radius,
            np.floor(252 * np.exp(-p.cost_scaling_factor * (self.distance - p.robot_radius))),
            FREE,
        )
        cost = np.minimum(cost, 252)
        cost[self.distance <= p.robot_radius] = INSCRIBED
        cost[occupied] = LETHAL
        self.cost = cost.astype(np.uint8)

    def world_to_cell(self, x: float, y: float) -> tuple[int, int]:
        """(row, col) of the cell containing the point (may be off the map)."""
        res = self.params.resolution
        return math.floor((y - self.origin[1]) / res), math.floor((x - self.origin[0]) / res)

    def cell_to_world(self, row: int, col: int) -> tuple[float, float]:
        res = self.params.resolution
        return self.origin[0] + (col + 0.5) * res, self.origin[1] + (row + 0.5) * res

    def in_map(self, row: int, col: int) -> bool:
        return 0 <= row < self.height and 0 <= col < self.width

    def cost_at(self, x: float, y: float) -> int:
        """Cost of the cell under the point; LETHAL off the map."""
        r, c = self.world_to_cell(x, y)
        return int(self.cost[r, c]) if self.in_map(r, c) else LETHAL

    def clearance(self, x: float, y: float) -> float:
        """Distance (m) from the point to the nearest obstacle; 0 off the map."""
        r, c = self.world_to_cell(x, y)
        return float(self.distance[r, c]) if self.in_map(r, c) else 0.0


def _rasterize(grid: np.ndarray, box, xs: np.ndarray, ys: np.ndarray, res: float) -> None:
    corners = np.array(box.corners())
    x0, y0 = corners.min(axis=0) - res
    x1, y1 = corners.max(axis=0) + res
    ci = np.nonzero((xs >= x0) & (xs <= x1))[0]
    ri = np.nonzero((ys >= y0) & (ys <= y1))[0]
    if len(ci) == 0 or len(ri) == 0:
        return
    gx, gy = np.meshgrid(xs[ci], ys[ri])
    c, s = math.cos(-box.yaw), math.sin(-box.yaw)
    dx, dy = gx - box.x, gy - box.y
    lx, ly = c * dx - s * dy, s * dx + c * dy
    # A cell is occupied when the box covers any part of it (half a cell of slack).
    inside = (np.abs(lx) <= box.sx / 2 + res / 2) & (np.abs(ly) <= box.sy / 2 + res / 2)
    grid[np.ix_(ri, ci)] |= inside
