"""The contact sheet: one frame of each view per task, on one PNG, to check an export at a glance."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

THUMB = (320, 240)


def contact_sheet(rows: Sequence[tuple[str, Any, Any]], path: Path, thumb: Sequence[int] = THUMB) -> Path:
    """Write ``rows`` of (label, plan-view image, front-view image or None) as a grid PNG at ``path``.

    The images are PIL images or H x W x 3 uint8 arrays, scaled to ``thumb``; each row starts
    with its label.
    """
    from PIL import Image, ImageDraw

    from core.stimuli.render import _font

    tw, th = int(thumb[0]), int(thumb[1])
    pad, label_h = 8, 22
    font = _font(14)
    sheet = Image.new("RGB", (2 * tw + 3 * pad, max(1, len(rows)) * (th + label_h + pad) + pad), (250, 250, 248))
    draw = ImageDraw.Draw(sheet)
    for r, (label, plan, front) in enumerate(rows):
        y = pad + r * (th + label_h + pad)
        draw.text((pad, y + 2), label, fill=(30, 30, 30), font=font)
        for c, img in enumerate((plan, front)):
            x = pad + c * (tw + pad)
            if img is None:
                draw.rectangle([x, y + label_h, x + tw - 1, y + label_h + th - 1], outline=(180, 180, 180))
                draw.text((x + tw // 2, y + label_h + th // 2), "no front view", fill=(120, 120, 120), anchor="mm")
                continue
            pil = img if isinstance(img, Image.Image) else Image.fromarray(np.asarray(img, dtype=np.uint8))
            sheet.paste(pil.convert("RGB").resize((tw, th), Image.Resampling.LANCZOS), (x, y + label_h))
    path.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(path)
    return path
