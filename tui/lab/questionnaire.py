"""The lab questionnaire: the web study's instruments, page by page, keyboard only, each page committed.

Pages: the IST slider, the Godspeed rows (with the attention check among them), the free-text
"why", then the debrief. Tab moves between questions, the arrow keys (or digits) answer, Enter
on "Continue" stores the page in the study database before the next one opens; a participant
who comes back (the same ``--participant``) starts at the first page not stored. The texts are
the instruments' (of the study's language) and the lab catalogue's (``texts``: buttons, hints,
what is refused); a refusal of the core is logged, and the participant told to ask the researcher.
"""

from __future__ import annotations

import logging
import time
from typing import ClassVar

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, VerticalScroll
from textual.screen import Screen
from textual.widgets import Button, Static, TextArea

from core.study.instruments import Instruments
from core.study.lab import PAGES, LabAssignment, LabError, LabStudy
from core.study.lab_settings import LabSettings
from tui.lab.widgets.differential import Differential
from tui.lab.widgets.ist_slider import IstSlider

log = logging.getLogger(__name__)


class QuestionnaireScreen(Screen):
    """The questionnaire for one lab participant."""

    DEFAULT_CSS = """
    QuestionnaireScreen { align: center top; }
    #q-body { width: 100; max-width: 100%; height: 1fr; padding: 1 2; }
    #q-body > Static { margin: 0 0 1 0; }
    .q-sentences { height: auto; margin: 0 0 1 0; }
    .q-sentences > Static { width: 1fr; padding: 0 1; border: round $panel; height: auto; }
    #q-error { color: $error; height: auto; }
    #q-why { height: 8; }
    Button { margin: 1 0 0 0; }
    """
    BINDINGS: ClassVar = [Binding("escape", "nothing", show=False)]  # no way back to the chat

    def __init__(
        self,
        lab: LabStudy,
        assignment: LabAssignment,
        instruments: Instruments,
        settings: LabSettings,
        texts: dict[str, str],
    ) -> None:
        super().__init__()
        self.lab, self.assignment, self.ins, self.settings = lab, assignment, instruments, settings
        self.texts = texts
        self.layout_ = lab.layout(assignment)
        self.answered = set(assignment.answered)
        self.page = self._next_page()
        self.shown_at = time.monotonic()
        self.finished = False

    def _next_page(self) -> str:
        return next((p for p in PAGES if p not in self.answered), "done")

    def compose(self) -> ComposeResult:
        yield VerticalScroll(id="q-body")

    async def on_mount(self) -> None:
        await self._show()

    def action_nothing(self) -> None:
        pass

    async def _show(self) -> None:
        body = self.query_one("#q-body", VerticalScroll)
        await body.remove_children()
        self.shown_at = time.monotonic()
        if self.page == "done":
            self._finish()
            done = self.settings.done or self.texts["done"]
            await body.mount(Static(Text(self.ins.pages["debrief"])), Static(Text(done, style="bold")))
            await body.mount(Button(self.texts["close"], id="q-close", variant="primary"))
            self.query_one("#q-close").focus()
            return
        widgets = getattr(self, f"_page_{self.page}")()
        next_button = Button(self.texts["continue"], id="q-next", variant="primary")
        await body.mount(*widgets, Static("", id="q-error"), next_button)
        self.call_after_refresh(self._focus_first)

    def _focus_first(self) -> None:
        for w in self.query("IstSlider, Differential, TextArea"):
            w.focus()
            return

    def _page_ist(self) -> list:
        lay, ist = self.layout_, self.ins.ist
        return [
            Static(Text(self.settings.questionnaire_intro or self.texts["questionnaire_intro"], style="dim")),
            Static(Text(ist["prompt"], style="bold")),
            Horizontal(Static(Text(lay["ist_left"])), Static(Text(lay["ist_right"])), classes="q-sentences"),
            IstSlider(ist["min"], ist["max"], ist["start"], id="q-slider"),
            Static(Text(self.texts["slider_hint"], style="dim")),
        ]

    def _page_godspeed(self) -> list:
        rows = [
            Differential(r["left"], r["right"], self.ins.points, pole_width=44 if not r["right"] else 18,
                         id=f"q-row-{i}")
            for i, r in enumerate(self.layout_["rows"])
        ]  # fmt: skip
        hint = Static(Text(self.texts["rows_hint"].format(points=self.ins.points), style="dim"))
        return [Static(Text(self.ins.godspeed_prompt, style="bold")), hint, *rows]

    def _page_why(self) -> list:
        area = TextArea(id="q-why", soft_wrap=True, tab_behavior="focus")
        return [Static(Text(self.ins.why_prompt, style="bold")), area,
                Static(Text(self.texts["why_hint"], style="dim"))]  # fmt: skip

    def _error(self, text: str) -> None:
        self.query_one("#q-error", Static).update(Text(text))

    async def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        if event.button.id == "q-close":
            self.app.exit()
            return
        rt = round((time.monotonic() - self.shown_at) * 1000)
        try:
            if self.page == "ist":
                slider = self.query_one(IstSlider)
                if slider.first_move_ms is None:
                    self._error(self.texts["move_slider"])
                    return
                self.lab.save_slider(self.assignment, slider.value, slider.first_move_ms, rt)
            elif self.page == "godspeed":
                marks = [row.mark for row in self.query(Differential)]
                if any(m is None for m in marks):
                    self._error(self.texts["every_row"])
                    return
                self.lab.save_godspeed(self.assignment, [int(m) for m in marks if m is not None], rt)
            elif self.page == "why":
                text = self.query_one(TextArea).text
                if len(text) > self.ins.why_max_chars:
                    self._error(self.texts["too_long"].format(max=self.ins.why_max_chars))
                    return
                self.lab.save_why(self.assignment, text, rt)
        except LabError as exc:
            log.warning("lab questionnaire, page %s: %s", self.page, exc)  # the researcher's, not the screen's
            self._error(self.texts["error"])
            return
        self.answered.add(self.page)
        self.page = self._next_page()
        await self._show()

    def _finish(self) -> None:
        if not self.finished:
            self.lab.finish(self.assignment)
            self.finished = True
