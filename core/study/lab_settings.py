"""The lab study's settings as data (``studies/lab.toml``): what the participant's screen shows.

:class:`LabSettingsFile` is the file's format (a ``[lab]`` table); :func:`load_lab_settings` checks a
file against it and gives the :class:`LabSettings` the lab app reads. The participant's texts are
the language's catalogue (``web/locales/<code>.toml``'s ``[lab]``); a settings file may replace
the welcome, the questionnaire's introduction and the last screen's text with its own words.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from pydantic import Field, ValidationError, field_validator

from core.formats import TomlModel, describe
from core.study.lab import LabError

# A real file: the shipped studies/ package (a plain folder wherever mentalist is installed).
DEFAULT_FILE = Path(str(resources.files("studies") / "lab.toml"))
SEE = "see studies/lab.toml"


@dataclass(frozen=True)
class LabSettings:
    minutes: float
    show_bdi: bool
    show_camera: bool
    show_lidar: bool
    welcome: str | None  # None: the language's catalogue's
    questionnaire_intro: str | None
    done: str | None


class LabTable(TomlModel):
    """The ``[lab]`` table; unknown keys are ignored, as they always were."""

    minutes: float = Field(description="minutes of live chat before the questionnaire opens (> 0)")
    show_bdi: bool = Field(description="whether the BDI tables are shown (they may cue the frame)")
    show_camera: bool = Field(description="whether the robot's front camera is shown beside the plan view")
    show_lidar: bool = Field(description="whether lidar returns are drawn on the plan view")
    welcome: str | None = Field(
        None, description="the first line in the chat ({place} and {places} are filled in); default: the catalogue's"
    )
    questionnaire_intro: str | None = Field(
        None, description="what the participant sees before the questions; default: the catalogue's"
    )
    done: str | None = Field(None, description="the last screen's text; default: the catalogue's")

    @field_validator("minutes")
    @classmethod
    def _positive(cls, value: float) -> float:
        if value <= 0:
            raise ValueError(f"must be > 0, got {value!r}")
        return value


class LabSettingsFile(TomlModel):
    """A lab settings file: one ``[lab]`` table (other tables are ignored)."""

    lab: LabTable


def load_lab_settings(path: Path | str | None = None) -> LabSettings:
    """Load a lab settings file (the shipped ``studies/lab.toml`` when ``path`` is None)."""
    path = Path(path) if path else DEFAULT_FILE
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise LabError(f"{path}: no such file; give a lab settings .toml (see studies/lab.toml)") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise LabError(f"{path}: not valid TOML ({exc})") from None
    try:
        lab = LabSettingsFile.model_validate(data).lab
    except ValidationError as exc:
        raise describe(path, exc, SEE, error=LabError) from None
    return LabSettings(
        minutes=float(lab.minutes),
        show_bdi=lab.show_bdi,
        show_camera=lab.show_camera,
        show_lidar=lab.show_lidar,
        welcome=lab.welcome,
        questionnaire_intro=lab.questionnaire_intro,
        done=lab.done,
    )
