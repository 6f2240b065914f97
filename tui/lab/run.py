"""``mentalist study lab``: the one place the lab app is put together (the tests build it the same way)."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from textual.app import App

from core.paths import new_recording_path
from core.study.db import Database, DatabaseError
from core.study.instruments import load_for_language, load_instruments
from core.study.lab import LabError, LabStudy
from core.study.lab_settings import load_lab_settings


@dataclass
class LabLaunch:
    """The app to run, and what must be closed after it."""

    app: App
    db: Database
    session: Any = None  # the live session (None when the participant resumes the questionnaire)
    recording: Path | None = None
    resumed: bool = False
    texts: dict[str, str] = field(default_factory=dict)  # the [lab] texts of the participant's language
    extra: dict[str, Any] = field(default_factory=dict)

    def close(self) -> None:
        if self.session is not None:
            self.session.core.close()
        self.db.close()


def lab_recording_path(directory: Path, pseudonym: str) -> Path:
    """``lab-<participant>-<timestamp>.mcap``: named by the pseudonym, never by the frame."""
    return new_recording_path(directory, f"lab-{pseudonym}")


def build_lab(
    *,
    db_url: str,
    participant: str,
    world: str = "bookstore",
    llm: str = "auto",
    recordings: Path = Path("recordings"),
    minutes: float | None = None,
    instruments: str | None = None,
    settings: str | None = None,
    seed: int = 0,
    speed: float = 1.0,
    language: str = "en",
) -> LabLaunch:
    """Assign (or find) the participant and build their app: the live session, or the questionnaire."""
    from core.language.backends import BackendError, make_backend
    from core.session.builder import SessionConfig, build_session
    from core.world import WorldError, load_world
    from tui.app import AppConfig
    from tui.lab.app import LabApp, QuestionnaireApp
    from web.catalogue import lab_texts

    ins = load_for_language(load_instruments(instruments), language)  # default.it.toml for --language it
    texts = lab_texts(language)  # the lab's screens' words (web/locales/<code>.toml, [lab])
    lab_settings = load_lab_settings(settings)
    try:
        load_world(world)
    except WorldError as exc:
        raise LabError(str(exc)) from None
    minutes = minutes or lab_settings.minutes
    try:
        db = Database(db_url)
    except DatabaseError as exc:
        raise LabError(str(exc)) from None
    try:
        lab = LabStudy(db, ins, seed=seed)
        # The backend before the assignment: a bad --llm must not leave a participant without a session.
        backend = make_backend(llm)
        a = lab.start(participant, world, llm=llm, minutes=minutes)
    except BackendError as exc:
        db.close()
        raise LabError(str(exc)) from None
    except Exception:
        db.close()
        raise
    if a.resumed:
        backend.close()
        lab.open_questionnaire(a.participant_id, "resumed")
        return LabLaunch(QuestionnaireApp(lab, a, ins, lab_settings, texts), db, resumed=True, texts=texts)
    out = lab_recording_path(recordings, a.pseudonym)
    meta = {
        "study_mode": "lab",
        "participant": a.pseudonym,
        "study_participant_id": a.participant_id,
        "assigned_frame": a.frame,
        "frame_locked": "true",
        "study_minutes": f"{minutes:g}",
    }
    config = SessionConfig(
        world, seed, a.frame, record_to=out, speed=speed, metadata=tuple(meta.items()), language=language
    )
    session = build_session(config, backend)  # the one composition root; the session owns the backend now
    lab.set_recording(a.participant_id, str(out))
    app_config = AppConfig(world=world, frame=a.frame, llm=llm, seed=seed, recordings_dir=recordings, speed=speed,
                           show_lidar=lab_settings.show_lidar)  # fmt: skip
    app = LabApp(app_config, session, out, lab, a, ins, lab_settings, minutes, texts, language=language)
    return LabLaunch(app, db, session, out, texts=texts)


def run_lab(args: argparse.Namespace) -> int:
    """Run the lab app for ``args`` (from ``mentalist study lab``); returns the exit status."""
    launch = build_lab(
        db_url=args.db,
        participant=args.participant,
        world=args.world,
        llm=args.llm,
        recordings=Path(args.recordings),
        minutes=args.minutes,
        instruments=args.instruments,
        settings=args.settings,
        seed=args.seed,
        language=args.language,
    )
    try:
        launch.app.run()
    finally:
        launch.close()
    # Printed on the participant's terminal: nothing about the frame, in the participant's language.
    print(launch.texts["stored"].format(participant=args.participant))
    return 0
