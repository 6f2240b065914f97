"""Worlds as data: walls, furniture and semantic waypoints loaded from TOML.

A world file describes what the paper calls S_env: the geometry the simulator
and the costmap are built from, and the labelled places (waypoints) the robot
knows, each with a display name, aliases and a description that the language
layer grounds the user's words in.

:class:`WorldFile` is the file's format (pydantic models, one per table); :func:`parse_world` checks
a decoded table against it, then what needs the whole world (a place inside a box, the spawn on free
floor), and builds the :class:`World` the simulator, the costmap and the language layers read.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Annotated, Any

from pydantic import BeforeValidator, Field, ValidationError, field_validator, model_validator

from core.errors import MentalistError
from core.formats import At, TomlModel, describe


class WorldError(MentalistError, ValueError):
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
    # The [names.<code>] tables: per language code, (key, name) pairs, a key a waypoint id or "world".
    names: tuple[tuple[str, tuple[tuple[str, str], ...]], ...] = ()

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

    def names_in(self, language: str) -> dict[str, str]:
        """The world's names in ``language`` ({waypoint id or "world": name}); empty when it has none."""
        return dict(dict(self.names).get(language, ()))

    def check_names(self, language: str) -> dict[str, str]:
        """The names in ``language`` (see :meth:`names_in`), every place and the world named; WorldError otherwise."""
        if language == "en":
            return {"world": self.name.replace("_", " "), **{w.id: w.name for w in self.waypoints}}
        names = self.names_in(language)
        for key in ("world", *self.waypoint_ids):
            if not names.get(key):
                what = "the world itself" if key == "world" else f"the place {key!r}"
                raise WorldError(
                    f'world {self.name!r} has no {language!r} name for {what}; add {key} = "..." '
                    f"to its [names.{language}] table ({self.source or 'the world file'})"
                )
        return names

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
    world = parse_world(read_toml(path, WorldError, "world file"), source=str(path))
    _LOADED[world.name] = world
    return world


# The worlds this process loaded, by name: a snapshot names its world, and the narrator finds its names here.
_LOADED: dict[str, World] = {}


def world_named(name: str) -> World:
    """The world called ``name``: the shipped one, else the one this process loaded last by that name
    (a world file given by its path)."""
    if name in _LOADED and name not in world_names():
        return _LOADED[name]
    return _shipped(name)


@cache
def _shipped(name: str) -> World:
    return load_world(name)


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


def _vector(n: int) -> Any:
    """A list of ``n`` finite numbers as a tuple of floats, with the file's own words when it is not."""

    def check(value: Any) -> tuple[float, ...]:
        numeric = isinstance(value, list) and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        if not numeric or len(value) != n:
            raise ValueError(f"expected a list of {n} numbers, got {value!r}")
        if not all(math.isfinite(v) for v in value):
            raise ValueError(f"numbers must be finite, got {value!r}")
        return tuple(float(v) for v in value)

    return BeforeValidator(check)


def _pose(value: Any) -> tuple[float, ...]:
    if not isinstance(value, list):
        raise ValueError(f"expected list, got {type(value).__name__} {value!r}")
    if len(value) not in (2, 3):
        raise ValueError(f"expected [x, y] or [x, y, yaw], got {value!r}")
    return _vector(len(value)).func(value)


def _phrases(what: str, at_least: int = 0) -> Any:
    """A list of non-empty strings (``at_least`` of them); ``what`` says what they are, in the message."""

    def check(value: Any) -> list[str]:
        if not isinstance(value, list):
            raise ValueError(f"expected list, got {type(value).__name__} {value!r}")
        if len(value) < at_least or not all(isinstance(v, str) and v.strip() for v in value):
            raise ValueError(f"expected a list of non-empty strings ({what})")
        return value

    return BeforeValidator(check)


Vec2 = Annotated[tuple[float, float], _vector(2)]
Vec3 = Annotated[tuple[float, float, float], _vector(3)]


class BoundsTable(TomlModel):
    """``[bounds]``: the floor's extent, ``x = [min, max]`` and ``y = [min, max]`` in metres."""

    x: Vec2
    y: Vec2

    @model_validator(mode="after")
    def _ordered(self) -> BoundsTable:
        if self.x[0] >= self.x[1] or self.y[0] >= self.y[1]:
            raise ValueError("each range must be [min, max] with min < max")
        return self


class SpawnTable(TomlModel):
    """``[spawn]``: where the robot starts (metres; ``yaw`` in radians)."""

    x: float
    y: float
    yaw: float = 0.0


class ObjectEntry(TomlModel):
    """One ``[[objects]]`` box resting on the floor."""

    name: str = Field(description="unique among the objects")
    kind: str = Field("furniture", description="what it is (a [materials] key gives it a texture)")
    center: Vec2 = Field(description="[x, y] of its centre, metres")
    size: Vec3 = Field(description="[sx, sy, sz], metres, each > 0")
    color: Vec3 = (0.6, 0.5, 0.4)
    yaw_deg: float = 0.0

    @field_validator("size")
    @classmethod
    def _positive(cls, size: tuple[float, float, float]) -> tuple[float, float, float]:
        if min(size) <= 0:
            raise ValueError(f"sizes must be positive, got {list(size)}")
        return size


class WaypointEntry(TomlModel):
    """One ``[[waypoints]]`` place: its id, its names, what is found there, and its pose."""

    id: str = Field(description="a unique lower-case identifier such as 'info_desk'")
    name: str = Field(description="the display name")
    aliases: list[str] = Field([], description="other names people use for it")
    knowledge: Annotated[list[str], _phrases("what is found or done here")] = Field(default_factory=list)
    pose: Annotated[tuple[float, ...], BeforeValidator(_pose)] = Field(description="[x, y] or [x, y, yaw in degrees]")
    description: str = ""

    @field_validator("id")
    @classmethod
    def _identifier(cls, value: str) -> str:
        if not value.isidentifier() or not value.islower():
            raise ValueError(f"{value!r} must be a lower-case identifier such as 'info_desk'")
        return value

    @field_validator("aliases", mode="before")
    @classmethod
    def _strings(cls, value: Any) -> Any:
        if isinstance(value, list) and not all(isinstance(a, str) for a in value):
            raise ValueError("expected a list of strings")
        return value


class SharedKnowledgeEntry(TomlModel):
    """One ``[[shared_knowledge]]``: what each of two or more places has alike."""

    places: list[str] = Field(description="two or more waypoint ids")
    knowledge: Annotated[list[str], _phrases("what is found or done at each of the places", at_least=1)]

    @field_validator("places", mode="before")
    @classmethod
    def _two(cls, value: Any) -> Any:
        if isinstance(value, list) and (not all(isinstance(p, str) for p in value) or len(set(value)) < 2):
            raise ValueError("expected a list of two or more waypoint ids")
        return value


Requests = Annotated[list[str], _phrases("requests that meant this place")]


class WorldFile(TomlModel):
    """A world file (``worlds/*.toml``): bounds, spawn, boxes, places and what people ask for there.

    Unknown keys are ignored, as they always were.
    """

    name: str
    display_name: str | None = None
    description: str = ""
    bounds: BoundsTable
    spawn: SpawnTable
    objects: list[ObjectEntry] = Field(default_factory=list)
    waypoints: list[WaypointEntry]
    shared_knowledge: list[SharedKnowledgeEntry] = Field(default_factory=list)
    unserved: Annotated[list[str], _phrases("what no place here has")] = Field(default_factory=list)
    requests: dict[str, Requests] = Field({}, description="waypoint id (or none) = requests that meant it")
    materials: dict[str, str] = Field({}, description="object kind (or floor) = a material of textures/materials.toml")
    names: dict[str, dict[str, str]] = Field(
        {}, description="[names.<language code>]: waypoint id (or world) = its name in that language"
    )

    @field_validator("display_name", mode="before")
    @classmethod
    def _given(cls, value: Any) -> Any:
        if not isinstance(value, str):  # None only stands for "not given" (TOML has no null)
            raise ValueError(f"expected str, got {type(value).__name__} {value!r}")
        return value

    @field_validator("waypoints")
    @classmethod
    def _some(cls, value: list[WaypointEntry]) -> list[WaypointEntry]:
        if not value:
            raise ValueError("a world needs at least one [[waypoints]] entry")
        return value

    @field_validator("materials")
    @classmethod
    def _known_materials(cls, value: dict[str, str]) -> dict[str, str]:
        if value:
            known = set(read_toml(_worlds_dir() / "textures" / "materials.toml", WorldError, "materials file"))
            for kind, name in value.items():
                if name not in known:
                    raise At((kind,), f"unknown material {name!r}; choose one of {', '.join(sorted(known))}")
        return value

    @model_validator(mode="after")
    def _consistent(self) -> WorldFile:
        names = [o.name for o in self.objects]
        for i, n in enumerate(names):
            if n in names[:i]:
                raise At(("objects", i, "name"), f"duplicate object name {n!r}: give each object its own name")
        ids = [w.id for w in self.waypoints]
        for i, wp_id in enumerate(ids):
            if wp_id in ids[:i]:
                raise At(("waypoints", i, "id"), f"duplicate waypoint id {wp_id!r}: each id must be unique")
        for i, entry in enumerate(self.shared_knowledge):
            unknown = [p for p in entry.places if p not in ids]
            if unknown:
                raise At(
                    ("shared_knowledge", i, "places"), f"no waypoint {unknown[0]!r}; choose among {', '.join(ids)}"
                )
        for wp_id in self.requests:
            if wp_id not in ids and wp_id != "none":
                raise At(("requests", wp_id), f"no waypoint {wp_id!r}; choose among {', '.join(ids)}, or none")
        for code, table in self.names.items():
            if not re.fullmatch(r"[a-z]{2,3}", code) or code == "en":
                raise At(("names", code), "expected a language code other than en (2 or 3 lower-case letters), e.g. it")
            for key, value in table.items():
                if key not in ids and key != "world":
                    raise At(("names", code, key), f"no waypoint {key!r}; choose among {', '.join(ids)}, or world")
                if not value.strip():
                    raise At(("names", code, key), "expected a name, got an empty string")
        return self


def parse_world(data: dict[str, Any], source: str = "<world>") -> World:
    """Validate a decoded world table against :class:`WorldFile` and build the :class:`World`."""
    try:
        f = WorldFile.model_validate(data)
    except ValidationError as exc:
        raise describe(source, exc, error=WorldError) from None

    def fail(place: str, message: str) -> None:
        raise WorldError(f"{source}: {place}: {message}")

    (x_min, x_max), (y_min, y_max) = f.bounds.x, f.bounds.y
    spawn = Pose2D(f.spawn.x, f.spawn.y, f.spawn.yaw)
    boxes: list[Box] = list(_outer_walls(x_min, x_max, y_min, y_max))
    for o in f.objects:
        boxes.append(Box(o.name, o.kind, *o.center, *o.size, math.radians(o.yaw_deg), o.color))
    waypoints: list[Waypoint] = []
    for i, w in enumerate(f.waypoints):
        x, y, *rest = w.pose
        pose = Pose2D(x, y, math.radians(rest[0] if rest else 0.0))
        _check_inside(fail, f"waypoints[{i}].pose", pose, x_min, x_max, y_min, y_max)
        for box in boxes:
            if box.contains(pose.x, pose.y, margin=0.1):
                fail(
                    f"waypoints[{i}].pose",
                    f"({pose.x:.2f}, {pose.y:.2f}) is inside or touching {box.name!r}; "
                    "move the waypoint into free floor",
                )
        waypoints.append(Waypoint(w.id, w.name, tuple(w.aliases), w.description, pose, tuple(w.knowledge)))
    waypoints = _shared_knowledge(f.shared_knowledge, waypoints)
    waypoints, unmet = _requests(f.requests, waypoints)
    _check_inside(fail, "spawn", spawn, x_min, x_max, y_min, y_max)
    for box in boxes:
        if box.contains(spawn.x, spawn.y, margin=0.2):
            fail("spawn", f"spawn ({spawn.x:.2f}, {spawn.y:.2f}) collides with {box.name!r}; move it to free floor")
    return World(
        name=f.name,
        display_name=f.name if f.display_name is None else f.display_name,
        description=f.description,
        x_min=x_min,
        x_max=x_max,
        y_min=y_min,
        y_max=y_max,
        spawn=spawn,
        boxes=tuple(boxes),
        waypoints=tuple(waypoints),
        source=source,
        materials=tuple(f.materials.items()),
        unserved=(*f.unserved, *unmet),
        names=tuple((code, tuple(table.items())) for code, table in f.names.items()),
    )


def _shared_knowledge(entries: list[SharedKnowledgeEntry], waypoints: list[Waypoint]) -> list[Waypoint]:
    """``[[shared_knowledge]]`` tables: ``places`` (waypoint ids) and ``knowledge`` that each of them
    has alike (what either of two televisions shows), appended to each place's own list. Two places
    that share what is found there tie on it, so a request that says only that ("the evening news")
    gets a question, and one that says which ("... in bed") does not."""
    by_id = {wp.id: i for i, wp in enumerate(waypoints)}
    out = list(waypoints)
    for entry in entries:
        for p in dict.fromkeys(entry.places):
            wp = out[by_id[p]]
            out[by_id[p]] = replace(wp, knowledge=(*wp.knowledge, *entry.knowledge))
    return out


def _requests(table: dict[str, list[str]], waypoints: list[Waypoint]) -> tuple[list[Waypoint], list[str]]:
    """The [requests] table: waypoint id = requests people made that meant that place, as said; and
    ``none`` = requests for what no place here has (they join the unserved list)."""
    by_id = {wp.id: i for i, wp in enumerate(waypoints)}
    out, unmet = list(waypoints), []
    for wp_id, said in table.items():
        if wp_id == "none":
            unmet = list(said)
        else:
            out[by_id[wp_id]] = replace(out[by_id[wp_id]], requests=tuple(said))
    return out, unmet


def _check_inside(
    fail: Callable[[str, str], None], place: str, pose: Pose2D, x_min: float, x_max: float, y_min: float, y_max: float
) -> None:
    if not (x_min < pose.x < x_max and y_min < pose.y < y_max):
        fail(place, f"({pose.x:.2f}, {pose.y:.2f}) is outside the bounds x {x_min}..{x_max}, y {y_min}..{y_max}")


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
