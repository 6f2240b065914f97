"""The front views of both renderers side by side, per world: ``docs/renderers_<world>.png``.

``python -m bench.look [--out docs]`` draws, for each world, two poses (the first two of
:data:`bench.render.QUALITY_POSES`) with PyBullet's EGL plugin on the left and moderngl on the right,
at 640x480 shown at three quarters, under a caption naming each. Run it again when the look changes (a
new ``BAKE_VERSION``), so the images in the docs are the renderer's own.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from bench.render import QUALITY_POSES, SIZE

RENDERERS = (("pybullet-egl", "PyBullet EGL plugin (before)"), ("moderngl", "moderngl, light baked once (now)"))
GAP, CAPTION = 8, 26  # px: between the frames, and the caption row above them


def sheet(world: str, poses: list[tuple[float, float, float]]) -> object:
    """One world's image: a row per pose, a column per renderer, each frame at three quarters of its size."""
    from PIL import Image, ImageDraw

    from core.stimuli.render import FrontCamera, _font
    from core.world import load_world

    w, h = SIZE[0] * 3 // 4, SIZE[1] * 3 // 4
    out = Image.new("RGB", (2 * w + 3 * GAP, CAPTION + len(poses) * (h + GAP)), (255, 255, 255))
    draw = ImageDraw.Draw(out)
    for col, (renderer, caption) in enumerate(RENDERERS):
        camera = FrontCamera(load_world(world), *SIZE, renderer)
        try:
            if camera.renderer != renderer:
                raise SystemExit(f"{renderer} does not start here ({camera.render_notice})")
            x = GAP + col * (w + GAP)
            draw.text((x, 6), caption, fill=(20, 20, 20), font=_font(14))
            for row, pose in enumerate(poses):
                frame = Image.fromarray(np.ascontiguousarray(camera.render(*pose)))
                out.paste(frame.resize((w, h), Image.Resampling.LANCZOS), (x, CAPTION + row * (h + GAP)))
        finally:
            camera.close()
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.look", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs"), help="the folder of the images (docs)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for world, poses in QUALITY_POSES.items():
        path = args.out / f"renderers_{world}.png"
        sheet(world, poses[:2]).save(path, optimize=True)
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
