"""The composition root: every session — the app's, a scripted run's, a benchmark's, a study's — is built here.

:func:`build_session` takes a :class:`SessionConfig` (and, optionally, a language backend
built by the caller) and wires the world, the robot, the language backend, the frame policy
and the recorder into a :class:`~core.session.session.Session`. A recording's metadata is
made in one place, :func:`recording_metadata`, from the session's own backend, whether the
recording starts with the session or later (:func:`start_recording`).
"""

from __future__ import annotations

import importlib.util
import platform
import time
from dataclasses import dataclass
from importlib import metadata as importlib_metadata
from pathlib import Path

from core.language.backends import make_backend
from core.language.interfaces import LanguageBackend
from core.language.types import Frame
from core.nav.robot import Robot, RobotConfig
from core.paths import new_recording_path
from core.recording.interfaces import SessionRecorder
from core.session.cycle import SessionCore
from core.session.policy import FramePolicy
from core.session.session import Session
from core.sim import renderer as render_choice
from core.sim.renderer import RendererChoice
from core.world import load_world

FAST_TIMEOUT = 60.0  # s a model call may take in a fast scripted run
FRAMES = ",".join(f.value for f in Frame)


@dataclass(frozen=True)
class SessionConfig:
    """What a session is made of; the defaults are the app's."""

    world: str = "bookstore"
    seed: int = 0
    frame: str = "intentional"  # a frame's name (aliases ok), or "draw": drawn from the seed
    llm: str = "auto"  # the language backend's spec (core.language.backends), when none is passed in
    record_to: Path | None = None  # the recording's file; None records nothing
    transcript: Path | None = None  # a JSONL copy of the transcript
    scenario: str = ""  # the scripted scenario's name, for the recording's metadata
    realtime: bool = True  # paced to the wall clock; False: as fast as possible
    speed: float = 1.0  # times real time, when paced
    paused: bool = False  # start with the sim held (the app's snapshot tests)
    # A fast scripted run waits for the model anyway: its calls get FAST_TIMEOUT and a cold
    # prompt is waited for rather than answered by the rules.
    wait_for_model: bool = False
    renderer: str = "auto"  # the camera's: "auto" (EGL where it starts), "egl" or "tiny" (core.sim.renderer)
    # False: moderngl (where "auto" means it and it is installed) is taken without its probe, which
    # runs at the camera's first image instead (the app, whose camera pane starts hidden: the probe's
    # GL context costs ~0.3 s and ~150 MB before the first screen otherwise). Where it then fails, the
    # camera falls back to TinyRenderer, with the notice.
    probe_renderer: bool = True
    # Added to the recording's metadata: a study's pseudonymous participant and assigned frame.
    metadata: tuple[tuple[str, str], ...] = ()
    # The robot's language (core.language.locale): another than English is said by the narrator in it
    # (the rules' phrasings.<language>.toml or the model's prompts), and the user's words are read by
    # the rules interpreter in it (prompts/rules_cues.<language>.toml), whatever the backend.
    language: str = "en"


def _speak(backend: LanguageBackend, language: str) -> None:
    """The backend's narrator in ``language``: the model's prompts of that language, or the rules' phrasings;
    and its command layer the rules interpreter in ``language``, whatever the backend (a model's command
    prompt and the semantic layer read English)."""
    from core.language.locale import check_language
    from core.language.rules.interpreter import RulesInterpreter

    backend.narrator = backend.narrator.in_language(check_language(language))  # type: ignore[misc]
    backend.interpreter = RulesInterpreter(language)
    backend.notes.append(f"the robot speaks {language}: prompts/*.{language}.* (its prompts, phrasings and lexicons)")
    backend.notes.append(f"commands are read in {language} by the rules (prompts/rules_cues.{language}.toml)")


def build_session(config: SessionConfig, backend: LanguageBackend | None = None) -> Session:
    """The session of ``config``, ready to start (or to tick through ``.core``).

    ``backend`` is the language backend to use (built from ``config.llm`` when None); the
    session owns it from here and closes it. Raises WorldError, BackendError or ValueError
    (an unknown frame) with a message for the user.
    """
    world = load_world(config.world)
    if config.language != "en":
        world.check_names(config.language)  # the robot names the places in the language: every one has a name
    policy = FramePolicy(config.frame, config.seed)
    if backend is None:
        timeouts = {"decision_timeout": FAST_TIMEOUT, "narration_timeout": FAST_TIMEOUT}
        backend = make_backend(config.llm, **(timeouts if config.wait_for_model else {}))
    if config.language != "en":
        _speak(backend, config.language)
    if config.wait_for_model:
        _wait_for_cold_prompts(backend)
    # The robot first: its camera's renderer (EGL may fall back to TinyRenderer) is in the metadata.
    renderer, unprobed = _camera_renderer(config)
    robot = Robot(world, RobotConfig(seed=config.seed, renderer=renderer))
    recorder = None
    if config.record_to is not None:
        meta = recording_metadata(
            world.name,
            config.seed,
            policy.initial,
            policy.mode,
            backend,
            scenario=config.scenario,
            renderer=robot.sim.renderer,
        )
        language = {"language": config.language} if config.language != "en" else {}
        recorder = _open_recorder(Path(config.record_to), meta | language | dict(config.metadata))
    core = SessionCore(
        world,
        backend,
        seed=config.seed,
        frame=config.frame,
        recorder=recorder,
        transcript=config.transcript,
        robot=robot,
    )
    core.camera_unprobed = unprobed
    session = Session(core, realtime=config.realtime, speed=config.speed)
    session.paused = config.paused
    if config.wait_for_model:
        session.decision_timeout = session.narration_timeout = FAST_TIMEOUT + 5
    return session


def _camera_renderer(config: SessionConfig) -> tuple[str | RendererChoice, bool]:
    """The camera's renderer for the robot, and whether it is moderngl taken without its probe
    (``config.probe_renderer`` False, moderngl wanted and installed): the session probes it at the
    first image (:meth:`~core.session.cycle.SessionCore.camera_image`)."""
    if config.probe_renderer:
        return config.renderer, False
    if render_choice.wanted(config.renderer) not in ("auto", "moderngl"):
        return config.renderer, False
    if importlib.util.find_spec("moderngl") is None:  # choose() says why at the start, as before
        return config.renderer, False
    return RendererChoice("moderngl"), True


def build_core(
    world: str,
    *,
    seed: int,
    frame: str,
    backend: LanguageBackend,
    out: str | Path | None = None,
    transcript: str | Path | None = None,
    scenario: str = "",
    renderer: str = "tiny",
) -> SessionCore:
    """The core of :func:`build_session` alone, for code that ticks it itself (tests, benchmarks).

    ``renderer`` is the camera's (see core.sim.renderer); TinyRenderer unless asked.
    """
    config = SessionConfig(
        world,
        seed,
        frame,
        record_to=Path(out) if out is not None else None,
        transcript=Path(transcript) if transcript is not None else None,
        scenario=scenario,
        renderer=renderer,
    )
    return build_session(config, backend).core


def recording_metadata(
    world: str,
    seed: int,
    frame: Frame,
    policy: str,
    backend: LanguageBackend,
    scenario: str = "",
    renderer: str = "tiny",
) -> dict[str, str]:
    """The recording's metadata record: what a study needs to reproduce the session.

    ``frame`` is the frame the recording starts in and ``policy`` how the session's frame was
    chosen (fixed or drawn); the language backend, its model and the model's sha256 are the
    session's own; ``renderer`` is the one the robot's camera uses ("egl" or "tiny").
    """
    return {
        "world": world,
        "seed": str(seed),
        "frame": frame.value,
        "frame_policy": policy,
        "frames": FRAMES,
        "language_backend": backend.name,
        "language_model": backend.model,
        "language_model_sha256": backend.model_hash,
        "scenario": scenario,
        "renderer": renderer,  # the camera's: "egl" (lit, with shadows) or "tiny" (the fallback)
        "mentalist_version": _version("mentalist"),
        "pybullet_version": _version("pybullet"),
        "mcap_version": _version("mcap"),
        "python_version": platform.python_version(),
        "created_unix": f"{time.time():.0f}",
    }


def start_recording(core: SessionCore, path: Path, scenario: str = "") -> None:
    """Start recording a running session to ``path``, with the metadata its own backend gives."""
    meta = recording_metadata(
        core.world.name,
        core.seed,
        core.frame,
        core.policy.mode,
        core.language,
        scenario,
        renderer=core.robot.sim.renderer,
    )
    core.attach_recorder(_open_recorder(path, meta))


def recording_path(directory: Path, world: str) -> Path:
    """A new timestamped file name in ``directory``; never one that exists (two recordings in one second)."""
    return new_recording_path(directory, "session", world)


def _open_recorder(path: Path, metadata: dict[str, str]) -> SessionRecorder:
    from core.recording.writer import Recorder

    path.parent.mkdir(parents=True, exist_ok=True)
    return Recorder(path, metadata)


def _wait_for_cold_prompts(backend: LanguageBackend) -> None:
    # As fast as possible the sim waits for the model anyway: let it take the time a cold
    # prompt needs instead of falling back to the rules.
    backend.interpreter.wait_cold = True
    backend.narrator.wait_cold = True


def _version(pkg: str) -> str:
    try:
        return importlib_metadata.version(pkg)
    except importlib_metadata.PackageNotFoundError:
        return "not installed"
