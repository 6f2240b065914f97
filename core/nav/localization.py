"""Scan-to-map localization: keeps the map -> odom correction, as AMCL does in Nav2.

Wheel odometry drifts without bound. Each scan, the lidar returns are
aligned to the known map by a few Gauss-Newton steps on the map's distance
field (a likelihood-field scan matcher), and the correction is applied only
when the fit is good. The robot's belief is the corrected pose; its
uncertainty grows with odometry between fixes and shrinks after each one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core.geometry import wrap_angle
from core.nav.costmap import Costmap
from core.world import Pose2D


@dataclass(frozen=True)
class LocalizerParams:
    max_residual: float = 0.25  # returns farther than this from any obstacle are ignored
    min_points: int = 40
    iterations: int = 3
    max_points: int = 180  # every other ray is plenty for a fix
    max_correction: float = 0.3  # m; a larger jump is rejected as a bad fit
    good_fit_rms: float = 0.05
    min_fix_sigma: float = 0.03  # position sigma after a perfect fit (map and scan resolution)


def compose(a: Pose2D, b: Pose2D) -> Pose2D:
    """a * b for 2-D rigid transforms."""
    c, s = math.cos(a.yaw), math.sin(a.yaw)
    return Pose2D(a.x + c * b.x - s * b.y, a.y + s * b.x + c * b.y, wrap_angle(a.yaw + b.yaw))


def inverse(a: Pose2D) -> Pose2D:
    c, s = math.cos(a.yaw), math.sin(a.yaw)
    return Pose2D(-c * a.x - s * a.y, s * a.x - c * a.y, wrap_angle(-a.yaw))


class ScanMatcher:
    """Gauss-Newton alignment of scan points to the map's distance field."""

    def __init__(self, costmap: Costmap, params: LocalizerParams | None = None) -> None:
        self.params = params or LocalizerParams()
        self.res = costmap.params.resolution
        self.origin = costmap.origin
        self.field = np.minimum(costmap.distance, 1.0)
        gy, gx = np.gradient(self.field, self.res)
        self.grad_x, self.grad_y = gx, gy
        self.h, self.w = self.field.shape

    def _sample(self, xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        fx = (xs - self.origin[0]) / self.res - 0.5
        fy = (ys - self.origin[1]) / self.res - 0.5
        c0 = np.clip(np.floor(fx).astype(int), 0, self.w - 2)
        r0 = np.clip(np.floor(fy).astype(int), 0, self.h - 2)
        tx = np.clip(fx - c0, 0, 1)
        ty = np.clip(fy - r0, 0, 1)

        def bilinear(a: np.ndarray) -> np.ndarray:
            return (
                a[r0, c0] * (1 - tx) * (1 - ty)
                + a[r0, c0 + 1] * tx * (1 - ty)
                + a[r0 + 1, c0] * (1 - tx) * ty
                + a[r0 + 1, c0 + 1] * tx * ty
            )

        return bilinear(self.field), bilinear(self.grad_x), bilinear(self.grad_y)

    def match(self, guess: Pose2D, points: np.ndarray) -> tuple[Pose2D, float, int] | None:
        """Refine ``guess`` (map frame) so ``points`` (base frame) fall on obstacles.

        Returns (pose, rms residual, points used) or None when too few returns fit.
        """
        p = self.params
        if len(points) < p.min_points:
            return None
        x, y, th = guess.x, guess.y, guess.yaw
        if len(points) > p.max_points:
            points = points[:: math.ceil(len(points) / p.max_points)]
        px, py = points[:, 0], points[:, 1]
        rms, used = math.inf, 0
        for _ in range(p.iterations):
            c, s = math.cos(th), math.sin(th)
            wx = x + c * px - s * py
            wy = y + s * px + c * py
            d, gx, gy = self._sample(wx, wy)
            keep = d < p.max_residual
            used = int(keep.sum())
            if used < p.min_points:
                return None
            d, gx, gy = d[keep], gx[keep], gy[keep]
            dxth = -s * px[keep] - c * py[keep]
            dyth = c * px[keep] - s * py[keep]
            jac = np.stack([gx, gy, gx * dxth + gy * dyth], axis=1)
            hess = jac.T @ jac + np.diag([1e-3, 1e-3, 1e-3])
            step = np.linalg.solve(hess, -jac.T @ d)
            x, y, th = x + step[0], y + step[1], th + step[2]
            rms = float(np.sqrt(np.mean(d * d)))
        return Pose2D(float(x), float(y), wrap_angle(float(th))), rms, used


class Localizer:
    """Holds map -> odom and the belief's position uncertainty."""

    def __init__(self, costmap: Costmap, params: LocalizerParams | None = None) -> None:
        self.matcher = ScanMatcher(costmap, params)
        self.params = self.matcher.params
        self.map_to_odom = Pose2D(0.0, 0.0, 0.0)
        self.sigma = 0.0  # position 1-sigma of the belief (m)
        self._last_fix_sigma = 0.0
        self._odom_sigma_at_fix = 0.0
        self.fixes = 0
        self.rejected = 0

    def pose(self, odom: Pose2D) -> Pose2D:
        """The believed pose in the map frame."""
        return compose(self.map_to_odom, odom)

    def update_sigma(self, odom_sigma: float) -> float:
        """Grow the belief's uncertainty with the odometry's growth since the last fix."""
        grown = max(0.0, odom_sigma - self._odom_sigma_at_fix)
        self.sigma = math.hypot(self._fix_sigma(), grown)
        return self.sigma

    def _fix_sigma(self) -> float:
        return self._last_fix_sigma if self.fixes else 0.0

    def correct(self, odom: Pose2D, odom_sigma: float, points: np.ndarray) -> bool:
        """Align the scan; on a good fit update map -> odom. Returns whether it did."""
        guess = self.pose(odom)
        result = self.matcher.match(guess, points)
        if result is None:
            self.rejected += 1
            return False
        fixed, rms, _ = result
        jump = math.hypot(fixed.x - guess.x, fixed.y - guess.y)
        if rms > self.params.good_fit_rms or jump > self.params.max_correction:
            self.rejected += 1
            return False
        self.map_to_odom = compose(fixed, inverse(odom))
        self.fixes += 1
        self._odom_sigma_at_fix = odom_sigma
        # The fit's residual says how well the scan pins the pose down.
        self._last_fix_sigma = max(self.params.min_fix_sigma, rms)
        self.sigma = self._last_fix_sigma
        return True
