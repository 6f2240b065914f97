"""Typed configuration: the MENTALIST_* variables as one Settings, and the lab settings file's one-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from core.errors import MentalistError
from core.settings import CACHE_MAX_MB, Settings, settings
from core.study.lab import LabError
from core.study.lab_settings import DEFAULT_FILE, load_lab_settings

VARIABLES = (
    "CACHE_DIR",
    "CACHE_MAX_MB",
    "EGL_PLUGIN",
    "EMBED_CACHE_DIR",
    "EVAL_COMMANDS",
    "RENDERER",
    "STUDY_TOKEN",
)


def test_every_variable_is_a_documented_field() -> None:
    fields = Settings.model_fields
    assert sorted(f"MENTALIST_{name.upper()}" for name in fields) == sorted(f"MENTALIST_{v}" for v in VARIABLES)
    for name, info in fields.items():
        assert info.description and info.description.startswith(f"MENTALIST_{name.upper()}: "), name


def test_settings_are_read_anew_and_leniently(monkeypatch: pytest.MonkeyPatch) -> None:
    for v in VARIABLES:
        monkeypatch.delenv(f"MENTALIST_{v}", raising=False)
    assert settings() == Settings(cache_max_mb=CACHE_MAX_MB)
    monkeypatch.setenv("MENTALIST_STUDY_TOKEN", "t0k")
    monkeypatch.setenv("MENTALIST_CACHE_DIR", "")
    monkeypatch.setenv("MENTALIST_CACHE_MAX_MB", "1.5")
    now = settings()
    assert (now.study_token, now.cache_dir, now.cache_max_mb) == ("t0k", "", 1.5)
    for bad in ("lots", "-1", "nan", "inf"):  # never an error: the default size
        monkeypatch.setenv("MENTALIST_CACHE_MAX_MB", bad)
        assert settings().cache_max_mb == CACHE_MAX_MB


def test_the_cache_folder_set_empty_means_none(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from core.paths import prompt_cache_dir

    monkeypatch.setenv("MENTALIST_CACHE_DIR", " ")
    assert prompt_cache_dir() is None
    monkeypatch.setenv("MENTALIST_CACHE_DIR", str(tmp_path))
    assert prompt_cache_dir() == tmp_path
    monkeypatch.delenv("MENTALIST_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert prompt_cache_dir() == tmp_path / "mentalist" / "prompts"


def test_the_format_errors_are_mentalist_errors() -> None:
    from core.session.scenario import ScenarioError
    from core.stimuli.study.design import StudyError
    from core.study.instruments import InstrumentsError
    from core.world import WorldError

    for error in (WorldError, ScenarioError, StudyError, InstrumentsError):
        assert issubclass(error, MentalistError) and issubclass(error, ValueError), error


def test_the_shipped_lab_settings_load() -> None:
    lab = load_lab_settings()
    assert lab.minutes > 0 and isinstance(lab.show_bdi, bool) and lab.welcome is None  # the catalogue's
    assert DEFAULT_FILE.is_file()


@pytest.mark.parametrize(
    ("old", "new", "expect"),
    [
        ("minutes = 10", "minutes = 0", "lab.minutes: must be > 0, got 0.0; see studies/lab.toml"),
        ("minutes = 10", 'minutes = "ten"', "lab.minutes: expected int or float, got str 'ten'"),
        ("show_bdi = false", "show_bdi = 1", "lab.show_bdi: expected true or false, got int 1"),
        ("show_camera = true", "", "lab.show_camera: missing required field; add `show_camera = ...` here"),
        ("[lab]", "[labs]", "lab: no [lab] table; add one; see studies/lab.toml"),
        ("minutes = 10", "minutes = [", "not valid TOML"),
    ],
)
def test_a_bad_lab_settings_file_gets_file_field_and_fix(tmp_path: Path, old: str, new: str, expect: str) -> None:
    path = tmp_path / "lab.toml"
    path.write_text(DEFAULT_FILE.read_text(encoding="utf-8").replace(old, new, 1), encoding="utf-8")
    with pytest.raises(LabError) as err:
        load_lab_settings(path)
    message = str(err.value)
    assert message.startswith(f"{path}: ") and expect in message and "\n" not in message
