"""The lab app: the main app with the frame locked and never shown, then the questionnaire.

:class:`LabApp` is :class:`tui.app.MentalistApp` for a participant: the frame is the one the
study assigned (ctrl+t, the frame switcher and the palette's frame commands are gone); robot
turns carry no frame tag and no source marker; notices (model warming, fallbacks, recording
trouble) go to the recording, not to the screen; the status line shows only the place and the
time left; the BDI tables and the camera follow the study's settings. When the time is up, or
on ctrl+q, the session stops (its recording closes) and :class:`QuestionnaireScreen` opens.

Every word of the lab's own on the screen (the title, the keys and the palette's commands, the
status line, the chat's names, the questionnaire's buttons, hints and errors) is ``texts``: the
``[lab]`` table of the study language's catalogue (``web/locales/<code>.toml``, :func:`web.catalogue.lab_texts`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import ClassVar

from textual.app import App
from textual.binding import Binding, BindingsMap
from textual.command import CommandPalette, Hit, Hits, Provider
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

# Each key's description in the footer: the catalogue's key for its action.
KEY_TEXTS = {
    "stop_robot": "stop_key",
    "toggle_camera": "camera_key",
    "finish": "finish_key",
    "command_palette": "palette_key",
}


def translated_bindings(bindings: BindingsMap, texts: dict[str, str]) -> BindingsMap:
    """``bindings`` with each description (and the palette's tooltip) in the language of ``texts``."""
    out = BindingsMap()
    for key, found in bindings.key_to_bindings.items():
        out.key_to_bindings[key] = [
            dataclasses.replace(
                b,
                description=texts[KEY_TEXTS[b.action]] if b.action in KEY_TEXTS and b.description else b.description,
                tooltip=texts["palette_help"] if b.action == "command_palette" else b.tooltip,
            )
            for b in found
        ]
    return out


class LabCommands(Provider):
    """The palette in the lab: the camera and stopping the robot; no frames, worlds or recording.

    Every command is listed, the best matches first: the palette never says (in Textual's own
    English) that nothing matched."""

    async def search(self, query: str) -> Hits:
        app = self.app
        assert isinstance(app, LabApp)
        t = app.texts
        matcher = self.matcher(query)
        entries = [(t["command_stop"], app.action_stop_robot, t["command_stop_help"])]
        if app.settings.show_camera:
            entries.append((t["command_camera"], app.action_toggle_camera, t["command_camera_help"]))
        entries.append((t["command_finish"], app.action_finish, t["command_finish_help"]))
        scored = [(matcher.match(label), label, callback, help_text) for label, callback, help_text in entries]
        if not any(score > 0 for score, *_ in scored):
            scored = [(0.01, label, callback, help_text) for _, label, callback, help_text in scored]
        for score, label, callback, help_text in scored:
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
        texts: dict[str, str],
        clock: Callable[[], float] = time.monotonic,
        language: str = "en",
    ) -> None:
        super().__init__(config, session, recording)
        self.lab, self.assignment, self.instruments, self.settings = lab, assignment, instruments, settings
        self.texts = texts  # the [lab] texts of the study's language
        self.language = language
        self.title = texts["title"]
        self._bindings = translated_bindings(self._bindings, texts)
        self.minutes = minutes
        self.clock = clock  # wall seconds; a frozen clock keeps the snapshot's "time left" still
        self.started = clock()
        self.in_questionnaire = False

    def compose(self):
        yield LabStatusBar(self.texts, id="status")
        with Horizontal(id="main"):
            with Vertical(id="left"):
                yield PlanView(self.world, show_lidar=self.settings.show_lidar, id="plan")
                yield CameraView(id="camera", classes="" if self.settings.show_camera else "hidden")
            with Vertical(id="right"):
                yield LabChatPane(self.texts, id="chat")
                if self.settings.show_bdi:
                    yield BDITables(id="bdi")
        yield Footer()

    def on_mount(self) -> None:
        # Textual runs MentalistApp.on_mount after this one (handlers run for every class in the MRO).
        self._clock_timer = self.set_interval(1.0, self._guarded(self._tick_clock))
        self.call_after_refresh(self._guarded(self._tick_clock))
        self.call_after_refresh(self._name_camera)

    def _name_camera(self) -> None:
        # after CameraView's own on_mount, which names it in English
        self.query_one(CameraView).border_title = self.texts["camera"]

    def action_command_palette(self) -> None:
        if not CommandPalette.is_open(self):
            self.push_screen(CommandPalette(id="--command-palette", placeholder=self.texts["search"]))

    def _attach(self, session) -> None:
        # As MentalistApp._attach, without the frame switcher, the backend's name and the notices.
        self.session = session
        self.world = session.core.world
        session.core.subscribe(self._on_core_event)
        session.start()
        self.sub_title = ""
        # The places by their names in the study's language: the command layer reads that language.
        names = self.world.names_in(self.language) if self.language != "en" else {}
        named = [names.get(w.id, w.name) for w in self.world.waypoints]
        places = ", ".join(named[:6])
        welcome = self.settings.welcome or self.texts["welcome"]
        text = welcome.format(place=named[0], places=places)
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
            self.screen_stack[0].query_one(LabStatusBar).show_time(self._world_name(), left)

    def _world_name(self) -> str:
        # the world's name in the language (its [names.<code>] table), as the places of the welcome
        named = self.world.names_in(self.language).get("world") if self.language != "en" else None
        return named[:1].upper() + named[1:] if named else self.world.display_name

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
        await self.push_screen(
            QuestionnaireScreen(self.lab, self.assignment, self.instruments, self.settings, self.texts)
        )

    async def action_quit(self) -> None:
        await self.action_finish()


class QuestionnaireApp(App):
    """A participant who comes back: straight to the first questionnaire page not stored."""

    TITLE = "robot study"
    COMMANDS: ClassVar = set()
    ENABLE_COMMAND_PALETTE = False
    BINDINGS: ClassVar = [Binding("ctrl+q", "close", show=False, priority=True), Binding("ctrl+c", "close", show=False)]

    def __init__(
        self,
        lab: LabStudy,
        assignment: LabAssignment,
        instruments: Instruments,
        settings: LabSettings,
        texts: dict[str, str],
    ) -> None:
        super().__init__()
        self.title = texts["title"]
        self.questionnaire = QuestionnaireScreen(lab, assignment, instruments, settings, texts)

    def on_mount(self) -> None:
        self.push_screen(self.questionnaire)

    def action_close(self) -> None:
        # Only once every page is stored; before that the questions stay on screen.
        if self.questionnaire.finished:
            self.exit()
