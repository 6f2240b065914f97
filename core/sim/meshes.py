"""Textured meshes for the camera: a world box with its material's atlas mapped onto each face.

PyBullet's box shape maps the whole texture onto every face, stretched; a bookcase 2 m long
would show giant books. So each box becomes an OBJ mesh whose faces are cut into cells of the
material's size, each cell mapped to one column of the atlas (see ``worlds/textures/materials.toml``),
the column picked from the box's name so that neighbouring cells differ but the same world
always looks the same. TinyRenderer cannot wrap texture coordinates, so they stay in [0, 1].
The EGL plugin does not take meshes given as vertex lists, so they go through OBJ files,
named by a hash of their text in a temporary folder (shared by processes: same name, same text).
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
import zlib
from pathlib import Path

from core.sim.textures import COLUMNS, Material
from core.world import Box

# m: walls are drawn to ceiling height (the map's walls may be lower: only their footprint counts there)
WALL_DISPLAY_HEIGHT = 2.6

Vec = tuple[float, float, float]


class _Obj:
    """An OBJ text built quad by quad."""

    def __init__(self) -> None:
        self.v: list[str] = []
        self.vt: list[str] = []
        self.vn: list[str] = []
        self.f: list[str] = []

    def quad(self, corners: list[Vec], uv: tuple[float, float, float, float], normal: Vec) -> None:
        """``corners`` bottom-left, bottom-right, top-right, top-left seen from outside; uv = (u0, v0, u1, v1)."""
        base = len(self.v) + 1
        for x, y, z in corners:
            self.v.append(f"v {x:.5f} {y:.5f} {z:.5f}")
        u0, v0, u1, v1 = uv
        for u, v in ((u0, v0), (u1, v0), (u1, v1), (u0, v1)):
            self.vt.append(f"vt {u:.5f} {v:.5f}")
        self.vn.append("vn {:.4f} {:.4f} {:.4f}".format(*normal))
        n = len(self.vn)
        a, b, c, d = (f"{base + k}/{base + k}/{n}" for k in range(4))
        self.f += [f"f {a} {b} {c}", f"f {a} {c} {d}"]

    def text(self) -> str:
        return "\n".join([*self.v, *self.vt, *self.vn, *self.f]) + "\n"


def _column_uv(mat: Material, col: int) -> tuple[float, float, float, float]:
    """The uv rectangle of one atlas column, inset half a texel so that neighbours do not bleed in."""
    w, h = mat.pixels
    du, dv = 0.5 / (w * COLUMNS), 0.5 / h
    return (col / COLUMNS + du, dv, (col + 1) / COLUMNS - du, 1 - dv)


def _cells(length: float, cell: float) -> int:
    return 1 if cell <= 0 else max(1, round(length / cell))


def _pick(key: str, columns: int) -> int:
    return zlib.crc32(key.encode()) % columns


def _face(
    obj: _Obj,
    mat: Material,
    key: str,
    origin: Vec,
    right: Vec,
    up: Vec,
    width: float,
    height: float,
    normal: Vec,
    columns: tuple[int, ...],
) -> None:
    """Tile a face (``origin`` its bottom-left corner seen from outside) with cells of the material."""
    nu, nv = _cells(width, mat.cell[0]), _cells(height, mat.cell[1])
    for i in range(nu):
        for j in range(nv):
            col = columns[_pick(f"{key}/{i}/{j}", len(columns))] if len(columns) > 1 else columns[0]
            a0, a1 = width * i / nu, width * (i + 1) / nu
            b0, b1 = height * j / nv, height * (j + 1) / nv

            def at(a: float, b: float) -> Vec:
                return tuple(origin[k] + right[k] * a + up[k] * b for k in range(3))  # type: ignore[return-value]

            obj.quad([at(a0, b0), at(a1, b0), at(a1, b1), at(a0, b1)], _column_uv(mat, col), normal)


def box_obj(box: Box, mat: Material) -> str:
    """The OBJ text of ``box`` (in its own frame: centre at the origin, before yaw) in material ``mat``."""
    hx, hy = box.sx / 2, box.sy / 2
    z0 = -box.sz / 2
    top = z0 + (max(box.sz, WALL_DISPLAY_HEIGHT) if box.kind == "wall" else box.sz)
    height = top - z0
    fronts, side = (0, 1, 2), (COLUMNS - 1,)
    long_x = box.sx >= box.sy  # the faces at +-y run along x: they are the long ones
    obj = _Obj()
    # (origin, right, normal, width, is_long) of the four vertical faces, seen from outside.
    faces = [
        ((hx, -hy, z0), (0, 1, 0), (1, 0, 0), box.sy, not long_x),  # +x
        ((-hx, hy, z0), (0, -1, 0), (-1, 0, 0), box.sy, not long_x),  # -x
        ((hx, hy, z0), (-1, 0, 0), (0, 1, 0), box.sx, long_x),  # +y
        ((-hx, -hy, z0), (1, 0, 0), (0, -1, 0), box.sx, long_x),  # -y
    ]
    for k, (origin, right, normal, width, is_long) in enumerate(faces):
        columns = fronts if mat.front == "all" or is_long else side
        _face(obj, mat, f"{box.name}/{k}", origin, right, (0, 0, 1), width, height, normal, columns)
    _face(obj, mat, f"{box.name}/top", (-hx, -hy, top), (1, 0, 0), (0, 1, 0), box.sx, box.sy, (0, 0, 1), side)
    return obj.text()


def floor_obj(x0: float, x1: float, y0: float, y1: float, mat: Material) -> str:
    """The OBJ text of a floor over the rectangle, its top at z = 0, in world coordinates."""
    obj = _Obj()
    cw = mat.cell[0] if mat.cell[0] > 0 else 1.0
    ch = mat.cell[1] if mat.cell[1] > 0 else cw
    nx, ny = math.ceil((x1 - x0) / cw), math.ceil((y1 - y0) / ch)
    for i in range(nx):
        for j in range(ny):
            col = _pick(f"floor/{i}/{j}", COLUMNS)
            ax, bx = x0 + i * cw, x0 + (i + 1) * cw
            ay, by = y0 + j * ch, y0 + (j + 1) * ch
            corners: list[Vec] = [(ax, ay, 0.0), (bx, ay, 0.0), (bx, by, 0.0), (ax, by, 0.0)]
            obj.quad(corners, _column_uv(mat, col), (0, 0, 1))
    return obj.text()


def obj_file(text: str) -> Path:
    """``text`` as an OBJ file named by its hash (written once; an atomic rename makes races harmless)."""
    folder = Path(tempfile.gettempdir()) / "mentalist-meshes"
    path = folder / f"{hashlib.sha256(text.encode()).hexdigest()[:24]}.obj"
    if not path.exists():
        folder.mkdir(parents=True, exist_ok=True)
        tmp = folder / f".{path.name}.{os.getpid()}"
        tmp.write_text(text)
        os.replace(tmp, path)
    return path
