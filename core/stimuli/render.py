"""Video frames of a recorded session: the plan view (top-down map) and the front camera.

The plan view is drawn with Pillow from the world file (walls, furniture, labelled waypoints)
or, for a world that is not shipped, from the recorded ``/map``; each frame adds the plan, the
trail so far and the robot with its heading. The front view is the PyBullet camera of
:meth:`core.sim.simulator.Simulator.camera_image`, rendered with the robot placed at the recorded pose.
Videos are H.264 (libx264, yuv420p) written with PyAV.

TinyRenderer is the cost: 17 ms a frame at 320x240 and 67 ms at 640x480 on an idle core of
the 2-core development machine (35 and 145 ms when it is loaded), against ~10 ms to draw and
encode a plan-view frame. So the export renders the front view at half the video size and
upscales it with swscale (bilinear; the flat-shaded scene loses little), in worker processes
(:func:`serve_front`) while the main process draws and encodes.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from fractions import Fraction
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from core.world import World

Color = tuple[int, int, int]

FLOOR: Color = (246, 244, 238)
OUTSIDE: Color = (205, 205, 200)
WALL: Color = (72, 72, 78)
PLAN: Color = (40, 110, 220)
TRAIL: Color = (235, 120, 20)
ROBOT: Color = (200, 30, 40)
TARGET: Color = (20, 150, 70)
LABEL: Color = (40, 40, 40)
WAYPOINT: Color = (120, 120, 120)
ROBOT_RADIUS = 0.17  # m: about the Waffle's footprint (0.281 x 0.306 m)
STILL_EPS = 1e-4  # m and rad: the front camera's pose grid; poses in one cell share an image


def yuv_size(size: Sequence[int]) -> tuple[int, int]:
    """``size`` checked for yuv420p (both sides even, at least 16 px)."""
    w, h = int(size[0]), int(size[1])
    if w < 16 or h < 16 or w % 2 or h % 2:
        raise ValueError(f"video size must be even and at least 16x16 (yuv420p), got {w}x{h}")
    return w, h


# x264's instruction sets up to AVX2, as x264 names them, after the /proc/cpuinfo flag of each.
_X264_UP_TO_AVX2 = (
    ("sse", "MMX2"),
    ("sse", "SSE"),
    ("sse2", "SSE2"),
    ("ssse3", "SSSE3"),
    ("sse4_1", "SSE4"),
    ("sse4_2", "SSE4.2"),
    ("abm", "LZCNT"),
    ("avx", "AVX"),
    ("fma", "FMA3"),
    ("bmi1", "BMI1"),
    ("bmi2", "BMI2"),
    ("avx2", "AVX2"),
)


def x264_asm(cpuinfo: str | None = None) -> str | None:
    """The ``asm`` x264 parameter that keeps its output deterministic on this CPU, or None for
    x264's own choice.

    On a CPU with AVX-512, x264 (the build PyAV ships) uses AVX-512 code whose output varies
    from one encode to the next: on the development machine (a Xeon with AVX-512 under a
    hypervisor) the same frames encoded 20 to 25 times in one process gave 2 to 4 different
    files, and 4 of 5 test exports had a video that a second export of the same recording did
    not reproduce (2 of them in decoded frames, not only bytes). Capped at AVX2, 100 encodes
    gave one file, the one the AVX-512 code gives most of the time, and 5 of 5 exports matched.
    Elsewhere x264 chooses.
    """
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            return None
    line = next((ln for ln in cpuinfo.splitlines() if ln.split(":")[0].strip() == "flags"), "")
    flags = set(line.partition(":")[2].split())
    if "avx512f" not in flags:
        return None
    return ",".join([name for flag, name in _X264_UP_TO_AVX2 if flag in flags] + ["Cache64"])


_x264_asm = cache(x264_asm)  # this machine's, read once


class VideoWriter:
    """An H.264 (libx264, yuv420p) MP4 written one RGB frame at a time.

    Frames of another size than the video's are scaled by swscale (bilinear). ``threads=1``
    keeps the encoder on one core (the other renders the other view) and, with
    :func:`x264_asm`, its output deterministic.
    """

    def __init__(
        self,
        path: str | Path,
        fps: int,
        size: Sequence[int],
        *,
        crf: int = 20,
        preset: str = "veryfast",
        threads: int = 1,
    ) -> None:
        import av

        self.path = Path(path)
        self.fps = int(fps)
        self.width, self.height = yuv_size(size)
        # faststart puts the index first: online studies stream the stimuli.
        self._container = av.open(str(self.path), mode="w", options={"movflags": "+faststart"})
        options = {"crf": str(crf), "preset": preset, "threads": str(threads)}
        asm = _x264_asm()
        if asm:
            options["x264-params"] = f"asm={asm}"
        stream = self._container.add_stream("libx264", rate=self.fps, options=options)
        stream.width, stream.height = self.width, self.height
        stream.pix_fmt = "yuv420p"
        stream.codec_context.time_base = Fraction(1, self.fps)
        self._stream = stream
        self.frames = 0
        self.encode_s = 0.0

    def write(self, rgb: np.ndarray) -> None:
        """Append one frame (H x W x 3 uint8)."""
        import av

        t0 = time.perf_counter()
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        frame = frame.reformat(width=self.width, height=self.height, format="yuv420p", interpolation="BILINEAR")
        frame.pts = self.frames
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1
        self.encode_s += time.perf_counter() - t0

    def close(self) -> int:
        """Flush the encoder and close the file; returns the number of frames written."""
        if self._container is not None:
            for packet in self._stream.encode(None):
                self._container.mux(packet)
            self._container.close()
            self._container = None
        return self.frames

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@cache
def _font(size: int) -> Any:
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError):  # a Pillow without FreeType: the fixed bitmap font
        return ImageFont.load_default()


class PlanRenderer:
    """Top-down frames of one world: a static background drawn once, then plan, trail and robot per frame."""

    def __init__(
        self,
        size: Sequence[int],
        world: World | None = None,
        occupancy: Any = None,
        extent: tuple[float, float, float, float] | None = None,
        labels: bool = True,
    ) -> None:
        """Draw the background from ``world``, else from ``occupancy`` (a nav_msgs/OccupancyGrid).

        ``extent`` (x_min, x_max, y_min, y_max, metres) is used when neither is given.
        """
        from PIL import Image, ImageDraw

        self.width, self.height = int(size[0]), int(size[1])
        if world is not None:
            pad = 0.4
            x0, x1, y0, y1 = world.x_min - pad, world.x_max + pad, world.y_min - pad, world.y_max + pad
        elif occupancy is not None:
            info = occupancy.info
            ox, oy, res = info.origin.position.x, info.origin.position.y, info.resolution
            x0, x1, y0, y1 = ox, ox + info.width * res, oy, oy + info.height * res
        elif extent is not None:
            x0, x1, y0, y1 = extent
        else:
            x0, x1, y0, y1 = -5.0, 5.0, -5.0, 5.0
        margin = 8
        self.scale = min(
            (self.width - 2 * margin) / max(x1 - x0, 1e-6), (self.height - 2 * margin) / max(y1 - y0, 1e-6)
        )
        # Centre the map in the frame.
        self._ox = (self.width - (x1 - x0) * self.scale) / 2 - x0 * self.scale
        self._oy = (self.height - (y1 - y0) * self.scale) / 2 + y1 * self.scale
        img = Image.new("RGB", (self.width, self.height), OUTSIDE)
        draw = ImageDraw.Draw(img)
        if world is not None:
            self._draw_world(draw, world, labels)
        elif occupancy is not None:
            img = self._draw_grid(img, occupancy)
        else:
            draw.rectangle([self.px(x0, y1), self.px(x1, y0)], fill=FLOOR)
        self.background = img
        self.world = world

    def px(self, x: float, y: float) -> tuple[float, float]:
        """Map metres (x east, y north) to pixel coordinates."""
        return self._ox + x * self.scale, self._oy - y * self.scale

    def _draw_world(self, draw: Any, world: World, labels: bool) -> None:
        draw.rectangle([self.px(world.x_min, world.y_max), self.px(world.x_max, world.y_min)], fill=FLOOR)
        for box in world.boxes:
            corners = [self.px(x, y) for x, y in box.corners()]
            if box.kind == "wall":
                draw.polygon(corners, fill=WALL)
            else:
                fill = tuple(int(255 * c) for c in box.color)
                edge = tuple(int(0.6 * c) for c in fill)
                draw.polygon(corners, fill=fill, outline=edge)
        if not labels:
            return
        font = _font(max(9, min(14, int(self.height / 40))))
        r = max(2.0, 0.08 * self.scale)
        for wp in world.waypoints:
            x, y = self.px(wp.pose.x, wp.pose.y)
            draw.ellipse([x - r, y - r, x + r, y + r], outline=WAYPOINT, width=1)
            draw.text((x + r + 2, y), wp.name, fill=LABEL, font=font, anchor="lm")

    def _draw_grid(self, img: Any, grid: Any) -> Any:
        from PIL import Image

        info = grid.info
        data = np.asarray(grid.data, dtype=np.int8).reshape(info.height, info.width)
        rgb = np.empty((*data.shape, 3), dtype=np.uint8)
        rgb[:] = FLOOR
        rgb[data >= 65] = WALL
        rgb[data < 0] = OUTSIDE
        # Row 0 of the grid is the lowest y: flip it so north is up.
        tile = Image.fromarray(rgb[::-1].copy(), "RGB")
        x0, y1 = self.px(info.origin.position.x, info.origin.position.y + info.height * info.resolution)
        w = max(1, round(info.width * info.resolution * self.scale))
        h = max(1, round(info.height * info.resolution * self.scale))
        img.paste(tile.resize((w, h), Image.Resampling.NEAREST), (round(x0), round(y1)))
        return img

    def base(self, plan: Sequence[tuple[float, float]] = (), target: tuple[float, float] | None = None) -> Any:
        """The background with a plan and a target drawn on it (a new image)."""
        from PIL import ImageDraw

        img = self.background.copy()
        draw = ImageDraw.Draw(img)
        if len(plan) >= 2:
            draw.line([self.px(x, y) for x, y in plan], fill=PLAN, width=2, joint="curve")
        if target is not None:
            x, y = self.px(*target)
            r = max(4.0, 0.18 * self.scale)
            draw.ellipse([x - r, y - r, x + r, y + r], outline=TARGET, width=3)
        return img

    def trail(self, img: Any, points: Sequence[tuple[float, float]]) -> None:
        """Draw (part of) the trail onto ``img`` in place."""
        from PIL import ImageDraw

        if len(points) >= 2:
            ImageDraw.Draw(img).line([self.px(x, y) for x, y in points], fill=TRAIL, width=3, joint="curve")

    def robot(self, img: Any, x: float, y: float, yaw: float, color: Color = ROBOT) -> None:
        """Draw the robot (a disc with a heading line) onto ``img`` in place."""
        from PIL import ImageDraw

        draw = ImageDraw.Draw(img)
        cx, cy = self.px(x, y)
        r = max(4.0, ROBOT_RADIUS * self.scale)
        draw.ellipse([cx - r, cy - r, cx + r, cy + r], fill=color, outline=(255, 255, 255), width=1)
        hx, hy = cx + 1.6 * r * math.cos(yaw), cy - 1.6 * r * math.sin(yaw)
        draw.line([(cx, cy), (hx, hy)], fill=(255, 255, 255), width=max(2, int(r / 3)))

    def caption(self, img: Any, text: str) -> None:
        """A one-line caption at the top left (for the trajectory figure, not the stimuli)."""
        from PIL import ImageDraw

        draw = ImageDraw.Draw(img)
        font = _font(max(10, min(16, int(self.height / 32))))
        box = draw.textbbox((8, 6), text, font=font)
        draw.rectangle([box[0] - 4, box[1] - 3, box[2] + 4, box[3] + 3], fill=(255, 255, 255))
        draw.text((8, 6), text, fill=LABEL, font=font)


class FrontCamera:
    """The robot's front camera in ``world``, rendered at any pose (its own PyBullet client)."""

    def __init__(self, world: World, width: int, height: int) -> None:
        from core.sim.simulator import Simulator

        self.width, self.height = int(width), int(height)
        self.sim = Simulator(world)
        import pybullet as p

        self._p = p
        pos, _ = p.getBasePositionAndOrientation(self.sim.robot, physicsClientId=self.sim.client)
        self._z = pos[2]  # the height the robot settled at on its wheels
        self._last: tuple[int, int, int] | None = None  # the grid pose of self._image
        self._image: np.ndarray | None = None
        self.rendered = 0
        self.render_s = 0.0

    def render(self, x: float, y: float, yaw: float) -> np.ndarray:
        """The RGB image (H x W x 3 uint8) the camera sees with the robot at (x, y, yaw).

        The pose is rounded to a grid of STILL_EPS first, so that the image is a function of
        the pose alone: a robot standing still (its pose jitters by less than that) reuses
        the last image without a render, and the same pose gives the same image whatever was
        rendered before it (render workers that split the frames make the same video).
        """
        key = (round(x / STILL_EPS), round(y / STILL_EPS), round(yaw / STILL_EPS))
        if self._image is not None and key == self._last:
            return self._image
        p = self._p
        t0 = time.perf_counter()
        qx, qy, qyaw = (k * STILL_EPS for k in key)
        p.resetBasePositionAndOrientation(
            self.sim.robot, [qx, qy, self._z], p.getQuaternionFromEuler([0, 0, qyaw]), physicsClientId=self.sim.client
        )
        self._image = self.sim.camera_image(self.width, self.height)
        self.render_s += time.perf_counter() - t0
        self.rendered += 1
        self._last = key
        return self._image

    def close(self) -> None:
        """Disconnect its PyBullet client."""
        self.sim.close()


def serve_front(argv: Sequence[str]) -> int:
    """The front-view render worker (``python -m core.stimuli.render WORLD WIDTH HEIGHT POSES.npy``).

    Renders each pose of the N x 3 array in ``POSES.npy`` and writes the RGB bytes of each
    image (HEIGHT x WIDTH x 3) to stdout, in order. A separate process and not
    multiprocessing's spawn: spawn re-runs the caller's main script, which breaks callers
    without a ``__main__`` guard.
    """
    import os
    import sys

    from core.world import load_world

    world_ref, width, height, poses_path = argv[0], int(argv[1]), int(argv[2]), argv[3]
    # Frames go to a private copy of stdout; anything a C library prints goes to stderr.
    out = os.fdopen(os.dup(1), "wb", buffering=0)
    os.dup2(2, 1)
    poses = np.load(poses_path)
    camera = FrontCamera(load_world(world_ref), width, height)
    try:
        for x, y, yaw in poses:
            out.write(np.ascontiguousarray(camera.render(float(x), float(y), float(yaw))).tobytes())
    except BrokenPipeError:
        return 1  # the parent stopped reading: nothing more to do
    finally:
        camera.close()
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    import sys

    raise SystemExit(serve_front(sys.argv[1:]))
