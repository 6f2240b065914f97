"""The model-backed narrator: a snapshot said in the active frame, generated, guarded, with a rules fallback.

:class:`LLMNarrator` says a snapshot in the active frame. The frame prompts are
editable files (``prompts/llm_narrator_FRAME.txt``), the facts go in as lines with
the numbers already formatted (:func:`~core.language.llm.prompts.narration_user_turn`),
and every finished text passes the guard (:func:`~core.language.llm.guard.guard`)
or is refused: retries (another opening first), then the rules narrator's line.
Refused generations are kept in ``Utterance.rejected``. Every call has a deadline; any failure gives the
rules' line for that call and a notice.
"""

from __future__ import annotations

import copy
import logging
import random
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace

from core.language.interfaces import Engine
from core.language.llm.generation import Generation
from core.language.llm.guard import MAX_SENTENCES, guard, partial_problem, sentence_ends, tidy
from core.language.llm.prompts import (
    PLACEHOLDER,
    lead_settings,
    llm_settings,
    narration_head,
    narration_user_turn,
    narrator_prompt,
    skip_cold,
)
from core.language.llm.variety import choose_lead
from core.language.notices import Notices
from core.language.rules.narrator import RulesNarrator, snapshot_fields
from core.language.types import Decision, Frame, NarrationStream, Snapshot, Utterance
from core.language.wording import names_said, written
from core.nav.status import ACTIVE_STATUSES

log = logging.getLogger(__name__)

CANCELED = "canceled"  # the reason recorded for a narration a new command superseded
NARRATE = "narrate"  # the engine job tag of a narration: one engine may serve both layers
MIN_RETRY_S = 1.0  # a retry needs at least this much of the narration's budget
LATE_RETRY_S = 5.0  # a second retry only while the line has taken less than this (a slow line is worse)


class LLMNarrator:
    """Snapshot + situation + frame -> :class:`Utterance`, generated, guarded, with a rules fallback.

    ``source`` is ``llm`` for a generation the guard accepted, ``fallback`` for
    the rules narrator's line after refusals or a failure (``rejected`` says
    why), ``rules`` for situations the model never narrates (refused input).
    """

    STOP = ("\n", "SITUATION", "FACTS:", "<|im_end|>")

    def __init__(
        self,
        engine: Engine,
        *,
        timeout: float = 8.0,
        first_token_timeout: float | None = None,
        retries: int = 2,
        max_tokens: int = 60,
        temperatures: Sequence[float] = (0.0, 0.7),
        notices: Notices | None = None,
        rules: RulesNarrator | None = None,
        label: str = "language model",
        wait_cold: bool = False,
        avoid_recent: bool = True,
        language: str = "en",
    ) -> None:
        self.engine = engine
        self.wait_cold = wait_cold  # see LLMInterpreter
        self.timeout = timeout
        self.first_token_timeout = first_token_timeout
        self.retries = retries
        self.max_tokens = max_tokens
        self.temperatures = tuple(temperatures)
        self.notices = notices or Notices()
        # The line's language: its prompts (llm_narrator_FRAME.<language>.txt), leads, guard and fallback phrasings.
        self.language = language
        self.rules = rules or RulesNarrator(language=language)
        self.label = label
        # Keep a line's wording away from the session's recent lines (core.language.llm.variety).
        self.avoid_recent = avoid_recent
        self.last: list[Generation] = []  # the model calls of the last narration (for benchmarks)

    def in_language(self, language: str) -> LLMNarrator:
        """This narrator (its engine, timeouts, notices) speaking ``language``."""
        other = copy.copy(self)
        other.language = language
        other.rules = RulesNarrator(language=language)
        other.last = []
        return other

    def messages(
        self, situation: str, frame: Frame | str, snapshot: Snapshot, decision: Decision | None = None
    ) -> list[dict[str, str]]:
        """The chat the model gets (for tests and benchmarks)."""
        frame = Frame(frame)
        turn = narration_user_turn(situation, frame, snapshot, decision, self.language)
        return narrator_prompt(frame, self.language).messages(turn)

    def leads(
        self, situation: str, frame: Frame | str, active: bool = False, fields: Mapping[str, str] | None = None
    ) -> list[str]:
        """The words a reply may start with (``prompts/llm.toml`` [leads]: one or a list); none for a server.

        With ``fields``, each lead filled in; a lead naming a field that ``fields`` lacks is left out.
        """
        if not self.engine.capabilities.prefill:
            return []
        leads = lead_settings(self.language).get(Frame(frame).value, {})
        state = "active" if active else "idle"
        found = leads.get(f"{situation}_{state}", leads.get(situation, ""))
        out = []
        for lead in [found] if isinstance(found, str) else list(found):
            if fields is not None and PLACEHOLDER.search(lead):
                if not set(PLACEHOLDER.findall(lead)) <= fields.keys():
                    continue
                lead = lead.format_map(fields)
            if lead:
                out.append(str(lead))
        return out

    def lead(
        self,
        situation: str,
        frame: Frame | str,
        active: bool = False,
        fields: Mapping[str, str] | None = None,
        recent: Sequence[str] = (),
        seed: int = 0,
    ) -> str:
        """The words the reply starts with: one of :meth:`leads` no line of ``recent`` started with
        (:func:`~core.language.llm.variety.choose_lead`); empty for a server."""
        return choose_lead(self.leads(situation, frame, active, fields), recent, seed)

    def warm(self, frame: Frame | str, snapshot: Snapshot) -> None:
        """Evaluate the frame's prompt prefix in the background (an in-process model), so the first line is fast."""
        if self.engine.capabilities.prefetch:
            self.engine.prefetch(self.messages("answer_position", frame, snapshot))

    def anticipate(
        self, situation: str, frame: Frame | str, snapshot: Snapshot, decision: Decision | None = None
    ) -> bool:
        """Start evaluating, in the background, the prompt of a line expected soon (an in-process model).

        The session calls it for ``arrived`` while the robot drives: the frame's prompt and
        the start of the line that will not change (SITUATION, the target) are evaluated
        now, so at arrival only the last facts are. Returns whether anything was queued.
        """
        if not self.engine.capabilities.prefetch or situation in llm_settings().get("rules_only", ()):
            return False
        frame = Frame(frame)
        messages = self.messages(situation, frame, snapshot, decision)
        self.engine.prefetch(messages, head=narration_head(situation, frame, snapshot, decision, self.language))
        return True

    def narrate(
        self,
        situation: str,
        frame: Frame | str,
        snapshot: Snapshot,
        decision: Decision | None = None,
        rng: random.Random | None = None,
        on_token: Callable[[str], None] | None = None,
        on_reset: Callable[[], None] | None = None,
    ) -> Utterance:
        """Say ``situation`` in ``frame``. Blocking: call it from a worker thread.

        ``on_token(piece)`` receives the text as it is generated (on the engine's
        thread). It is provisional: before a retry ``on_reset()`` is called, and
        the returned Utterance is what was finally said (it may be the rules'
        line). Never raises.
        """
        frame = Frame(frame)
        t0 = time.monotonic()
        # The rules' line first, always: it is the fallback, and computing it in every case
        # keeps the narration random stream the same whatever the model does.
        fallback = self.rules.narrate(situation, frame, snapshot, decision, rng)
        seed = (rng or random.Random()).randrange(1 << 30)
        stream = rng if isinstance(rng, NarrationStream) else None
        recent = tuple(stream.recent) if stream is not None and self.avoid_recent else ()
        self.last = []
        if situation in llm_settings().get("rules_only", ()):
            utt = fallback
        else:
            try:
                utt = self._generate(
                    situation, frame, snapshot, decision, fallback, seed, recent, on_token, on_reset, t0
                )
            except Exception as exc:  # a broken engine must not silence the robot
                log.debug("%s: narration of %r failed; the rules' line is said", self.label, situation, exc_info=True)
                utt = replace(fallback, source="fallback", rejected=(("", f"engine error: {exc}"),))
            utt = replace(utt, line_s=time.monotonic() - t0)
        if stream is not None:
            stream.said(utt.text)
        return utt

    def _generate(
        self,
        situation: str,
        frame: Frame,
        snapshot: Snapshot,
        decision: Decision | None,
        fallback: Utterance,
        seed: int,
        recent: Sequence[str],
        on_token: Callable[[str], None] | None,
        on_reset: Callable[[], None] | None,
        t0: float,
    ) -> Utterance:
        messages = self.messages(situation, frame, snapshot, decision)
        if skip_cold(self.engine, messages, self.wait_cold, self.notices, self.label):
            return replace(fallback, source="fallback", rejected=(("", "warming up (its prompt is being evaluated)"),))
        active = snapshot.target is not None and snapshot.nav.status in ACTIVE_STATUSES
        fields = snapshot_fields(snapshot, decision, random.Random(0), self.language)
        leads = self.leads(situation, frame, active, fields)
        lead = choose_lead(leads, recent, seed)
        tried = [lead]
        # The recent lines' wording is not said again, but for the facts: numbers and names.
        avoid = recent if self.engine.capabilities.avoid else ()
        keep = [*snapshot.places, *names_said(snapshot, self.language), *_names(snapshot, fields)]
        rejected: list[tuple[str, str]] = []
        first: float | None = None
        # ``timeout`` bounds the whole narration, retry included: the session waits for one line.
        end = time.monotonic() + self.timeout
        for attempt in range(1 + self.retries):
            left = end - time.monotonic()
            if (late := _no_retry(attempt, left, time.monotonic() - t0)) is not None:
                rejected.append(("", late))
                break
            if attempt and on_reset is not None:
                on_reset()
            temperature = self.temperatures[min(attempt, len(self.temperatures) - 1)]
            untried = [x for x in leads if x not in tried]
            if attempt and untried:
                # Another opening, greedily: a fresh start fails less than the same one sampled.
                lead = choose_lead(untried, recent, seed + attempt)
                tried.append(lead)
                temperature = self.temperatures[0]
            if lead and on_token is not None:
                on_token(lead)
            sink = _Sink(snapshot, on_token, lead, self.language)
            called = time.monotonic() - t0
            gen = self.engine.generate(
                messages,
                max_tokens=int(llm_settings()["situations"][situation].get("max_tokens", self.max_tokens)),
                temperature=temperature,
                stop=self.STOP,
                on_token=sink,
                timeout=max(0.1, left),
                first_token_timeout=self.first_token_timeout,
                # The facts' digits are in the recent context: a repeat penalty would push the
                # model away from copying them.
                repeat_penalty=1.0,
                seed=seed + attempt,
                prefill=lead,
                tag=NARRATE,
                avoid=avoid,
                keep=keep,
            )
            self.last.append(gen)
            if first is None and gen.first_token_s is not None:
                first = called + gen.first_token_s  # the first words the user saw stream
            if gen.canceled and not sink.aborted:
                rejected.append((gen.text, CANCELED))
                return replace(fallback, source="fallback", rejected=tuple(rejected), first_token_s=first)
            if sink.aborted:
                rejected.append((sink.text, f"stopped early: {sink.aborted}"))
                continue  # cheap: it was cut short, so the retry fits the budget
            if not gen.ok and not sink.enough:
                rejected.append((gen.text, gen.error))
                self.notices.failure("narrate", f"{self.label}: {gen.error}; the rules narrate until it answers")
                break  # a timeout or a dead server: a retry would cost as much again
            self.notices.success("narrate", f"{self.label}: narrating again")
            text = written(tidy(gen.text, gen.finish), self.language)
            if int(llm_settings()["situations"][situation].get("sentences", MAX_SENTENCES)) == 1 and (
                ends := sentence_ends(text)
            ):
                text = text[: ends[0]]  # a situation whose lead says its facts: what follows is a small model's drift
            why = guard(text, frame, situation, snapshot, decision, self.language)
            if why is None:
                said = Utterance(text, frame, situation, "llm", snapshot, tuple(rejected), first)
                return replace(said, language=self.language)
            rejected.append((gen.text, why))
        return replace(fallback, source="fallback", rejected=tuple(rejected), first_token_s=first)

    def cancel(self) -> None:
        """Cancel the running narration: it returns the rules' line with a ``canceled`` rejection."""
        self.engine.cancel(NARRATE)


def _no_retry(attempt: int, left: float, spent: float) -> str | None:
    """Why another attempt is not made (no time left in the budget, or too late for the user), if it is not."""
    if attempt and left < MIN_RETRY_S:
        return f"no time left for a retry ({left:.1f} s)"
    if attempt > 1 and spent > LATE_RETRY_S:
        return f"too late for another retry ({spent:.1f} s)"
    return None


def _names(snapshot: Snapshot, fields: Mapping[str, str]) -> list[str]:
    """The names a line may say as they are: the target's and the place the user asked for."""
    names = [fields.get("target_name", ""), fields.get("mentioned", ""), fields.get("world", "")]
    if snapshot.target is not None:
        names.append(snapshot.target.id.replace("_", " "))
    return [n for n in names if n]


class _Sink:
    """Passes tokens on and stops a generation that is already lost (see ``guard.partial_problem``)."""

    def __init__(
        self, snapshot: Snapshot, on_token: Callable[[str], None] | None, lead: str = "", language: str = "en"
    ) -> None:
        self.snapshot = snapshot
        self.language = language
        self.on_token = on_token
        self.text = lead
        self.aborted = ""
        self.enough = False

    def __call__(self, piece: str) -> bool:
        self.text += piece
        if self.on_token is not None:
            self.on_token(piece)
        if partial_problem(self.text, self.snapshot, self.language):
            self.aborted = "ungrounded number or markup while generating"
            return True
        if len(sentence_ends(self.text)) >= MAX_SENTENCES:
            self.enough = True  # tidy() keeps two sentences: the rest would be generated for nothing
            return True
        return False


def is_canceled(utterance: Utterance) -> bool:
    """Whether a narration was cut short by :meth:`LLMNarrator.cancel` (a new command superseded it)."""
    return bool(utterance.rejected) and utterance.rejected[-1][1] == CANCELED
