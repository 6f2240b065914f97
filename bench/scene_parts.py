"""What each part of moderngl's scene pass costs: the scene's quads drawn with simpler shaders in turn.

``LP_NUM_THREADS=1 python -m bench.scene_parts [world]`` draws the front view of the 56 s export
task (the small house; every 7th of the render benchmark's poses, 640x480; another world is drawn
from the same poses) with the scene pass's own shader and with
variants that drop a texture fetch or change its filter, the variants interleaved six times, and
prints the CPU milliseconds a frame of each (minimum and median of the six). It answers how low the
scene pass could go on this driver, not what a frame costs (``mentalist bench --only render``).
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

VARIANTS = {
    "flat colours (no texture)": "void main() { color = vec4(tint * vec3(uv, 0.5), 1.0); }",
    "albedo only (trilinear)": "void main() { color = vec4(texture(albedo, uv).rgb * tint, 1.0); }",
    "light map only (bilinear)": "void main() { color = vec4(tint * texture(lightmap, light_uv).rgb, 1.0); }",
    "both, albedo at a fixed level (no derivatives)": (
        "void main() { color = vec4(textureLod(albedo, uv, 0.0).rgb * tint * texture(lightmap, light_uv).rgb, 1.0); }"
    ),
}


def _views(world: str) -> list[tuple[np.ndarray, np.ndarray]]:
    from bench.render import SIZE, _poses, _recording
    from core.sim import moderngl_renderer as gl
    from core.sim.simulator import CAMERA_HFOV, camera_eye

    with tempfile.TemporaryDirectory(prefix="mentalist-bench-parts-") as tmp:
        poses = _poses(_recording(Path(tmp), False))[::7]
    w, h = SIZE
    vfov = 2 * math.degrees(math.atan(math.tan(CAMERA_HFOV / 2) * h / w))
    proj = gl.perspective(vfov, w / h, 0.02, 30.0)
    views = []
    for pose in poses:
        eye, target = camera_eye(*pose)
        views.append((gl.look_at(np.asarray(eye), np.asarray(target), np.array([0.0, 0.0, 1.0])), proj))
    return views


def main(argv: list[str] | None = None) -> int:
    import moderngl

    from bench.render import SIZE
    from core.sim import moderngl_renderer as gl
    from core.world import load_world

    args = sys.argv[1:] if argv is None else argv
    world = args[0] if args else "small_house"
    views = _views(world)
    scene = gl.Scene(load_world(world))
    w, h = SIZE
    scene.render(*views[0], w, h)
    ctx = scene.ctx
    drawn = (scene._draw, scene._groups)
    variants: dict[str, tuple[Any, list[Any], int | None]] = {"the scene pass as drawn": (*drawn, None)}
    for name, body in VARIANTS.items():
        variants[name] = (*scene.through(body), None)
    variants["both, albedo LINEAR_MIPMAP_NEAREST"] = (*drawn, moderngl.LINEAR_MIPMAP_NEAREST)
    mipmapped = [t for t, _ in drawn[1] if t.filter[0] == moderngl.LINEAR_MIPMAP_LINEAR]  # not the flat texel
    spent: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(6):
        for name, (program, groups, filter_) in variants.items():
            scene._draw, scene._groups = program, groups
            for texture, _ in groups:
                if texture in mipmapped:
                    texture.filter = (filter_ or moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
            with ctx:
                ctx.finish()
                t0 = time.process_time()
                for view, proj in views:
                    scene._scene_pass(view, proj, w, h)
                    ctx.finish()
                spent[name].append(1000 * (time.process_time() - t0) / len(views))
    for texture in mipmapped:
        texture.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
    scene._draw, scene._groups = drawn
    print(f"{world}, {w}x{h}, {len(views)} frames, CPU ms a frame (min / median of 6)")
    for name, values in spent.items():
        values.sort()
        print(f"  {name:48s} {values[0]:6.2f} / {values[len(values) // 2]:6.2f}")
    scene.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
