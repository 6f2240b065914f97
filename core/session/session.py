"""The async session: a :class:`~core.session.cycle.SessionCore` run as asyncio tasks.

The tasks are the sim loop, the command layer and, for a model backend, the narration
layer — in real time or as fast as possible. In fast mode the sim waits while the language
layers work, so a scripted run gives the same trajectory whatever the machine or the model's
speed; in real time the robot keeps driving while a model thinks.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable

from core.language.types import Decision
from core.nav.robot import CONTROL_DT
from core.session.cycle import SessionCore
from core.session.events import NarrationRequest, SessionEvent
from core.session.view import SessionView

log = logging.getLogger(__name__)


class Session:
    """Runs a :class:`SessionCore` as asyncio tasks: the sim loop and the command layer.

    ``realtime=True`` paces the sim to the wall clock (times ``speed``);
    ``realtime=False`` runs as fast as possible and holds the sim while the
    language layer works.
    """

    def __init__(self, core: SessionCore, *, realtime: bool = True, speed: float = 1.0) -> None:
        self.core = core
        self.realtime = realtime
        self.speed = speed
        self._inputs: asyncio.Queue[str] = asyncio.Queue()
        self._narrations: asyncio.Queue[NarrationRequest] = asyncio.Queue()
        self.blocking = core.language.blocking
        self.decision_timeout = 10.0
        self.narration_timeout = 20.0
        self._busy = 0
        self._idle = asyncio.Event()
        self._idle.set()
        self._ticked = asyncio.Event()
        self._tasks: list[asyncio.Task] = []
        self.paused = False
        self.wall_start = 0.0
        self.sim_start = 0.0
        self.view = SessionView(core)
        """What a UI reads of this session."""

    async def __aenter__(self) -> Session:
        self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()

    def start(self) -> None:
        self.wall_start, self.sim_start = time.monotonic(), self.core.time
        self._tasks = [
            asyncio.create_task(self._sim_loop(), name="sim"),
            asyncio.create_task(self._input_loop(), name="commands"),
        ]
        if self.blocking:
            # A model narrates off the event loop; the sim loop never waits for it in real time.
            self.core.narration_handler = self._enqueue_narration
            # Evaluate the prompts in the background: until then the rules answer, with a notice.
            try:
                self.core.language.warm(self.core.world, self.core.frame, self.core.snapshot())
            except Exception:
                log.debug("warming the %s prompt failed", self.core.frame.value, exc_info=True)
            self._tasks.append(asyncio.create_task(self._narration_loop(), name="narration"))

    async def stop(self) -> None:
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            try:
                await task
            except asyncio.CancelledError:
                pass
            except Exception:  # each loop catches its own faults: one that ended a loop is a bug
                log.warning("the session's %s loop had stopped on an error", task.get_name(), exc_info=True)
        self._tasks = []
        self.core.close()

    @property
    def real_time_factor(self) -> float:
        wall = time.monotonic() - self.wall_start
        return (self.core.time - self.sim_start) / wall if wall > 0 else 0.0

    def submit(self, text: str) -> None:
        """Queue a user utterance for the command layer (returns at once)."""
        self._busy += 1
        self._idle.clear()
        self._inputs.put_nowait(text)

    async def say(self, text: str) -> None:
        """Submit and wait until the command layer has handled it.

        As fast as possible, it first waits for the language layers to finish
        what they are saying, so the transcript keeps the order of events.
        """
        if not self.realtime:
            await self._idle.wait()
        self.submit(text)
        await self._idle.wait()

    async def wait_ticks(self) -> None:
        await self._ticked.wait()

    async def wait_sim(self, seconds: float) -> None:
        """Wait for ``seconds`` of simulation time."""
        end = self.core.time + seconds - 1e-9
        while self.core.time < end:
            await self._ticked.wait()

    async def wait_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Wait until ``predicate()`` holds or ``timeout`` sim seconds pass; returns whether it held."""
        end = self.core.time + timeout
        while not predicate():
            if self.core.time >= end:
                return False
            await self._ticked.wait()
        return True

    async def _sim_loop(self) -> None:
        next_wall = time.monotonic()
        while True:
            if self.paused:
                await asyncio.sleep(0.05)
                next_wall = time.monotonic()
                continue
            if not self.realtime:
                await self._idle.wait()
            try:
                self.core.tick()
            except Exception as exc:  # a fault in one cycle is shown; the session goes on
                log.debug("control cycle failed", exc_info=True)
                self.core.notice(f"simulation error: {exc}", level="error")
            ticked, self._ticked = self._ticked, asyncio.Event()
            ticked.set()
            if self.realtime:
                next_wall += CONTROL_DT / self.speed
                delay = next_wall - time.monotonic()
                if delay < -0.5:  # fell far behind (a slow machine): do not try to catch up
                    next_wall = time.monotonic()
                await asyncio.sleep(max(0.0, delay))
            else:
                await asyncio.sleep(0)

    async def _input_loop(self) -> None:
        while True:
            text = await self._inputs.get()
            try:
                decision = await self._decide(text)
                self.core.user_input(text, decision)
                for notice in self.core.pop_backend_notices():
                    self.core.notice(notice)
            except Exception as exc:
                log.debug("handling the input %r failed", text, exc_info=True)
                self.core.notice(f"could not handle the input: {exc}", level="error")
            finally:
                self._busy -= 1
                if self._busy == 0:
                    self._idle.set()

    async def _decide(self, text: str) -> Decision:
        core = self.core
        if not self.blocking:
            return core.decide(text)
        # A new command cancels the narration in progress: the user has moved on.
        core.language.cancel_narration()
        snap = core.snapshot()  # taken here: PyBullet is only touched from the loop's thread
        try:
            return await asyncio.wait_for(
                asyncio.to_thread(core.interpreter.interpret, text, core.world, snap, core.decision_rng),
                self.decision_timeout,
            )
        except Exception as exc:
            # The user's words are never lost: the rules decide this one.
            from core.language.rules.interpreter import RulesInterpreter

            log.debug("the command layer failed on %r", text, exc_info=True)
            core.notice(f"command layer failed ({exc or type(exc).__name__}); the rules backend decided")
            language = getattr(core.interpreter, "language", "en")  # a session in Italian reads Italian
            return RulesInterpreter(language).interpret(text, core.world, snap, core.decision_rng)

    def _enqueue_narration(self, request: NarrationRequest) -> None:
        self._busy += 1
        self._idle.clear()
        self._narrations.put_nowait(request)

    async def _narration_loop(self) -> None:
        loop = asyncio.get_running_loop()
        core = self.core
        while True:
            request = await self._narrations.get()
            frame, t = request.frame.value, request.snapshot.t

            def on_token(token: str, frame: str = frame, t: float = t) -> None:
                loop.call_soon_threadsafe(core._emit, SessionEvent("token", t, {"frame": frame, "token": token}))

            def on_reset(frame: str = frame, t: float = t) -> None:
                loop.call_soon_threadsafe(core._emit, SessionEvent("token_reset", t, {"frame": frame}))

            started = time.monotonic()
            try:
                utt = await asyncio.wait_for(
                    asyncio.to_thread(core.narrate, request, on_token, on_reset), self.narration_timeout
                )
            except Exception as exc:
                log.debug("narration failed", exc_info=True)
                core.notice(f"narration failed ({exc or type(exc).__name__}); using the rules narrator")
                utt = None
            try:
                if utt is None:
                    utt = core.fallback_narrate(request)
                # Time in the queue (behind another line) is part of what the user waits.
                core.publish_utterance(
                    utt,
                    request.snapshot,
                    {"latency": {"queued_s": round(started - request.created, 3)}},
                    request.decision,
                )
                for text in core.pop_backend_notices():
                    core.notice(text)
                if self._narrations.empty():
                    core.anticipate()
            finally:
                self._busy -= 1
                if self._busy == 0:
                    self._idle.set()
