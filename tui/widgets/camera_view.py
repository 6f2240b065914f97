"""The robot's front camera in half-block characters (two pixels per cell)."""

from __future__ import annotations

import numpy as np
from rich.color import Color
from rich.segment import Segment
from rich.style import Style
from textual.strip import Strip
from textual.widget import Widget


class CameraView(Widget):
    DEFAULT_CSS = """
    CameraView { height: 14; border: round $accent; }
    """

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.image: np.ndarray | None = None  # H x W x 3 uint8

    def on_mount(self) -> None:
        self.border_title = "Front camera"

    def show(self, image: np.ndarray) -> None:
        self.image = image
        self.refresh()

    def render_line(self, y: int) -> Strip:
        img = self.image
        width = self.size.width
        if img is None or width <= 0:
            return Strip.blank(width)
        h, w, _ = img.shape
        rows = self.size.height * 2
        top = img[min(h - 1, int(2 * y * h / rows))]
        bottom = img[min(h - 1, int((2 * y + 1) * h / rows))]
        cols = (np.arange(width) * w / width).astype(int)
        segments = []
        for c in cols:
            fg = Color.from_rgb(*map(int, top[c]))
            bg = Color.from_rgb(*map(int, bottom[c]))
            segments.append(Segment("▀", Style(color=fg, bgcolor=bg)))
        return Strip(segments, width)
