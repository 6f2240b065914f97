"""The plan view: the world from above in Unicode characters, redrawn as the robot drives."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

from rich.segment import Segment
from rich.style import Style
from textual.geometry import Region
from textual.strip import Strip
from textual.widget import Widget

from core.world import World

ARROWS = "→↗↑↖←↙↓↘"  # heading in 45° sectors, counter-clockwise from east
KIND_CHARS = {"wall": "█", "bookshelf": "▓", "column": "█"}
KIND_STYLES = {
    "wall": "grey70",
    "bookshelf": "dark_orange3",
    "desk": "wheat4",
    "table": "wheat4",
    "chairs": "grey42",
    "chair": "grey42",
    "bed": "plum4",
    "sofa": "steel_blue",
    "tv": "grey35",
    "fridge": "grey85",
    "counter": "grey62",
}


@dataclass
class PlanState:
    """What the plan view draws over the static map (the latest state only)."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    path: list[tuple[float, float]] = field(default_factory=list)
    trail: list[tuple[float, float]] = field(default_factory=list)
    hits: list[tuple[float, float]] = field(default_factory=list)
    target: str | None = None


class PlanView(Widget):
    """An ASCII (Unicode) map scaled to the pane: furniture, waypoints, robot, path, trail, lidar."""

    DEFAULT_CSS = """
    PlanView { height: 1fr; min-height: 10; }
    """

    def __init__(self, world: World, *, show_lidar: bool = False, **kwargs) -> None:
        super().__init__(**kwargs)
        self.world = world
        self.state = PlanState(world.spawn.x, world.spawn.y, world.spawn.yaw)
        self.show_lidar = show_lidar
        self._base: list[list[tuple[str, str]]] | None = None
        self._base_size = (0, 0)
        self._rows: list[list[tuple[str, str]]] = []
        self._strips: dict[int, Strip] = {}
        self.redraws = 0

    def set_world(self, world: World) -> None:
        self.world = world
        self._base = None
        self._rows = []
        self.state = PlanState(world.spawn.x, world.spawn.y, world.spawn.yaw)
        self.refresh()

    # ---- geometry --------------------------------------------------------
    MARGIN = 0.2  # m around the bounds, so the outer walls show

    def _extent(self) -> tuple[float, float, float, float]:
        w, m = self.world, self.MARGIN
        return w.x_min - m, w.x_max + m, w.y_min - m, w.y_max + m

    def _scale(self, width: int, height: int) -> tuple[float, float, float, float]:
        """Metres per column and per row (a cell is about twice as tall as wide), and the offsets."""
        x0, x1, y0, y1 = self._extent()
        per_col = max((x1 - x0) / max(width, 1), (y1 - y0) / (2 * max(height, 1)))
        per_row = 2 * per_col
        used_w, used_h = (x1 - x0) / per_col, (y1 - y0) / per_row
        return per_col, per_row, (width - used_w) / 2, (height - used_h) / 2

    def to_cell(self, x: float, y: float, width: int, height: int) -> tuple[int, int]:
        per_col, per_row, off_c, off_r = self._scale(width, height)
        x0, _, _, y1 = self._extent()
        col = int(off_c + (x - x0) / per_col)
        row = int(off_r + (y1 - y) / per_row)
        return row, col

    def _build_base(self, width: int, height: int) -> list[list[tuple[str, str]]]:
        grid = [[(" ", "") for _ in range(width)] for _ in range(height)]
        per_col, per_row, off_c, off_r = self._scale(width, height)
        w = self.world
        x0, x1, y0, y1 = self._extent()
        for r in range(height):
            y = y1 - (r - off_r + 0.5) * per_row
            for c in range(width):
                x = x0 + (c - off_c + 0.5) * per_col
                if not (x0 <= x <= x1 and y0 <= y <= y1):
                    continue
                for box in w.boxes:
                    # Walls are thin: grow them by half a cell so they never fall between cells.
                    grow = max(per_col, per_row) / 2 if box.kind == "wall" else min(per_col, per_row) / 2.5
                    if box.contains(x, y, margin=grow):
                        grid[r][c] = (KIND_CHARS.get(box.kind, "▒"), KIND_STYLES.get(box.kind, "grey50"))
                        break
                else:
                    if w.x_min <= x <= w.x_max and w.y_min <= y <= w.y_max:
                        grid[r][c] = ("·", "grey23")
        for wp in w.waypoints:
            r, c = self.to_cell(wp.pose.x, wp.pose.y, width, height)
            if 0 <= r < height and 0 <= c < width:
                grid[r][c] = ("◆", "bold cyan")
                label = wp.id
                start = c + 1 if c + 1 + len(label) < width else max(0, c - len(label))
                for i, ch in enumerate(label):
                    cc = start + i
                    if 0 <= cc < width and grid[r][cc][0] in (" ", "·"):
                        grid[r][cc] = (ch, "cyan")
        return grid

    def _compose_grid(self, width: int, height: int) -> list[list[tuple[str, str]]]:
        if self._base is None or self._base_size != (width, height):
            self._base = self._build_base(width, height)
            self._base_size = (width, height)
        grid = [row[:] for row in self._base]
        s = self.state

        def put(x: float, y: float, ch: str, style: str, over_furniture: bool = False) -> None:
            r, c = self.to_cell(x, y, width, height)
            if 0 <= r < height and 0 <= c < width and (over_furniture or grid[r][c][0] in (" ", "·", "•", "∙")):
                grid[r][c] = (ch, style)

        for x, y in s.trail[-400:]:
            put(x, y, "∙", "grey50")
        for x, y in s.path[::2]:
            put(x, y, "•", "green")
        if self.show_lidar:
            for x, y in s.hits:
                put(x, y, "+", "red", over_furniture=True)
        sector = int(((s.yaw % (2 * math.pi)) + math.pi / 8) // (math.pi / 4)) % 8
        put(s.x, s.y, ARROWS[sector], "bold black on yellow", over_furniture=True)
        return grid

    def update_state(self, state: PlanState) -> None:
        """Show this state at the next repaint (older states are simply replaced).

        Only the rows that changed are refreshed: the robot moves across a row
        or two per frame, so the terminal redraws a few lines, not the map.
        """
        self.state = state
        width, height = self.size.width, self.size.height
        if width <= 0 or height <= 0:
            return
        grid = self._compose_grid(width, height)
        old = self._rows
        if len(old) != height or (old and len(old[0]) != width):
            self._rows = grid
            self._strips = {}
            self.refresh()
        else:
            for r, row in enumerate(grid):
                if row != old[r]:
                    self._strips.pop(r, None)
                    self.refresh(Region(0, r, width, 1))
            self._rows = grid
        self.redraws += 1

    def render_line(self, y: int) -> Strip:
        width, height = self.size.width, self.size.height
        if len(self._rows) != height or not self._rows or len(self._rows[0]) != width:
            self._rows = self._compose_grid(width, height) if width > 0 and height > 0 else []
            self._strips = {}
        if y >= len(self._rows):
            return Strip.blank(width)
        strip = self._strips.get(y)
        if strip is None:
            segments, run, run_style = [], [], None
            for ch, style in self._rows[y]:
                if style != run_style and run:
                    segments.append(Segment("".join(run), _style(run_style)))
                    run = []
                run_style = style
                run.append(ch)
            if run:
                segments.append(Segment("".join(run), _style(run_style)))
            strip = self._strips[y] = Strip(segments, width)
        return strip


@functools.cache
def _style(name: str | None) -> Style | None:
    return Style.parse(name) if name else None
