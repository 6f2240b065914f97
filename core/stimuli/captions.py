"""Subtitles burned into video frames, for survey tools that cannot load a VTT track.

The cues are the export's own (:func:`core.stimuli.subtitles.cues`, the same that go into the SRT
and VTT files), so a burned-in item says exactly what its subtitle files say, at the same times.
Each distinct set of cues on screen is drawn once (a white text block on a translucent dark
band at the bottom) and blended into every frame that shows it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

Cue = tuple[float, float, str]
MAX_LINES = 5  # lines on screen at most; a longer caption ends with an ellipsis


def _font(size: int) -> Any:
    from core.stimuli.render import _font as render_font

    return render_font(size)


def wrap(text: str, font: Any, width: float) -> list[str]:
    """``text`` broken into lines no wider than ``width`` pixels in ``font`` (a long word stands alone)."""
    lines: list[str] = []
    for paragraph in text.split("\n"):
        line = ""
        for word in paragraph.split():
            trial = f"{line} {word}".strip()
            if line and font.getlength(trial) > width:
                lines.append(line)
                line = word
            else:
                line = trial
        if line:
            lines.append(line)
    return lines


class Captions:
    """The cues of one video (in video seconds), drawn onto its frames with :meth:`burn`."""

    def __init__(self, cue_list: Sequence[Cue], size: Sequence[int]) -> None:
        self.cues = list(cue_list)
        self.width, self.height = int(size[0]), int(size[1])
        self.font = _font(max(10, min(22, self.height // 26)))
        self._cache: dict[tuple[int, ...], tuple[int, np.ndarray, np.ndarray] | None] = {}

    def active(self, t: float) -> tuple[int, ...]:
        """Indexes of the cues on screen at video time ``t``."""
        return tuple(i for i, (a, b, _) in enumerate(self.cues) if a <= t + 1e-9 < b)

    def _band(self, key: tuple[int, ...]) -> tuple[int, np.ndarray, np.ndarray] | None:
        """(top row, RGB, alpha) of the caption band for the cues ``key``, drawn once."""
        if key in self._cache:
            return self._cache[key]
        from PIL import Image, ImageDraw

        margin = max(6, self.width // 40)
        lines: list[str] = []
        for i in key:
            lines += wrap(self.cues[i][2], self.font, self.width - 4 * margin)
        if len(lines) > MAX_LINES:
            lines = [*lines[: MAX_LINES - 1], lines[MAX_LINES - 1] + " …"]
        band = None
        if lines:
            ascent, descent = self.font.getmetrics()
            line_h = ascent + descent + 2
            h = line_h * len(lines) + 2 * margin // 2
            img = Image.new("RGBA", (self.width, h), (0, 0, 0, 0))
            draw = ImageDraw.Draw(img)
            draw.rounded_rectangle([margin, 0, self.width - margin, h - 1], radius=6, fill=(0, 0, 0, 170))
            for n, text in enumerate(lines):
                draw.text((2 * margin, margin // 2 + n * line_h), text, fill=(255, 255, 255, 255), font=self.font)
            rgba = np.asarray(img, dtype=np.float32)
            top = self.height - h - margin
            band = (top, rgba[:, :, :3], rgba[:, :, 3:] / 255.0)
        self._cache[key] = band
        return band

    def burn(self, rgb: np.ndarray, t: float) -> np.ndarray:
        """``rgb`` (H x W x 3 uint8) with the captions of time ``t`` drawn in (the input is not changed)."""
        band = self._band(self.active(t))
        if band is None:
            return rgb
        top, colour, alpha = band
        out = np.array(rgb, copy=True)
        region = out[top : top + len(colour)].astype(np.float32)
        out[top : top + len(colour)] = np.rint(region * (1 - alpha) + colour * alpha).astype(np.uint8)
        return out
