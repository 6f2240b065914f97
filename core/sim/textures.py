"""Material textures, drawn from a seed: book spines, wood, planks, tiles, plaster, fabric, appliances.

Each material of ``worlds/textures/materials.toml`` names a pattern, a seed, a base colour and the size of
one atlas column; :func:`draw` makes its texture (4 columns side by side, see that file) with
numpy and a generator seeded by the material's seed alone, so the same numbers give the same
pixels on any machine. The textures ship as PNGs in ``worlds/textures/``; ``python -m
core.sim.textures`` redraws them (a test checks that the shipped ones are what this draws).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path

import numpy as np

from core.world import WorldError, read_toml

COLUMNS = 4
FRONT_MODES = ("long", "all")


@dataclass(frozen=True)
class Material:
    """How one kind of object looks: the texture's pattern and how its faces map onto the atlas."""

    name: str
    pattern: str
    seed: int
    base: tuple[int, int, int]
    pixels: tuple[int, int]  # one atlas column
    cell: tuple[float, float]  # metres per cell of a face (0: the whole face)
    front: str = "all"  # "long": only the long vertical faces show columns 0-2

    @property
    def texture_file(self) -> Path:
        """The shipped PNG of this material."""
        return textures_dir() / f"{self.name}.png"


def textures_dir() -> Path:
    return Path(str(resources.files("worlds"))) / "textures"


def library_path() -> Path:
    # Beside the textures, not among the world files (each *.toml in worlds/ is a world).
    return textures_dir() / "materials.toml"


@cache
def library() -> dict[str, Material]:
    """The materials of ``worlds/textures/materials.toml`` by name (a WorldError names a bad field)."""
    path = library_path()
    data = read_toml(path, WorldError, "materials file")
    out = {}
    for name, raw in data.items():
        where = f"{path}: [{name}]"
        try:
            pattern = str(raw["pattern"])
            base = tuple(int(v) for v in raw["base"])
            pixels = tuple(int(v) for v in raw["pixels"])
            cell = tuple(float(v) for v in raw["cell"])
            front = str(raw.get("front", "all"))
            seed = int(raw["seed"])
        except (KeyError, TypeError, ValueError) as exc:
            need = "pattern, seed, base [r, g, b], pixels [w, h], cell [w, h]"
            raise WorldError(f"{where}: needs {need} ({exc})") from None
        if pattern not in PATTERNS:
            raise WorldError(f"{where}.pattern: unknown {pattern!r}; choose one of {', '.join(sorted(PATTERNS))}")
        if front not in FRONT_MODES or len(base) != 3 or len(pixels) != 2 or len(cell) != 2 or min(pixels) < 8:
            raise WorldError(f"{where}: front must be long or all, base 3 numbers, pixels 2 (>= 8), cell 2")
        out[name] = Material(name, pattern, seed, base, pixels, cell, front)  # type: ignore[arg-type]
    return out


def material(name: str) -> Material:
    """One material by name; WorldError names the known ones."""
    lib = library()
    if name not in lib:
        raise WorldError(f"unknown material {name!r}: choose one of {', '.join(sorted(lib))} ({library_path()})")
    return lib[name]


@cache
def mean_color(name: str) -> tuple[int, int, int]:
    """The average colour of a material's shipped texture: how the plan view paints that kind."""
    from PIL import Image

    with Image.open(material(name).texture_file) as img:
        rgb = np.asarray(img.convert("RGB"), dtype=float)
    return tuple(round(float(v)) for v in rgb.reshape(-1, 3).mean(axis=0))  # type: ignore[return-value]


# ---------------------------------------------------------------- patterns
# Each pattern draws one column (h x w x 3 float, 0-255) from the generator and the base colour.


def _noise(rng: np.random.Generator, h: int, w: int, scale: float) -> np.ndarray:
    """Smooth value noise: random values on a coarse grid, bilinearly interpolated."""
    gh, gw = max(2, int(h / scale) + 2), max(2, int(w / scale) + 2)
    grid = rng.random((gh, gw))
    ys, xs = np.linspace(0, gh - 1.001, h), np.linspace(0, gw - 1.001, w)
    y0, x0 = ys.astype(int), xs.astype(int)
    fy, fx = (ys - y0)[:, None], (xs - x0)[None, :]
    a, b = grid[y0][:, x0], grid[y0][:, x0 + 1]
    c, d = grid[y0 + 1][:, x0], grid[y0 + 1][:, x0 + 1]
    return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy


def _tone(base: np.ndarray, factor: np.ndarray | float) -> np.ndarray:
    return np.asarray(base, dtype=float) * np.asarray(factor)[..., None]


def _wood(rng: np.random.Generator, h: int, w: int, base: np.ndarray, vertical: bool = False) -> np.ndarray:
    """Grain: long stretched noise along one axis with fine streaks."""
    along, across = (h, w) if vertical else (w, h)
    n = _noise(rng, across, max(4, along // 8), 3.0)
    n = np.repeat(n, 8, axis=1)[:, :along] if n.shape[1] * 8 >= along else n
    streak = rng.random((across, 1)) * 0.08
    grain = 0.86 + 0.22 * n + streak
    img = _tone(base, grain)
    return img.transpose(1, 0, 2) if vertical else img


def pattern_wood(rng: np.random.Generator, h: int, w: int, base: np.ndarray, col: int) -> np.ndarray:
    return _wood(rng, h, w, base)


def pattern_books(rng: np.random.Generator, h: int, w: int, base: np.ndarray, col: int) -> np.ndarray:
    """A bookcase section: a wooden frame, five shelf boards and rows of spines of varied size and colour."""
    img = _wood(rng, h, w, base)
    if col == COLUMNS - 1:
        return img  # the ends and the top: plain wood
    palette = np.array(
        [
            [150, 40, 36],
            [40, 62, 120],
            [38, 100, 64],
            [196, 150, 60],
            [226, 214, 186],
            [96, 46, 90],
            [30, 30, 34],
            [180, 88, 40],
            [70, 120, 150],
            [160, 150, 120],
        ],
        dtype=float,
    )
    frame, board, rows = max(2, w // 24), max(3, h // 60), 5
    inner_h = h - board
    row_h = inner_h / rows
    img[:, frame : w - frame] *= 0.45  # the shadowed back of the case
    for r in range(rows):
        top = int(board + r * row_h)
        bottom = int(board + (r + 1) * row_h) - board
        img[bottom : bottom + board, :] = _tone(base, 1.1)  # the shelf board
        x = frame + int(rng.integers(0, 4))
        while x < w - frame - 3:
            bw = int(rng.integers(max(3, w // 40), max(5, w // 12)))
            if rng.random() < 0.06:  # a gap, a leaning space
                x += bw
                continue
            bh = int((bottom - top) * rng.uniform(0.7, 0.97))
            colour = palette[int(rng.integers(len(palette)))] * rng.uniform(0.75, 1.1)
            x1 = min(x + bw, w - frame)
            img[bottom - bh : bottom, x:x1] = colour
            img[bottom - bh : bottom, x1 - 1 : x1] = colour * 0.55  # the gap between spines
            if bh > 12 and rng.random() < 0.7:  # a title band
                band = bottom - bh + int(bh * rng.uniform(0.15, 0.35))
                img[band : band + max(2, bh // 10), x + 1 : x1 - 1] = np.clip(colour * 0.4 + 150, 0, 255)
            x = x1
    img[:board, :] = _tone(base, 1.05)
    img[:, :frame] = _tone(base, 0.95)
    img[:, w - frame :] = _tone(base, 0.95)
    return img


def pattern_cabinet(rng: np.random.Generator, h: int, w: int, base: np.ndarray, col: int) -> np.ndarray:
    """Cabinet doors: a panel with a recessed border and a handle."""
    img = _wood(rng, h, w, base, vertical=True) if base.mean() < 180 else _plain(rng, h, w, base)
    if col == COLUMNS - 1:
        return img
    m = max(2, w // 16)
    img[m : h - m, m : m + 1] *= 0.7
    img[m : h - m, w - m - 1 : w - m] *= 1.15
    img[m : m + 1, m : w - m] *= 0.7
    img[h - m - 1 : h - m, m : w - m] *= 1.15
    hx = w - 3 * m if col % 2 else 2 * m
    img[h // 3 : h // 3 + max(4, h // 10), hx : hx + max(2, w // 30)] = (60, 60, 64)
    return img


def _plain(rng: np.random.Generator, h: int, w: int, base: np.ndarray) -> np.ndarray:
    return _tone(base, 0.96 + 0.06 * _noise(rng, h, w, 6.0) + 0.03 * rng.random((h, w)))


def pattern_plaster(rng: np.random.Generator, h: int, w: int, base: np.ndarray, col: int) -> np.ndarray:
    """Painted plaster with a skirting board along the bottom."""
    img = _plain(rng, h, w, base)
    if col < COLUMNS - 1:
        skirt = max(3, h // 14)
        img[h - skirt :, :] = _tone(base, 0.62)
        img[h - skirt : h - skirt + 1, :] = _tone(base, 0.5)
    return img


def pattern_fabric(rng: np.random.Generator, h: int, w: int, base: np.ndarray, col: int) -> np.ndarray:
    """A woven cloth: a fine cross-hatch over soft folds, with seams between cushions."""
    yy, xx = np.mgrid[0:h, 0:w]
    weave = 0.94 + 0.06 * (((yy // 2) + (xx // 2)) % 2)
    img = _tone(base, weave * (0.88 + 0.18 * _noise(rng, h, w, 10.0)))
    if col < COLUMNS - 1:
        img[:, :1] *= 0.7
        img[:, w - 1 :] *= 0.7
        img[h // 3 : h // 3 + 1, :] *= 0.82
    return img


def pattern_bedding(rng: np.random.Generator, h: int, w: int, base: np.ndarray, col: int) -> np.ndarray:
    """A duvet: soft folds and a quilted line; the top column shows pillows at one end."""
    img = _tone(base, 0.84 + 0.22 * _noise(rng, h, w, 14.0))
    img[h // 2 : h // 2 + 1, :] *= 0.85
    if col == COLUMNS - 1:
        img[: h // 5, w // 10 : w // 2 - 2] = _tone(np.array([246, 244, 238]), 1.0)
        img[: h // 5, w // 2 + 2 : w - w // 10] = _tone(np.array([246, 244, 238]), 1.0)
    return img


def pattern_appliance(rng: np.random.Generator, h: int, w: int, base: np.ndarray, col: int) -> np.ndarray:
    """Enamelled metal: faint vertical brushing, a door gap and a long handle."""
    streaks = 0.95 + 0.05 * np.repeat(rng.random((1, w)), h, axis=0)
    img = _tone(base, streaks)
    if col < COLUMNS - 1:
        gap = int(h * 0.38)
        img[gap : gap + 2, :] *= 0.55
        hx = int(w * 0.82)
        img[int(h * 0.12) : int(h * 0.3), hx : hx + 3] = (90, 92, 96)
        img[int(h * 0.45) : int(h * 0.7), hx : hx + 3] = (90, 92, 96)
    return img


def pattern_screen(rng: np.random.Generator, h: int, w: int, base: np.ndarray, col: int) -> np.ndarray:
    """A screen in a bezel: a dark glossy panel with a faint reflection."""
    img = _tone(base, 1.0 + 0.05 * rng.random((h, w)))
    if col < COLUMNS - 1:
        m = max(3, w // 16)
        yy, xx = np.mgrid[0 : h - 2 * m, 0 : w - 2 * m]
        glow = 0.25 + 0.35 * (xx + yy) / (w + h)
        img[m : h - m, m : w - m] = np.stack([30 + 40 * glow, 40 + 60 * glow, 60 + 90 * glow], axis=-1)
    return img


def pattern_planks(rng: np.random.Generator, h: int, w: int, base: np.ndarray, col: int) -> np.ndarray:
    """Floorboards: four boards per cell, each its own tone, with dark seams and staggered ends."""
    img = np.empty((h, w, 3))
    boards = 4
    bh = h / boards
    for b in range(boards):
        y0, y1 = int(b * bh), int((b + 1) * bh)
        strip = _wood(rng, y1 - y0, w, base * rng.uniform(0.82, 1.12))
        img[y0:y1] = strip
        img[y1 - 1 : y1] *= 0.55
        cut = int(rng.integers(w // 4, 3 * w // 4))
        img[y0:y1, cut : cut + 1] *= 0.6
    return img


def pattern_tiles(rng: np.random.Generator, h: int, w: int, base: np.ndarray, col: int) -> np.ndarray:
    """Square floor tiles, two by two per cell, each slightly its own shade, with grout lines."""
    img = np.empty((h, w, 3))
    n = 2
    for i in range(n):
        for j in range(n):
            y0, y1, x0, x1 = i * h // n, (i + 1) * h // n, j * w // n, (j + 1) * w // n
            img[y0:y1, x0:x1] = _plain(rng, y1 - y0, x1 - x0, base * rng.uniform(0.93, 1.05))
            img[y0 : y0 + 2, x0:x1] = _tone(base, 0.7)
            img[y0:y1, x0 : x0 + 2] = _tone(base, 0.7)
    return img


PATTERNS: dict[str, Callable[[np.random.Generator, int, int, np.ndarray, int], np.ndarray]] = {
    "books": pattern_books,
    "wood": pattern_wood,
    "cabinet": pattern_cabinet,
    "plaster": pattern_plaster,
    "fabric": pattern_fabric,
    "bedding": pattern_bedding,
    "appliance": pattern_appliance,
    "screen": pattern_screen,
    "planks": pattern_planks,
    "tiles": pattern_tiles,
}


def draw(mat: Material) -> np.ndarray:
    """The texture of ``mat``: H x (4 W) x 3 uint8, a function of its numbers alone."""
    rng = np.random.default_rng(mat.seed)
    w, h = mat.pixels
    base = np.asarray(mat.base, dtype=float)
    cols = [PATTERNS[mat.pattern](rng, h, w, base, c) for c in range(COLUMNS)]
    return np.clip(np.rint(np.concatenate(cols, axis=1)), 0, 255).astype(np.uint8)


def write_all(folder: Path | None = None) -> list[Path]:
    """Draw every material of the library into ``folder`` (default: the shipped textures folder)."""
    from PIL import Image

    folder = folder or textures_dir()
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for mat in library().values():
        path = folder / f"{mat.name}.png"
        Image.fromarray(draw(mat), "RGB").save(path, optimize=True)
        paths.append(path)
    return paths


if __name__ == "__main__":
    for written in write_all(Path(sys.argv[1]) if len(sys.argv) > 1 else None):
        print(written)
