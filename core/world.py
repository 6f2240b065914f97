"""Worlds as data: walls, furniture and semantic waypoints loaded from TOML.

A world file describes what the paper calls S_env: the geometry the simulator
and the costmap are built from, and the labelled places (waypoints) the robot
knows, each with a display name, aliases and a description that the language
layer grounds the user's words in.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any


class WorldError(ValueError):
    """A world file is missing, malformed or inconsistent.

    The message always names the file, the place in it and what to do.
    """


@dataclass(frozen=True)
class Box:
    """An axis-aligned (before yaw) box resting on the floor."""

    name: str
    kind: str
    x: float
    y: float
    sx: float
    sy: float
    sz: float
    yaw: float = 0.0
    color: tuple[float, float, float] = (0.6, 0.5, 0.4)

    def corners(self) -> list[tuple[float, float]]:
        """Footprint corners in the world frame, counter-clockwise."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        hx, hy = self.sx / 2, self.sy / 2
        return [
            (self.x + c * px - s * py, self.y + s * px + c * py)
            for px, py in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))
        ]

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        """Whether the point lies inside the footprint grown by ``margin``."""
        c, s = math.cos(-self.yaw), math.sin(-self.yaw)
        dx, dy = x - self.x, y - self.y
        lx, ly = c * dx - s * dy, s * dx + c * dy
        return abs(lx) <= self.sx / 2 + margin and abs(ly) <= self.sy / 2 + margin


@dataclass(frozen=True)
class Pose2D:
    x: float
    y: float
    yaw: float = 0.0


@dataclass(frozen=True)
class Waypoint:
    """A labelled place: the robot's semantic knowledge of where things are."""

    id: str
    name: str
    aliases: tuple[str, ...]
    description: str
    pose: Pose2D
    # What is found or done here, as short phrases ("pay for books", "watch the football"):
    # common knowledge the semantic layer grounds indirect requests in.
    knowledge: tuple[str, ...] = ()
    # Requests people made that meant this place, as they said them (the world file's [requests]):
    # ranked on like the knowledge, kept apart from it (the model layer's prompt holds the knowledge).
    requests: tuple[str, ...] = ()


@dataclass(frozen=True)
class World:
    name: str
    display_name: str
    description: str
    x_min: float
    x_max: float
    y_min: float
    y_max: float
    spawn: Pose2D
    boxes: tuple[Box, ...]
    waypoints: tuple[Waypoint, ...]
    source: str = ""
    # (kind, material) pairs from the [materials] table; "floor" names the floor's material.
    materials: tuple[tuple[str, str], ...] = ()
    # What visitors ask for that no place here has ("a cup of coffee" in a bookstore): the semantic
    # layer ranks it like a place, and where it fits best the robot does not move.
    unserved: tuple[str, ...] = ()

    @property
    def width(self) -> float:
        return self.x_max - self.x_min

    @property
    def height(self) -> float:
        return self.y_max - self.y_min

    def waypoint(self, waypoint_id: str) -> Waypoint:
        """The waypoint with this id; KeyError names the known ids."""
        for wp in self.waypoints:
            if wp.id == waypoint_id:
                return wp
        known = ", ".join(w.id for w in self.waypoints)
        raise KeyError(f"unknown waypoint {waypoint_id!r} in {self.name}; known: {known}")

    @property
    def waypoint_ids(self) -> tuple[str, ...]:
        return tuple(w.id for w in self.waypoints)

    def material(self, kind: str) -> str | None:
        """The material (a name in ``worlds/textures/materials.toml``) of this kind, or None: flat colour."""
        return dict(self.materials).get(kind)


WALL_THICKNESS = 0.15
WALL_HEIGHT = 1.0


def _worlds_dir() -> Path:
    return Path(str(resources.files("worlds")))


def world_names() -> list[str]:
    """Names of the worlds shipped in ``worlds/``."""
    return sorted(p.stem for p in _worlds_dir().glob("*.toml"))


def load_world(name_or_path: str | Path) -> World:
    """Load a world by shipped name (``bookstore``) or by file path."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        candidate = _worlds_dir() / f"{name_or_path}.toml"
        if not candidate.exists():
            known = ", ".join(world_names())
            raise WorldError(f"unknown world {str(name_or_path)!r}: choose one of {known}, or give a .toml path")
        path = candidate
    return parse_world(read_toml(path, WorldError, "world file"), source=str(path))


def read_toml(path: Path, error: type[Exception], what: str) -> dict[str, Any]:
    """A TOML file as a table; ``error`` (naming the file and the fix) for anything unreadable."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{path}: no such {what}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{path}: cannot read the {what} ({exc})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML ({exc}); fix the syntax at that line") from None


class _Fields:
    """Typed access to one TOML table, with errors that name file and field."""

    def __init__(self, source: str, where: str, table: Any) -> None:
        self.source, self.where = source, where
        if not isinstance(table, dict):
            self.fail("", f"must be a table, got {type(table).__name__}")
        self.table: dict[str, Any] = table

    def fail(self, key: str, message: str) -> None:
        place = f"{self.where}.{key}" if key and self.where else (key or self.where or "top level")
        raise WorldError(f"{self.source}: {place}: {message}")

    def get(self, key: str, kind: type | tuple[type, ...], default: Any = ...) -> Any:
        if key not in self.table:
            if default is ...:
                self.fail(key, f"missing required field; add `{key} = ...` here")
            return default
        value = self.table[key]
        if kind is float:
            kind = (int, float)
        if isinstance(value, bool) or not isinstance(value, kind):
            want = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
            self.fail(key, f"expected {want}, got {type(value).__name__} {value!r}")
        return value

    def number(self, key: str, default: Any = ...) -> float:
        value = self.get(key, float, default)
        if not math.isfinite(value):
            self.fail(key, f"must be a finite number, got {value!r}")
        return float(value)

    def vector(self, key: str, n: int, default: Any = ...) -> tuple[float, ...]:
        value = self.get(key, (list, int, float, str, dict), default)
        numeric = isinstance(value, list) and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        if not numeric or len(value) != n:
            self.fail(key, f"expected a list of {n} numbers, got {value!r}")
        if not all(math.isfinite(v) for v in value):
            self.fail(key, f"numbers must be finite, got {value!r}")
        return tuple(float(v) for v in value)


def _pose(f: _Fields, key: str) -> Pose2D:
    value = f.get(key, list)
    if len(value) not in (2, 3):
        f.fail(key, f"expected [x, y] or [x, y, yaw], got {value!r}")
    x, y, *rest = f.vector(key, len(value))
    return Pose2D(x, y, rest[0] if rest else 0.0)


def parse_world(data: dict[str, Any], source: str = "<world>") -> World:
    """Validate a decoded world table and build the :class:`World`."""
    top = _Fields(source, "", data)
    name = top.get("name", str)
    bounds = _Fields(source, "bounds", top.get("bounds", dict))
    x_min, x_max = bounds.vector("x", 2)
    y_min, y_max = bounds.vector("y", 2)
    if x_min >= x_max or y_min >= y_max:
        bounds.fail("", "each range must be [min, max] with min < max")
    spawn_f = _Fields(source, "spawn", top.get("spawn", dict))
    spawn = Pose2D(spawn_f.number("x"), spawn_f.number("y"), spawn_f.number("yaw", 0.0))

    boxes: list[Box] = list(_outer_walls(x_min, x_max, y_min, y_max))
    seen_objects: set[str] = set()
    for i, raw in enumerate(top.get("objects", list, [])):
        f = _Fields(source, f"objects[{i}]", raw)
        obj_name = f.get("name", str)
        if obj_name in seen_objects:
            f.fail("name", f"duplicate object name {obj_name!r}: give each object its own name")
        seen_objects.add(obj_name)
        cx, cy = f.vector("center", 2)
        sx, sy, sz = f.vector("size", 3)
        if min(sx, sy, sz) <= 0:
            f.fail("size", f"sizes must be positive, got {[sx, sy, sz]}")
        color = f.vector("color", 3, [0.6, 0.5, 0.4])
        yaw = math.radians(f.number("yaw_deg", 0.0))
        boxes.append(Box(obj_name, f.get("kind", str, "furniture"), cx, cy, sx, sy, sz, yaw, color))  # type: ignore[arg-type]

    waypoints: list[Waypoint] = []
    seen_ids: set[str] = set()
    raw_wps = top.get("waypoints", list)
    if not raw_wps:
        top.fail("waypoints", "a world needs at least one [[waypoints]] entry")
    for i, raw in enumerate(raw_wps):
        f = _Fields(source, f"waypoints[{i}]", raw)
        wp_id = f.get("id", str)
        if not wp_id.isidentifier() or not wp_id.islower():
            f.fail("id", f"{wp_id!r} must be a lower-case identifier such as 'info_desk'")
        if wp_id in seen_ids:
            f.fail("id", f"duplicate waypoint id {wp_id!r}: each id must be unique")
        seen_ids.add(wp_id)
        aliases = f.get("aliases", list, [])
        if not all(isinstance(a, str) for a in aliases):
            f.fail("aliases", "expected a list of strings")
        knowledge = f.get("knowledge", list, [])
        if not all(isinstance(k, str) and k.strip() for k in knowledge):
            f.fail("knowledge", "expected a list of non-empty strings (what is found or done here)")
        pose = _pose(f, "pose")
        pose = Pose2D(pose.x, pose.y, math.radians(pose.yaw))
        _check_inside(f, "pose", pose, x_min, x_max, y_min, y_max)
        for box in boxes:
            if box.contains(pose.x, pose.y, margin=0.1):
                f.fail(
                    "pose",
                    f"({pose.x:.2f}, {pose.y:.2f}) is inside or touching {box.name!r}; "
                    "move the waypoint into free floor",
                )
        description = f.get("description", str, "")
        waypoints.append(Waypoint(wp_id, f.get("name", str), tuple(aliases), description, pose, tuple(knowledge)))
    waypoints = _shared_knowledge(top, source, waypoints)
    unserved = top.get("unserved", list, [])
    if not all(isinstance(u, str) and u.strip() for u in unserved):
        top.fail("unserved", "expected a list of non-empty strings (what no place here has)")
    waypoints, unmet = _requests(_Fields(source, "requests", top.get("requests", dict, {})), waypoints)
    unserved = [*unserved, *unmet]
    _check_inside(spawn_f, "", spawn, x_min, x_max, y_min, y_max)
    materials = _materials(_Fields(source, "materials", top.get("materials", dict, {})))
    for box in boxes:
        if box.contains(spawn.x, spawn.y, margin=0.2):
            spawn_f.fail("", f"spawn ({spawn.x:.2f}, {spawn.y:.2f}) collides with {box.name!r}; move it to free floor")
    return World(
        name=name,
        display_name=top.get("display_name", str, name),
        description=top.get("description", str, ""),
        x_min=x_min,
        x_max=x_max,
        y_min=y_min,
        y_max=y_max,
        spawn=spawn,
        boxes=tuple(boxes),
        waypoints=tuple(waypoints),
        source=source,
        materials=materials,
        unserved=tuple(unserved),
    )


def _shared_knowledge(top: _Fields, source: str, waypoints: list[Waypoint]) -> list[Waypoint]:
    """``[[shared_knowledge]]`` tables: ``places`` (waypoint ids) and ``knowledge`` that each of them
    has alike (what either of two televisions shows), appended to each place's own list. Two places
    that share what is found there tie on it, so a request that says only that ("the evening news")
    gets a question, and one that says which ("... in bed") does not."""
    by_id = {wp.id: i for i, wp in enumerate(waypoints)}
    out = list(waypoints)
    for i, raw in enumerate(top.get("shared_knowledge", list, [])):
        f = _Fields(source, f"shared_knowledge[{i}]", raw)
        places = f.get("places", list)
        if not all(isinstance(p, str) for p in places) or len(set(places)) < 2:
            f.fail("places", "expected a list of two or more waypoint ids")
        unknown = [p for p in places if p not in by_id]
        if unknown:
            f.fail("places", f"no waypoint {unknown[0]!r}; choose among {', '.join(by_id)}")
        knowledge = f.get("knowledge", list)
        if not knowledge or not all(isinstance(k, str) and k.strip() for k in knowledge):
            f.fail("knowledge", "expected a list of non-empty strings (what is found or done at each of the places)")
        for p in dict.fromkeys(places):
            wp = out[by_id[p]]
            out[by_id[p]] = replace(wp, knowledge=(*wp.knowledge, *knowledge))
    return out


def _requests(f: _Fields, waypoints: list[Waypoint]) -> tuple[list[Waypoint], list[str]]:
    """The [requests] table: waypoint id = requests people made that meant that place, as said; and
    ``none`` = requests for what no place here has (they join the unserved list)."""
    by_id = {wp.id: i for i, wp in enumerate(waypoints)}
    out, unmet = list(waypoints), []
    for wp_id in f.table:
        if wp_id not in by_id and wp_id != "none":
            f.fail(wp_id, f"no waypoint {wp_id!r}; choose among {', '.join(by_id)}, or none")
        said = f.get(wp_id, list)
        if not all(isinstance(r, str) and r.strip() for r in said):
            f.fail(wp_id, "expected a list of non-empty strings (requests that meant this place)")
        if wp_id == "none":
            unmet = list(said)
        else:
            out[by_id[wp_id]] = replace(out[by_id[wp_id]], requests=tuple(said))
    return out, unmet


def _materials(f: _Fields) -> tuple[tuple[str, str], ...]:
    """The [materials] table: object kind (or "floor") = a material named in ``worlds/textures/materials.toml``."""
    known = set(read_toml(_worlds_dir() / "textures" / "materials.toml", WorldError, "materials file"))
    out = []
    for kind in f.table:
        name = f.get(kind, str)
        if name not in known:
            f.fail(kind, f"unknown material {name!r}; choose one of {', '.join(sorted(known))}")
        out.append((kind, name))
    return tuple(out)


def _check_inside(f: _Fields, key: str, pose: Pose2D, x_min: float, x_max: float, y_min: float, y_max: float) -> None:
    if not (x_min < pose.x < x_max and y_min < pose.y < y_max):
        f.fail(key, f"({pose.x:.2f}, {pose.y:.2f}) is outside the bounds x {x_min}..{x_max}, y {y_min}..{y_max}")


def _outer_walls(x_min: float, x_max: float, y_min: float, y_max: float) -> list[Box]:
    t, h = WALL_THICKNESS, WALL_HEIGHT
    w, d = x_max - x_min, y_max - y_min
    cx, cy = (x_min + x_max) / 2, (y_min + y_max) / 2
    grey = (0.8, 0.8, 0.78)
    return [
        Box("wall_south", "wall", cx, y_min - t / 2, w + 2 * t, t, h, 0.0, grey),
        Box("wall_north", "wall", cx, y_max + t / 2, w + 2 * t, t, h, 0.0, grey),
        Box("wall_west", "wall", x_min - t / 2, cy, t, d, h, 0.0, grey),
        Box("wall_east", "wall", x_max + t / 2, cy, t, d, h, 0.0, grey),
    ]
