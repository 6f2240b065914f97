"""The study's measures as data (``instruments/*.toml``) and each participant's seeded layout of them.

The layout of an item (which side each IST sentence is on, the order of the Godspeed rows and
which are reversed, where an attention check sits) is drawn from the participant's seed and the
item's position, so the server can rebuild exactly what a participant was shown.
"""

from __future__ import annotations

import hashlib
import random
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

DEFAULT_FILE = Path(__file__).resolve().parents[2] / "instruments" / "default.toml"
SIDES = ("mentalistic_left", "mentalistic_right")


class InstrumentsError(Exception):
    """The instruments file is missing a field or has a wrong one: the message names both."""


@dataclass(frozen=True)
class GodspeedItem:
    id: str  # e.g. "anthropomorphism.fake_natural"
    scale: str
    left: str  # the negative pole as published
    right: str


@dataclass(frozen=True)
class AttentionCheck:
    id: str
    prompt: str
    expected: int  # 1..points, counted from the left as shown


@dataclass(frozen=True)
class Instruments:
    """The measures of one study, loaded from a TOML file."""

    source: Path
    pages: dict[str, str]
    ist: dict[str, Any]
    godspeed_prompt: str
    points: int
    godspeed: tuple[GodspeedItem, ...]
    why_prompt: str
    why_max_chars: int
    attention_count: int
    attention: tuple[AttentionCheck, ...]
    expire_minutes: float

    def layout(self, seed: int, position: int, attention_positions: list[int]) -> dict[str, Any]:
        """What the participant with ``seed`` is shown at ``position`` (deterministic)."""
        rng = random.Random(f"{seed}:{position}")
        rows: list[dict[str, Any]] = []
        order = list(self.godspeed)
        rng.shuffle(order)
        for g in order:
            reversed_ = rng.random() < 0.5
            left, right = (g.right, g.left) if reversed_ else (g.left, g.right)
            rows.append({"id": g.id, "left": left, "right": right, "reversed": reversed_})
        if position in attention_positions:
            check = self.attention[attention_positions.index(position) % len(self.attention)]
            rows.insert(
                rng.randrange(len(rows) + 1), {"id": f"attention.{check.id}", "left": check.prompt, "right": ""}
            )
        return {"side": rng.choice(SIDES), "rows": rows}

    def attention_positions(self, seed: int, n_items: int) -> list[int]:
        """The item positions (indexes in the participant's order) that carry an attention check."""
        k = min(self.attention_count, n_items)
        return sorted(random.Random(f"{seed}:attention").sample(range(n_items), k))

    def describe(self) -> dict[str, Any]:
        """The measures as the codebook needs them (kept in the database when the study starts)."""
        return {
            "source": str(self.source),
            "sha256": hashlib.sha256(self.source.read_bytes()).hexdigest(),
            "ist": self.ist,
            "godspeed": {
                "points": self.points,
                "items": [{"id": g.id, "scale": g.scale, "left": g.left, "right": g.right} for g in self.godspeed],
            },
            "attention": [{"id": c.id, "prompt": c.prompt, "expected": c.expected} for c in self.attention],
            "why": {"prompt": self.why_prompt, "max_chars": self.why_max_chars},
        }

    def check(self, check_id: str) -> AttentionCheck:
        return next(c for c in self.attention if c.id == check_id)

    def godspeed_item(self, item_id: str) -> GodspeedItem:
        return next(g for g in self.godspeed if g.id == item_id)


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text.lower()).strip("_")


def load_instruments(path: Path | str | None = None) -> Instruments:
    """Load an instruments file (the shipped default when ``path`` is None)."""
    path = Path(path) if path else DEFAULT_FILE
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InstrumentsError(
            f"{path}: no such file; give an instruments .toml (see instruments/default.toml)"
        ) from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InstrumentsError(f"{path}: not valid TOML ({exc})") from None

    def need(table: str, key: str, kind: type) -> Any:
        value = data.get(table, {}).get(key) if isinstance(data.get(table), dict) else None
        if not isinstance(value, kind) or isinstance(value, bool):
            what = getattr(kind, "__name__", "number")
            raise InstrumentsError(f"{path}: [{table}] {key} is missing or not a {what}")
        return value

    pages = {
        k: need("pages", k, str).strip()
        for k in ("title", "consent", "consent_agree", "instructions", "debrief", "declined", "video_failed")
    }
    ist = {k: need("ist", k, str) for k in ("prompt", "mentalistic", "mechanistic")}
    ist |= {k: need("ist", k, int) for k in ("min", "max", "start")}
    if not ist["min"] < ist["max"] or not ist["min"] <= ist["start"] <= ist["max"]:
        raise InstrumentsError(f"{path}: [ist] needs min < max and start between them")
    points = need("godspeed", "points", int)
    if not 3 <= points <= 9:
        raise InstrumentsError(f"{path}: [godspeed] points must be 3 to 9")
    items_table = need("godspeed", "items", dict)
    godspeed: list[GodspeedItem] = []
    for scale in need("godspeed", "scales", list):
        pairs = items_table.get(scale)
        if not isinstance(pairs, list) or not pairs:
            raise InstrumentsError(f"{path}: [godspeed.items] has no list of pairs for scale {scale!r}")
        for pair in pairs:
            if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(p, str) for p in pair)):
                raise InstrumentsError(f"{path}: [godspeed.items] {scale}: each item is a pair of two words")
            godspeed.append(GodspeedItem(f"{scale}.{_slug(pair[0])}_{_slug(pair[1])}", scale, pair[0], pair[1]))
    checks = []
    for c in need("attention", "checks", list):
        if not (isinstance(c, dict) and isinstance(c.get("id"), str) and isinstance(c.get("prompt"), str)):
            raise InstrumentsError(f"{path}: [attention] checks: each needs a string id and prompt")
        if not isinstance(c.get("expected"), int) or not 1 <= c["expected"] <= points:
            raise InstrumentsError(f"{path}: [attention] check {c['id']}: expected must be 1 to {points}")
        checks.append(AttentionCheck(_slug(c["id"]), c["prompt"], c["expected"]))
    count = need("attention", "count", int)
    if count < 0 or (count and not checks):
        raise InstrumentsError(f"{path}: [attention] count must be >= 0, with checks to draw from")
    expire = need("session", "expire_minutes", (int, float))
    if expire <= 0:
        raise InstrumentsError(f"{path}: [session] expire_minutes must be > 0")
    return Instruments(
        source=path,
        pages=pages,
        ist=ist,
        godspeed_prompt=need("godspeed", "prompt", str),
        points=points,
        godspeed=tuple(godspeed),
        why_prompt=need("why", "prompt", str),
        why_max_chars=need("why", "max_chars", int),
        attention_count=count,
        attention=tuple(checks),
        expire_minutes=float(expire),
    )
