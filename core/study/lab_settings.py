"""The lab study's settings as data (``studies/lab.toml``): what the participant's screen shows."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from core.study.lab import LabError

DEFAULT_FILE = Path(__file__).resolve().parents[2] / "studies" / "lab.toml"


@dataclass(frozen=True)
class LabSettings:
    minutes: float
    show_bdi: bool
    show_camera: bool
    show_lidar: bool
    welcome: str
    questionnaire_intro: str
    done: str


def load_lab_settings(path: Path | str | None = None) -> LabSettings:
    """Load a lab settings file (the shipped ``studies/lab.toml`` when ``path`` is None)."""
    path = Path(path) if path else DEFAULT_FILE
    try:
        table = tomllib.loads(path.read_text(encoding="utf-8")).get("lab")
    except FileNotFoundError:
        raise LabError(f"{path}: no such file; give a lab settings .toml (see studies/lab.toml)") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise LabError(f"{path}: not valid TOML ({exc})") from None
    if not isinstance(table, dict):
        raise LabError(f"{path}: no [lab] table; see studies/lab.toml")

    def need(key: str, kind: type | tuple[type, ...]) -> object:
        value = table.get(key)
        if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
            raise LabError(f"{path}: [lab] {key} is missing or of the wrong type; see studies/lab.toml")
        return value

    minutes = float(need("minutes", (int, float)))  # type: ignore[arg-type]
    if minutes <= 0:
        raise LabError(f"{path}: [lab] minutes must be > 0")
    return LabSettings(
        minutes=minutes,
        show_bdi=bool(need("show_bdi", bool)),
        show_camera=bool(need("show_camera", bool)),
        show_lidar=bool(need("show_lidar", bool)),
        welcome=str(need("welcome", str)),
        questionnaire_intro=str(need("questionnaire_intro", str)),
        done=str(need("done", str)),
    )
