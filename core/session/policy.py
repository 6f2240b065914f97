"""The frame policy: which explanation frame a session starts in, and how it was chosen."""

from __future__ import annotations

import random

from core.language.types import Frame

DRAW_WORDS = ("draw", "random", "counterbalance")  # a frame drawn from the seed instead of named


class FramePolicy:
    """How the frame is chosen: fixed (switchable any time), drawn from a seed, or scheduled by a scenario."""

    def __init__(self, frame: Frame | str = Frame.INTENTIONAL, seed: int = 0) -> None:
        if isinstance(frame, str) and frame.strip().lower() in DRAW_WORDS:
            # Counterbalancing: seeds 3k, 3k+1, 3k+2 get the three frames in an order
            # drawn from k, so any run of consecutive seeds is balanced within one.
            order = random.Random(f"frames-block-{seed // 3}").sample(list(Frame), 3)
            self.initial = order[seed % 3]
            self.mode = "drawn"
        else:
            self.initial = Frame.parse(frame) if isinstance(frame, str) else frame
            self.mode = "fixed"
