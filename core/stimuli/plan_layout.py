"""Where the plan view's place labels go: beside their waypoint, clear of each other and of furniture.

Greedy placement in pixel space: waypoints in a fixed order (the most crowded first), each label
tried at positions on rings of growing radius around its marker (right, left, above, below first,
then the diagonals, then farther out with a leader line back to the marker); the first position
whose box stays inside the picture and touches no placed label, no furniture, no wall and no
other marker wins. A label with no free position at all takes the least-covered one (the tests
check that both shipped worlds need none of that).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

Rect = tuple[float, float, float, float]  # x0, y0, x1, y1 in pixels, y down


@dataclass(frozen=True)
class Label:
    """One placed label: its text box, its anchor (the marker) and whether it needs a leader line."""

    text: str
    box: Rect
    anchor: tuple[float, float]
    leader: bool


def overlap(a: Rect, b: Rect) -> float:
    """The area two rectangles share (0 when they only touch)."""
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    return w * h if w > 0 and h > 0 else 0.0


def _grow(r: Rect, m: float) -> Rect:
    return (r[0] - m, r[1] - m, r[2] + m, r[3] + m)


def _candidates(x: float, y: float, w: float, h: float, r: float) -> list[tuple[Rect, bool]]:
    """Label boxes around the marker at (x, y): near ones first, then rings farther out."""
    near = [
        (x + r + 2, y - h / 2),  # right
        (x - r - 2 - w, y - h / 2),  # left
        (x - w / 2, y - r - 2 - h),  # above
        (x - w / 2, y + r + 2),  # below
        (x + r, y - r - h),  # above right
        (x - r - w, y - r - h),
        (x + r, y + r),
        (x - r - w, y + r),
    ]
    out = [((px, py, px + w, py + h), False) for px, py in near]
    for ring in range(1, 16):
        dist = r + 2 + ring * max(6.0, 0.6 * h)
        for k in range(16):
            a = 2 * math.pi * k / 16
            cx, cy = x + dist * math.cos(a), y - dist * math.sin(a)
            # The box's side that faces the marker sits on the ring.
            px = cx if math.cos(a) > 0.2 else cx - w if math.cos(a) < -0.2 else cx - w / 2
            py = cy - h / 2 if abs(math.sin(a)) < 0.4 else (cy - h if math.sin(a) > 0 else cy)
            out.append(((px, py, px + w, py + h), True))
    return out


def place_labels(
    markers: Sequence[tuple[str, float, float]],
    obstacles: Sequence[Rect],
    size: tuple[int, int],
    text_size: callable,  # type: ignore[valid-type]
    marker_radius: float,
    margin: float = 2.0,
) -> list[Label]:
    """Place one label per marker (text, x, y in pixels) clear of ``obstacles`` and of one another.

    ``text_size(text)`` gives a label's (width, height) in pixels; ``margin`` is the clear space
    kept around each label box.
    """
    width, height = size
    dots = [(x - marker_radius, y - marker_radius, x + marker_radius, y + marker_radius) for _, x, y in markers]

    def crowding(i: int) -> int:
        _, x, y = markers[i]
        return -sum(1 for _, u, v in markers if abs(u - x) + abs(v - y) < 80)

    placed: list[Label] = [None] * len(markers)  # type: ignore[list-item]
    boxes: list[Rect] = []
    for i in sorted(range(len(markers)), key=lambda i: (crowding(i), i)):
        text, x, y = markers[i]
        w, h = text_size(text)
        best: tuple[float, Rect, bool] | None = None
        for box, leader in _candidates(x, y, w, h, marker_radius):
            inside = box[0] >= 1 and box[1] >= 1 and box[2] <= width - 1 and box[3] <= height - 1
            if not inside:
                continue
            grown = _grow(box, margin)
            cost = sum(overlap(grown, b) for b in boxes) + sum(overlap(grown, o) for o in obstacles)
            cost += sum(overlap(grown, d) for j, d in enumerate(dots) if j != i)
            if cost == 0:
                best = (0.0, box, leader)
                break
            if best is None or cost < best[0]:
                best = (cost, box, leader)
        if best is None:  # nowhere inside the picture: right of the marker, clipped
            best = (0.0, (x + marker_radius + 2, y - h / 2, x + marker_radius + 2 + w, y + h / 2), False)
        placed[i] = Label(text, best[1], (x, y), best[2])
        boxes.append(best[1])
    return placed


def material_color(world: Any, kind: str) -> tuple[int, int, int] | None:
    """The mean colour of the material of ``kind`` in ``world`` (None: no material, or no texture file)."""
    name = world.material(kind)
    if not name:
        return None
    from core.sim.textures import mean_color

    try:
        return mean_color(name)
    except (OSError, ValueError):
        return None


def dashed_line(
    draw: Any, pts: Sequence[tuple[float, float]], fill: tuple[int, int, int], width: int, dash: float, gap: float
) -> None:
    """A dashed polyline: dashes continue across the vertices."""
    on, left = True, dash
    for (x0, y0), (x1, y1) in itertools.pairwise(pts):
        seg = math.hypot(x1 - x0, y1 - y0)
        pos = 0.0
        while seg - pos > 1e-9:
            step = min(left, seg - pos)
            if on:
                a, b = pos / seg, (pos + step) / seg
                draw.line(
                    [(x0 + a * (x1 - x0), y0 + a * (y1 - y0)), (x0 + b * (x1 - x0), y0 + b * (y1 - y0))],
                    fill=fill,
                    width=width,
                )
            pos += step
            left -= step
            if left <= 1e-9:
                on = not on
                left = dash if on else gap
