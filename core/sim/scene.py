"""A world's static scene for the camera: every face as a textured quad, and a light-map atlas for them.

The quads are the very meshes the PyBullet renderers draw (:mod:`core.sim.meshes`: a face cut into
cells of its material, each cell one column of the material's atlas), placed in the world frame,
so the moderngl renderer (:mod:`core.sim.moderngl_renderer`) shows the same textures at the same
places. A box whose kind has no material, or whose texture is missing, is a flat-coloured box;
so is the floor without one.

:func:`world_edges` gives the boxes' twelve edges (and the floor's four): where a silhouette or a crease
can show, the pixels the renderer's anti-aliasing looks at.

Each quad also gets a tile of its own in a light-map atlas (``LIGHTMAP_DENSITY`` texels a metre),
its corners on the centres of the tile's corner texels: two quads that meet compute the light of
their common edge at the same points, so no seam shows between cells.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core.sim.meshes import box_obj, floor_obj
from core.world import Box, World

LIGHTMAP_DENSITY = 16.0  # texels per metre: a soft shadow's edge spans a few (filtered between them)
ATLAS_WIDTH = 2048
FLOOR_RGB = (0.72, 0.68, 0.6)  # the floor slab's colour where no floor material is set (as core.sim.visuals)
FLAT = ""  # the material name of flat-coloured quads


@dataclass(frozen=True)
class QuadSet:
    """Quads of one material: corners (n, 4, 3) bottom-left, bottom-right, top-right, top-left seen
    from outside; texture coordinates (n, 4, 2); normals (n, 3); tints (n, 3), 0-1 (white on textures)."""

    material: str
    corners: np.ndarray
    uv: np.ndarray
    normals: np.ndarray
    tints: np.ndarray


def _parse_obj(text: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The quads of an OBJ written by core.sim.meshes (4 v, 4 vt and 1 vn per quad, in order)."""
    v, vt, vn = [], [], []
    for line in text.splitlines():
        tag, _, rest = line.partition(" ")
        if tag == "v":
            v.append([float(x) for x in rest.split()])
        elif tag == "vt":
            vt.append([float(x) for x in rest.split()])
        elif tag == "vn":
            vn.append([float(x) for x in rest.split()])
    n = len(vn)
    return np.asarray(v).reshape(n, 4, 3), np.asarray(vt).reshape(n, 4, 2), np.asarray(vn).reshape(n, 3)


def _flat_box(box: Box) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A box's four sides and top in its own frame (centre at the origin), as PyBullet's box shape."""
    hx, hy, hz = box.sx / 2, box.sy / 2, box.sz / 2
    c = np.array(
        [
            [[hx, -hy, -hz], [hx, hy, -hz], [hx, hy, hz], [hx, -hy, hz]],
            [[-hx, hy, -hz], [-hx, -hy, -hz], [-hx, -hy, hz], [-hx, hy, hz]],
            [[hx, hy, -hz], [-hx, hy, -hz], [-hx, hy, hz], [hx, hy, hz]],
            [[-hx, -hy, -hz], [hx, -hy, -hz], [hx, -hy, hz], [-hx, -hy, hz]],
            [[-hx, -hy, hz], [hx, -hy, hz], [hx, hy, hz], [-hx, hy, hz]],
        ]
    )
    normals = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], dtype=float)
    return c, np.zeros((5, 4, 2)), normals


def _placed(box: Box, corners: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corners and normals of a box's quads moved from its frame into the world (yaw, then its centre)."""
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return corners @ rot.T + np.array([box.x, box.y, box.sz / 2]), normals @ rot.T


def _material(world: World, kind: str) -> object | None:
    """The kind's Material if it has one whose texture is shipped, else None (a flat colour)."""
    from core.sim.textures import material

    name = world.material(kind)
    if not name:
        return None
    mat = material(name)
    return mat if mat.texture_file.is_file() else None


def world_quads(world: World, extra: tuple[Box, ...] = ()) -> list[QuadSet]:
    """Every visible face of ``world`` (its floor and boxes, then ``extra`` boxes) by material, in a fixed order."""
    groups: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]] = {}

    def add(name: str, corners: np.ndarray, uv: np.ndarray, normals: np.ndarray, tint: tuple[float, ...]) -> None:
        tints = np.tile(np.asarray(tint, dtype=float), (len(corners), 1))
        groups.setdefault(name, []).append((corners, uv, normals, tints))

    x0, x1, y0, y1 = world.x_min - 1, world.x_max + 1, world.y_min - 1, world.y_max + 1
    floor = _material(world, "floor")
    if floor is not None:
        corners, uv, normals = _parse_obj(floor_obj(x0, x1, y0, y1, floor))  # type: ignore[arg-type]
        add(floor.name, corners, uv, normals, (1.0, 1.0, 1.0))  # type: ignore[attr-defined]
    else:
        corners = np.array([[[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]]])
        add(FLAT, corners, np.zeros((1, 4, 2)), np.array([[0.0, 0.0, 1.0]]), FLOOR_RGB)
    for box in (*world.boxes, *extra):
        mat = _material(world, box.kind)
        if mat is not None:
            corners, uv, normals = _parse_obj(box_obj(box, mat))  # type: ignore[arg-type]
            corners, normals = _placed(box, corners, normals)
            add(mat.name, corners, uv, normals, (1.0, 1.0, 1.0))  # type: ignore[attr-defined]
        else:
            corners, uv, normals = _flat_box(box)
            corners, normals = _placed(box, corners, normals)
            add(FLAT, corners, uv, normals, tuple(box.color))
    out = []
    for name in sorted(groups):
        parts = groups[name]
        out.append(QuadSet(name, *(np.concatenate([p[k] for p in parts]) for k in range(4))))
    return out


def world_edges(world: World, extra: tuple[Box, ...] = ()) -> np.ndarray:
    """The segments (n, 2, 3) along every edge of every box (``extra`` ones too) as drawn, and of the floor.

    A box is as tall as :func:`world_quads` draws it (a textured wall to the display height), so its
    edges are where its faces meet each other and the floor: every geometric edge a frame can show.
    """
    from core.sim.meshes import WALL_DISPLAY_HEIGHT

    x0, x1, y0, y1 = world.x_min - 1, world.x_max + 1, world.y_min - 1, world.y_max + 1
    floor = np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])
    segments = [np.stack([floor, np.roll(floor, -1, axis=0)], axis=1)]
    unit = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (0.0, 1.0)])  # corner k: bits x y z
    pairs = [(a, a | bit) for a in range(8) for bit in (4, 2, 1) if not a & bit]
    for box in (*world.boxes, *extra):
        textured = _material(world, box.kind) is not None
        top = max(box.sz, WALL_DISPLAY_HEIGHT) if box.kind == "wall" and textured else box.sz
        c, s = math.cos(box.yaw), math.sin(box.yaw)
        local = unit * np.array([box.sx, box.sy, top])
        corners = local @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]) + np.array([box.x, box.y, 0.0])
        segments.append(np.stack([corners[[a for a, _ in pairs]], corners[[b for _, b in pairs]]], axis=1))
    return np.concatenate(segments)


@dataclass(frozen=True)
class Atlas:
    """Where each quad's light lives: its tile (x, y, w, h in texels, (n, 4)) in a ``size`` atlas."""

    tiles: np.ndarray
    size: tuple[int, int]

    def uv(self) -> np.ndarray:
        """Each quad's light-map coordinates (n, 4, 2): its corners on the centres of its tile's corner texels."""
        x, y, w, h = (self.tiles[:, k, None].astype(float) for k in range(4))
        u0, u1 = x + 0.5, x + w - 0.5
        v0, v1 = y + 0.5, y + h - 0.5
        us = np.concatenate([u0, u1, u1, u0], axis=1) / self.size[0]
        vs = np.concatenate([v0, v0, v1, v1], axis=1) / self.size[1]
        return np.stack([us, vs], axis=-1)


def pack(corners: np.ndarray, density: float = LIGHTMAP_DENSITY, width: int = ATLAS_WIDTH) -> Atlas:
    """A tile per quad (about ``density`` texels a metre each way, at least 2), packed in shelves."""
    across = np.linalg.norm(corners[:, 1] - corners[:, 0], axis=1)
    up = np.linalg.norm(corners[:, 3] - corners[:, 0], axis=1)
    w = np.clip(np.ceil(across * density).astype(int) + 1, 2, width)
    h = np.clip(np.ceil(up * density).astype(int) + 1, 2, width)
    order = sorted(range(len(w)), key=lambda i: (-h[i], -w[i], i))
    tiles = np.zeros((len(w), 4), dtype=int)
    x = y = shelf = 0
    for i in order:
        if x + w[i] > width:
            x, y, shelf = 0, y + shelf, 0
        tiles[i] = (x, y, w[i], h[i])
        x += w[i]
        shelf = max(shelf, h[i])
    height = max(1, y + shelf)
    return Atlas(tiles, (width, height))


__all__ = ["Atlas", "QuadSet", "pack", "world_edges", "world_quads"]
