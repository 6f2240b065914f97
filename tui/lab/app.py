"""The lab app: the main app with the frame locked and never shown, then the questionnaire.

:class:`LabApp` is :class:`tui.app.MentalistApp` for a participant: the frame is the one the
study assigned (ctrl+t, the frame switcher and the palette's frame commands are gone); robot
turns carry no frame tag and no source marker; notices (model warming, fallbacks, recording
trouble) go to the recording, not to the screen; the status line shows only the place and the
time left; the BDI tables and the camera follow the study's settings. When the time is up, or
on ctrl+q, the session stops (its recording closes) and :class:`QuestionnaireScreen` opens.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import ClassVar

from textual.app import App
from textual.binding import Binding
from textual.command import Hit, Hits, Provider
from textual.containers import Horizontal, Vertical
from textual.css.query import NoMatches
from textual.widgets import Footer

from core.study.instruments import Instruments
from core.study.lab import LabAssignment, LabStudy
from core.study.lab_settings import LabSettings
from tui.app import AppConfig, MentalistApp
from tui.lab.questionnaire import QuestionnaireScreen
from tui.lab.widgets.lab_chat import LabChatPane
from tui.lab.widgets.lab_status import LabStatusBar
from tui.widgets.bdi_tables import BDITables
from tui.widgets.camera_view import CameraView
from tui.widgets.chat import ChatPane
from tui.widgets.plan_view import PlanView


class LabCommands(Provider):
    """The palette in the lab: the camera and stopping the robot; no frames, worlds or recording."""

    async def search(self, query: str) -> Hits:
        app = self.app
        assert isinstance(app, LabApp)
        matcher = self.matcher(query)
        entries = [("Stop the robot", app.action_stop_robot, "Ask the robot to stop")]
        if app.settings.show_camera:
            entries.append(("Show or hide the camera", app.action_toggle_camera, "The robot's front camera"))
        entries.append(("I am finished", app.action_finish, "Go on to the questions"))
        for label, callback, help_text in entries:
            score = matcher.match(label)
            if score > 0:
                yield Hit(score, matcher.highlight(label), callback, help=help_text)


class LabApp(MentalistApp, inherit_bindings=False):
    """The participant's app: chat live with the robot in the assigned frame, then the questionnaire."""

    CSS_PATH = "../app.tcss"  # the main app's layout (a path is relative to this module)
    TITLE = "robot study"
    COMMANDS: ClassVar = {LabCommands}
    BINDINGS: ClassVar = [
        Binding("ctrl+s", "stop_robot", "Stop robot"),
        Binding("ctrl+o", "toggle_camera", "Camera", show=False),
        Binding("ctrl+q", "finish", "I am finished", priority=True),
        Binding("ctrl+c", "finish", show=False, priority=True),
    ]

    def __init__(
        self,
        config: AppConfig,
        session,
        recording,
        lab: LabStudy,
        assignment: LabAssignment,
        instruments: Instruments,
        settings: LabSettings,
        minutes: float,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(config, session, recording)
        self.lab, self.assignment, self.instruments, self.settings = lab, assignment, instruments, settings
        self.minutes = minutes
        self.clock = clock  # wall seconds; a frozen clock keeps the snapshot's "time left" still
        self.started = clock()
        self.in_questionnaire = False

    def compose(self):
        yield LabStatusBar(id="status")
        with Horizontal(id="main"):
            with Vertical(id="left"):
                yield PlanView(self.world, show_lidar=self.settings.show_lidar, id="plan")
                yield CameraView(id="camera", classes="" if self.settings.show_camera else "hidden")
            with Vertical(id="right"):
                yield LabChatPane(id="chat")
                if self.settings.show_bdi:
                    yield BDITables(id="bdi")
        yield Footer()

    def on_mount(self) -> None:
        # Textual runs MentalistApp.on_mount after this one (handlers run for every class in the MRO).
        self._clock_timer = self.set_interval(1.0, self._guarded(self._tick_clock))
        self.call_after_refresh(self._guarded(self._tick_clock))

    def _attach(self, session) -> None:
        # As MentalistApp._attach, without the frame switcher, the backend's name and the notices.
        self.session = session
        self.world = session.core.world
        session.core.subscribe(self._on_core_event)
        session.start()
        self.sub_title = ""
        places = ", ".join(w.name for w in self.world.waypoints[:6])
        text = self.settings.welcome.format(place=self.world.waypoints[0].name, places=places)
        self.query_one(ChatPane).add_notice(text)

    def on_mentalist_app_session_update(self, message: MentalistApp.SessionUpdate) -> None:
        message.prevent_default()  # MentalistApp's handler would tag the turn and show the notices
        event = message.event
        try:
            chat = self.screen_stack[0].query_one(ChatPane)  # also while the palette is open
        except (NoMatches, IndexError):  # the app is closing
            return
        if event.kind == "utterance":
            self.utterances.append(event.data)
            chat.add_robot("", event.data["text"], "")
        elif event.kind == "user":
            chat.add_user(event.data["text"])
        elif event.kind == "token":
            chat.stream_token("", event.data["token"])
        elif event.kind == "token_reset":
            chat.reset_stream()
        # notices and frame events stay in the recording: they would cue the condition

    def _refresh_tables(self) -> None:
        if self.settings.show_bdi:
            agent = self.session.core.agent
            self.query_one(BDITables).show(agent.beliefs.all(), tuple(agent.desires), agent.intention)

    def _tick_clock(self) -> None:
        if self.in_questionnaire:
            return
        left = self.minutes * 60 - (self.clock() - self.started)
        if left <= 0:
            self.run_worker(self.action_finish(reason="time_up"), exclusive=True, group="finish")
        # the main screen's status line (the palette may be on top: then NoMatches, and the guard;
        # a tick during the app's shutdown finds no screen at all)
        if self.screen_stack:
            self.screen_stack[0].query_one(LabStatusBar).show_time(self.world.display_name, left)

    def action_toggle_camera(self) -> None:
        if self.settings.show_camera:
            super().action_toggle_camera()

    # The frame is locked: every way of switching it is a no-op here.
    def action_cycle_frame(self) -> None:
        pass

    def switch_frame(self, frame) -> None:
        pass

    def action_toggle_recording(self) -> None:
        pass

    async def action_finish(self, reason: str = "participant") -> None:
        """The live part is over: stop the session (closing its recording), open the questionnaire."""
        if self.in_questionnaire:
            if isinstance(self.screen, QuestionnaireScreen) and self.screen.finished:
                self.exit()
            return
        self.in_questionnaire = True
        for timer in [*self._refresh_timers, self._clock_timer]:
            timer.stop()
        await self.session.stop()
        self.lab.open_questionnaire(self.assignment.participant_id, reason)
        await self.push_screen(QuestionnaireScreen(self.lab, self.assignment, self.instruments, self.settings))

    async def action_quit(self) -> None:
        await self.action_finish()


class QuestionnaireApp(App):
    """A participant who comes back: straight to the first questionnaire page not stored."""

    TITLE = "robot study"
    COMMANDS: ClassVar = set()
    ENABLE_COMMAND_PALETTE = False
    BINDINGS: ClassVar = [Binding("ctrl+q", "close", show=False, priority=True), Binding("ctrl+c", "close", show=False)]

    def __init__(
        self, lab: LabStudy, assignment: LabAssignment, instruments: Instruments, settings: LabSettings
    ) -> None:
        super().__init__()
        self.questionnaire = QuestionnaireScreen(lab, assignment, instruments, settings)

    def on_mount(self) -> None:
        self.push_screen(self.questionnaire)

    def action_close(self) -> None:
        # Only once every page is stored; before that the questions stay on screen.
        if self.questionnaire.finished:
            self.exit()
