"""The Textual app: chat with the robot, watch the plan view, see its BDI state, switch frames live.

The app owns no robot logic: it runs a :class:`core.session.session.Session` (built by
:func:`core.session.builder.build_session`) as asyncio tasks in its own event loop,
subscribes to the core's events and renders them. It reads the session only through its
read-only :class:`core.session.view.SessionView`. High-rate state (every 20 Hz tick) is
read by timers, "latest only"; discrete events (utterances, notices, frame changes) become
Textual messages.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from textual import work
from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.command import Hit, Hits, Provider
from textual.containers import Horizontal, Vertical
from textual.css.query import NoMatches
from textual.message import Message
from textual.widgets import Footer

from core.language.interfaces import LanguageBackend
from core.language.types import Frame
from core.paths import RECORDINGS
from core.session.builder import SessionConfig, build_session, recording_path, start_recording
from core.session.events import SessionEvent
from core.session.session import Session
from core.sim import quiet
from core.world import load_world, world_names
from tui.widgets.bdi_tables import BDITables
from tui.widgets.camera_view import CameraView
from tui.widgets.chat import ChatPane
from tui.widgets.frame_switcher import FrameSwitcher
from tui.widgets.plan_view import PlanState, PlanView
from tui.widgets.status_bar import StatusBar


@dataclass
class AppConfig:
    world: str = "bookstore"
    frame: str = "intentional"
    llm: str = "auto"
    seed: int = 0
    record: bool = True
    recordings_dir: Path = RECORDINGS
    realtime: bool = True
    speed: float = 1.0
    show_lidar: bool = False
    paused: bool = False  # start with the sim held (snapshot tests)
    renderer: str = "auto"  # the camera pane's: EGL where it starts (core.sim.renderer)
    language: str = "en"  # the robot's words (core.language.locale): another is said by its phrasings


def app_session(config: AppConfig, backend: LanguageBackend | None = None) -> tuple[Session, Path | None]:
    """The session the app runs and its recording (built before the screen is drawn, so nothing prints over it)."""
    out = recording_path(config.recordings_dir, config.world) if config.record else None
    session_config = SessionConfig(
        config.world,
        config.seed,
        config.frame,
        llm=config.llm,
        record_to=out,
        realtime=config.realtime,
        speed=config.speed,
        paused=config.paused,
        renderer=config.renderer,
        language=config.language,
        probe_renderer=False,  # the camera pane starts hidden: its renderer is probed when first shown
    )
    return build_session(session_config, backend), out


class MentalistCommands(Provider):
    """Command palette entries: change world, toggle recording, camera, lidar."""

    async def search(self, query: str) -> Hits:
        app = self.app
        assert isinstance(app, MentalistApp)
        matcher = self.matcher(query)
        entries: list[tuple[str, Callable[[], object], str]] = [
            (f"Change world: {name}", lambda n=name: app.change_world(n), f"Restart the session in {name}")
            for name in world_names()
        ]
        entries += [
            ("Toggle recording", app.action_toggle_recording, "Stop or start recording to recordings/"),
            ("Show front camera", app.action_toggle_camera, "Show or hide the robot's camera view"),
            ("Toggle lidar hits", app.action_toggle_lidar, "Draw the lidar returns on the plan view"),
        ] + [(f"Frame: {f.value}", lambda f=f: app.switch_frame(f), "Switch the explanation frame") for f in Frame]
        for label, callback, help_text in entries:
            score = matcher.match(label)
            if score > 0:
                yield Hit(score, matcher.highlight(label), callback, help=help_text)


class MentalistApp(App):
    """mentalist: a terminal robot companion."""

    CSS_PATH = "app.tcss"
    TITLE = "mentalist"
    COMMANDS = App.COMMANDS | {MentalistCommands}
    BINDINGS: ClassVar = [
        Binding("ctrl+t", "cycle_frame", "Next frame", priority=True),
        Binding("ctrl+o", "toggle_camera", "Camera"),
        Binding("ctrl+l", "toggle_lidar", "Lidar"),
        Binding("ctrl+s", "stop_robot", "Stop robot"),
        Binding("ctrl+q", "quit", "Quit", priority=True),
        Binding("ctrl+c", "quit", "Quit", show=False, priority=True),
    ]
    PLAN_HZ = 20  # the target is >= 15 redraws/s; timers jitter under load
    GC_SETTLE_S = 0.5  # s after the first screen: the start-up's one collection, when the user reads it
    TABLE_HZ = 4
    CAMERA_HZ = 2

    class SessionUpdate(Message):
        """A discrete session event (utterance, user line, notice, frame change)."""

        def __init__(self, event: SessionEvent) -> None:
            self.event = event
            """The core's event."""
            super().__init__()

    def __init__(
        self, config: AppConfig | None = None, session: Session | None = None, recording: Path | None = None
    ) -> None:
        super().__init__()
        self.config = config or AppConfig()
        if session is None:
            session, recording = app_session(self.config)
        self.session = session
        self.recording = recording
        self.world = session.view.world
        self._trail: list[tuple[float, float]] = []
        self._last_trail_t = -1.0
        self.utterances: list[dict] = []
        self._settle_gc = False  # run_app held the garbage collector for the start-up: let it go after the first screen

    # ---- layout ---------------------------------------------------------
    def compose(self) -> ComposeResult:
        yield StatusBar(id="status")
        with Horizontal(id="main"):
            with Vertical(id="left"):
                yield PlanView(self.world, show_lidar=self.config.show_lidar, id="plan")
                yield CameraView(id="camera", classes="hidden")
            with Vertical(id="right"):
                yield FrameSwitcher(self.session.view.frame, id="frames")
                yield ChatPane(id="chat")
                yield BDITables(id="bdi")
        yield Footer()

    def on_mount(self) -> None:
        quiet.enabled = False  # the screen is ours now
        self._attach(self.session)
        self._refresh_timers = [
            self.set_interval(1 / self.PLAN_HZ, self._guarded(self._refresh_plan)),
            self.set_interval(1 / self.TABLE_HZ, self._guarded(self._refresh_tables)),
            self.set_interval(1 / self.CAMERA_HZ, self._guarded(self._refresh_camera)),
        ]
        self.query_one(ChatPane).query_one("#chat-input").focus()
        if self._settle_gc:
            self.call_after_refresh(lambda: self.set_timer(self.GC_SETTLE_S, _settle_gc))

    def _guarded(self, refresh: Callable[[], None]) -> Callable[[], None]:
        """A timer callback that stays quiet while the screen is being torn down."""

        def run() -> None:
            with contextlib.suppress(NoMatches):
                refresh()

        return run

    def _attach(self, session: Session) -> None:
        self.session = session
        view = session.view
        self.world = view.world
        session.core.subscribe(self._on_core_event)
        session.start()
        self.sub_title = f"{self.world.display_name} - {view.backend}"
        self.query_one(FrameSwitcher).show(view.frame)
        chat = self.query_one(ChatPane)
        places = ", ".join(w.name for w in self.world.waypoints[:6])
        chat.add_notice(
            f"{self.world.display_name}: try 'Go to the {self.world.waypoints[0].name}' or "
            f"'What is your state?'. Places: {places}, ..."
        )
        for text in view.notices:
            chat.add_notice(text)

    def _on_core_event(self, event: SessionEvent) -> None:
        # Called inside the session's tasks (same event loop): ticks are kept as
        # "latest only" for the timers; everything else becomes a message.
        if event.kind in ("tick", "transition"):
            return
        self.post_message(self.SessionUpdate(event))

    def on_mentalist_app_session_update(self, message: SessionUpdate) -> None:
        event = message.event
        chat = self.query_one(ChatPane)
        if event.kind == "utterance":
            self.utterances.append(event.data)
            chat.add_robot(event.data["frame"], event.data["text"], event.data.get("source", ""))
        elif event.kind == "user":
            chat.add_user(event.data["text"])
        elif event.kind == "notice":
            chat.add_notice(event.data["text"])
            if event.data.get("level") == "error":
                self.notify(event.data["text"], severity="error")
        elif event.kind == "frame":
            self.query_one(FrameSwitcher).show(Frame.parse(event.data["frame"]))
            chat.add_notice(f"frame: {event.data['frame']} (applies from the next utterance)")
        elif event.kind == "token":
            chat.stream_token(event.data["frame"], event.data["token"])
        elif event.kind == "token_reset":
            chat.reset_stream()

    # ---- input ----------------------------------------------------------
    def on_chat_pane_submitted(self, message: ChatPane.Submitted) -> None:
        self.session.submit(message.text)

    def on_frame_switcher_chosen(self, message: FrameSwitcher.Chosen) -> None:
        self.switch_frame(message.frame)
        self.query_one("#chat-input").focus()  # keep typing where you were

    def switch_frame(self, frame: Frame) -> None:
        self.session.core.set_frame(frame, cause="user")

    def action_cycle_frame(self) -> None:
        self.switch_frame(self.session.view.frame.next())

    def action_stop_robot(self) -> None:
        self.session.submit("stop")

    def action_toggle_camera(self) -> None:
        self.query_one(CameraView).toggle_class("hidden")

    def action_toggle_lidar(self) -> None:
        plan = self.query_one(PlanView)
        plan.show_lidar = not plan.show_lidar

    def action_toggle_recording(self) -> None:
        if self.session.view.recording:
            self.session.core.detach_recorder()
            self.notify(f"recording stopped: {self.recording}")
            self.recording = None
        else:
            path = recording_path(self.config.recordings_dir, self.world.name)
            start_recording(self.session.core, path)  # the metadata names the camera's renderer too
            self.recording = path
            self.notify(f"recording to {path}")

    @work(exclusive=True, group="world")
    async def change_world(self, name: str) -> None:
        """Stop this session (finalizing its recording) and start a new one in ``name``."""
        old = self.session
        await old.stop()
        self.config.world = name
        self.config.frame = old.view.frame.value
        session, self.recording = app_session(self.config)
        self._trail = []
        self.query_one(PlanView).set_world(session.view.world)
        self._attach(session)

    # ---- timers ---------------------------------------------------------
    def _refresh_plan(self) -> None:
        view = self.session.view
        pose = view.pose
        if view.time - self._last_trail_t >= 0.25:
            self._trail.append((pose.x, pose.y))
            self._last_trail_t = view.time
            self._trail = self._trail[-800:]
        plan_view = self.query_one(PlanView)
        hits = view.lidar_hits(every=3) if plan_view.show_lidar else []
        plan_view.update_state(PlanState(pose.x, pose.y, pose.yaw, view.plan, list(self._trail), hits, view.target))

    def _refresh_tables(self) -> None:
        # The tables and the status bar change slowly to the eye: 4 Hz keeps the CPU for the map.
        view = self.session.view
        self.query_one(BDITables).show(view.beliefs, view.desires, view.intention)
        snap = view.snapshot()
        self.query_one(StatusBar).show(
            world=self.world.name,
            t=view.time,
            rtf=self.session.real_time_factor,
            nav=snap.nav.status,
            distance=snap.nav.distance_remaining,
            eta=snap.nav.eta,
            backend=view.backend,
            recording=self.recording.name if self.recording and view.recording else None,
        )

    def _refresh_camera(self) -> None:
        camera = self.query_one(CameraView)
        if not camera.has_class("hidden"):
            camera.show(self.session.view.camera_image(96, 72))

    async def action_quit(self) -> None:
        for timer in self._refresh_timers:
            timer.stop()
        await self.session.stop()
        self.exit()

    async def on_unmount(self) -> None:
        # Also on ctrl+c and errors: the recording is finalized whatever ends the app.
        await self.session.stop()


def _settle_gc() -> None:
    """Let the collector go that ``mentalist run`` held for the start-up (tui.cli.app).

    The imports and the session make ~190,000 long-lived objects; the collector walked them again
    and again on the way to the first screen (~300 collections, 0.2-0.4 s of a launch on the 2-core
    machine). After the first screen, one collection frees the start-up's garbage and what lives on
    is frozen (:func:`gc.freeze`), so that later collections, while the user types, skip it.
    """
    gc.collect()
    gc.freeze()
    gc.enable()


def run_app(config: AppConfig) -> int:
    """Open the app; returns the exit status."""
    held = not gc.isenabled()
    try:
        load_world(config.world)  # a bad world name fails here, before the screen is taken
        session, recording = app_session(config)
        app = MentalistApp(config, session, recording)
        app._settle_gc = held
    except BaseException:
        if held:
            gc.enable()
        raise
    try:
        app.run()
    finally:
        if held and not gc.isenabled():  # the app ended before its first screen
            gc.enable()
        session.core.close()
    if recording:
        print(f"recording: {recording}")
    return 0
