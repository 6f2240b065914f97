"""The session core: one deterministic control cycle at a time.

:class:`SessionCore` is synchronous: each :meth:`SessionCore.tick` runs the sim and
navigation, perception, deliberation, the narration due, and the recording. The async
:class:`core.session.session.Session` drives it in real time or as fast as possible;
tests and benchmarks may tick it directly.
"""

from __future__ import annotations

import json
import logging
import random
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from core.agent.bdi import Action, Agent, Event
from core.language.interfaces import LanguageBackend
from core.language.types import Decision, Frame, Snapshot, Utterance, narration_rng
from core.nav.navigator import NavEvent
from core.nav.robot import Robot, RobotConfig
from core.nav.status import GoalStatus
from core.recording.interfaces import SessionRecorder
from core.recording.jsonsafe import json_safe
from core.session.events import NarrationRequest, SessionEvent, robot_line
from core.session.policy import FramePolicy
from core.session.state import bdi_event, belief_snapshot, percept, plan_preview
from core.sim import renderer as render_choice
from core.sim.simulator import SCAN_EVERY
from core.world import World

log = logging.getLogger(__name__)

KEYFRAME_EVERY = 60  # physics ticks: a /bdi/state keyframe at 4 Hz, as often as the app redraws its tables
DEFERRED_SITUATIONS = ("move", "move_random")


class SessionCore:
    """Sim, navigation, BDI, narration and recording, one control cycle at a time.

    Built by :func:`core.session.builder.build_session`, which passes in the language
    backend and the recorder (None records nothing).
    """

    def __init__(
        self,
        world: World,
        language: LanguageBackend,
        *,
        seed: int = 0,
        frame: Frame | str = Frame.INTENTIONAL,
        recorder: SessionRecorder | None = None,
        transcript: str | Path | None = None,
        robot: Robot | None = None,
    ) -> None:
        self.world = world
        self.seed = seed
        self.language = language
        self.interpreter = language.interpreter
        self.narrator = language.narrator
        self.backend = language.describe()
        self.policy = FramePolicy(frame, seed)
        self.robot = robot or Robot(world, RobotConfig(seed=seed))
        self.agent = Agent(world, self.policy.initial)
        # Separate streams so that narration (which differs per frame) never
        # shifts the draws that decide behaviour.
        self.decision_rng = random.Random(f"decide-{seed}")
        self.narration_rng = narration_rng(seed)
        self.recorder = recorder
        self._transcript = open(transcript, "w", encoding="utf-8") if transcript else None  # noqa: SIM115
        self.transcript: list[dict[str, Any]] = []
        self.notices: list[str] = []
        self._listeners: list[Callable[[SessionEvent], None]] = []
        self.narration_handler: Callable[[NarrationRequest], None] | None = None
        self._deferred: list[tuple[str, Decision | None]] = []
        self._nav_events: list[NavEvent] = []
        self._recovery = ""
        self._last_plan_id: int | None = None
        self._last_plan_t: float | None = None
        self._recorder_error_reported = False
        self.robot.navigator.subscribe(self._nav_events.append)
        self.closed = False
        # The camera's renderer is moderngl taken unprobed (the builder's probe_renderer=False): checked
        # at the first image.
        self.camera_unprobed = False
        if recorder:
            cm = self.robot.costmap
            self._record(lambda r: r.occupancy_grid(0.0, cm.cost, cm.params.resolution, *cm.origin))
        self._deliberate([Event(0.0, "session_start", {"world": world.name, "seed": seed})])
        for note in language.notes:
            self.notice(note)
        self._record_json("/frame", {"t": 0.0, "frame": self.frame.value, "cause": self.policy.mode})

    # ---- plumbing -------------------------------------------------------
    def subscribe(self, listener: Callable[[SessionEvent], None]) -> None:
        """Call ``listener`` with every session event (from the thread that ticks)."""
        self._listeners.append(listener)

    def _emit(self, event: SessionEvent) -> None:
        for listener in self._listeners:
            try:
                listener(event)
            except Exception as exc:  # a broken listener must not stop the robot
                log.debug("listener %r failed on a %s event", listener, event.kind, exc_info=True)
                self.notices.append(f"listener error: {exc}")

    def _record(self, write: Callable[[SessionRecorder], None]) -> None:
        r = self.recorder
        if r is None or r.error:
            return
        try:
            write(r)
        except Exception as exc:  # the session outlives its recording; the notice below says so once
            log.debug("recording failed", exc_info=True)
            r.error = r.error or str(exc)
        if r.error and not self._recorder_error_reported:
            self._recorder_error_reported = True
            self.notice(f"recording stopped: {r.error}; the session goes on", level="error")

    def _record_json(self, topic: str, payload: dict[str, Any]) -> None:
        self._record(lambda r: r.json(payload.get("t", self.time), topic, payload))

    def notice(self, text: str, level: str = "warning") -> None:
        """A visible notice, kept in the recording's /events."""
        log.info("notice (%s): %s", level, text)
        self.notices.append(text)
        self._record_json("/events", {"t": self.time, "type": "notice", "payload": {"level": level, "text": text}})
        self._emit(SessionEvent("notice", self.time, {"text": text, "level": level}))

    @property
    def time(self) -> float:
        return self.robot.time

    @property
    def frame(self) -> Frame:
        return self.agent.frame

    def snapshot(self) -> Snapshot:
        """The belief state now: the only source of numbers in the robot's speech (its episodic memory too)."""
        snap = belief_snapshot(self.world, self.robot, self._recovery)
        episodes = self.agent.episodes(snap.t)
        return replace(snap, episodes=episodes) if episodes else snap

    # ---- the cycle ------------------------------------------------------
    def tick(self) -> None:
        """One 20 Hz control cycle."""
        if self.closed:
            return
        self.robot.step()
        events = [self._bdi_event(e) for e in self._nav_events]
        self._nav_events.clear()
        snap = self.snapshot()
        self.agent.perceive(percept(snap))
        if events:
            self._deliberate(events)
        deferred, self._deferred = self._deferred, []
        for situation, decision in deferred:
            self.speak(situation, decision)
        # Recorded after deliberation, so the keyframe holds this cycle's B, D and I.
        self._record_tick(snap)
        self._emit(SessionEvent("tick", self.time, {"snapshot": snap}))

    def _bdi_event(self, e: NavEvent) -> Event:
        if e.kind == "recovery":
            self._recovery = e.detail
        return bdi_event(e)

    def _record_tick(self, snap: Snapshot) -> None:
        if self.recorder is None or self.recorder.error:
            return
        robot, t = self.robot, self.time
        odom = robot.sim.odom
        truth = robot.truth
        tv, tw = robot.sim.ground_truth_twist()
        m2o = robot.localizer.map_to_odom if robot.localizer else None
        plan = robot.navigator.plan
        goal = robot.navigator.goal

        def write(r: SessionRecorder) -> None:
            r.odom(t, "/odom", odom.x, odom.y, odom.yaw, odom.v, odom.w, odom.cov)
            r.odom(t, "/ground_truth", truth.x, truth.y, truth.yaw, tv, tw, None, frame_id="map")
            tfs = [("odom", "base_footprint", odom.x, odom.y, odom.yaw)]
            if m2o is not None:
                tfs.insert(0, ("map", "odom", m2o.x, m2o.y, m2o.yaw))
            r.tf(t, tfs)
            r.cmd_vel(t, *robot.cmd)
            if robot.scan is not None and robot.sim.tick % SCAN_EVERY == 0:
                r.scan(t, robot.scan.ranges)
            if plan is not None and goal is not None and goal.goal_id != self._last_plan_id:
                r.plan(t, plan.poses)
                self._last_plan_t = t
            if robot.sim.tick % KEYFRAME_EVERY == 0:
                r.json(t, "/bdi/state", self.keyframe(snap))  # the writer makes it JSON-safe, once

        self._record(write)
        if plan is not None and goal is not None:
            self._last_plan_id = goal.goal_id

    def keyframe(self, snap: Snapshot) -> dict[str, Any]:
        """The whole visible state at one moment, so a replay can seek with a short read."""
        agent = self.agent
        return {
            "t": snap.t,
            "frame": self.frame.value,
            "snapshot": snap.to_dict(),
            "beliefs": [b.fields() for b in agent.beliefs.all()],
            "desires": [asdict(d) for d in agent.desires],
            "intention": asdict(agent.intention) if agent.intention else None,
            "chat_count": len(self.transcript),
            "plan_t": self._last_plan_t,
            "active": self.robot.navigator.active,
            # The remaining plan, thinned to about 20 cm, so a seek needs no second read.
            "plan": plan_preview(self.robot.navigator),
        }

    def _deliberate(self, events: list[Event]) -> None:
        now = self.time
        actions = self.agent.step(now, events)
        for event in events:
            self._record_json("/events", {"t": event.t, "type": event.type, "payload": json_safe(event.payload)})
        for tr in self.agent.last_transitions:
            self._record_json("/bdi/transition", tr.to_dict())  # made JSON-safe by the writer
            self._emit(SessionEvent("transition", now, {"transition": tr}))
        rejected = False
        for action in actions:
            if rejected and action.kind == "say" and action.situation in DEFERRED_SITUATIONS:
                continue  # the rejection was already said
            rejected = self._execute(action) or rejected

    def _execute(self, action: Action) -> bool:
        """Carry out one action; True when a move was rejected at once."""
        robot = self.robot
        if action.kind == "move" and action.target:
            goal = robot.goto(self.world.waypoint(action.target))
            # A goal that fails at once (occupied, off the map, no path) is "rejected".
            if goal.status == GoalStatus.ABORTED:
                if goal.error_code == "PLANNER_ERROR":
                    self.notice(goal.error_msg, level="error")
                self._nav_events = [e for e in self._nav_events if e.kind not in ("aborted", "accepted")]
                self._deliberate(
                    [Event(self.time, "goal_rejected", {"target": action.target, "error": goal.error_msg})]
                )
                return True
            return False
        if action.kind == "stop":
            robot.cancel()
        elif action.kind == "say" and action.situation in DEFERRED_SITUATIONS:
            # Said after the next control cycle, so the Twist it reports is the one being published.
            self._deferred.append((action.situation, action.decision))
        elif action.kind == "say":
            self.speak(action.situation, action.decision)
        return False

    # ---- language -------------------------------------------------------
    def user_input(self, text: str, decision: Decision) -> None:
        """The user said ``text`` and the command layer decided ``decision``: act and reply."""
        line = {"t": self.time, "role": "user", "frame": self.frame.value, "text": text, "decision": decision.to_dict()}
        self._log_line(line)
        self._emit(SessionEvent("user", self.time, line))
        self._deliberate([Event(self.time, "user_input", {"text": text, "decision": decision})])

    def decide(self, text: str) -> Decision:
        """Run the command layer (synchronously)."""
        return self.interpreter.interpret(text, self.world, self.snapshot(), self.decision_rng)

    def say(self, text: str) -> Decision:
        """Decide and act on one user utterance (synchronous convenience for headless use)."""
        decision = self.decide(text)
        self.user_input(text, decision)
        return decision

    def speak(self, situation: str, decision: Decision | None = None) -> Utterance | None:
        """Narrate the current state for ``situation`` in the active frame, log and publish it.

        With a narration handler installed (a session with a slow model), the
        request — frame and snapshot frozen now — is handed over instead, and
        the utterance is published when the model is done.
        """
        request = NarrationRequest(situation, self.frame, self.snapshot(), decision)
        if self.narration_handler is not None:
            self.narration_handler(request)
            return None
        utt = self.narrate(request)
        self.publish_utterance(utt, request.snapshot, decision=request.decision)
        return utt

    def narrate(
        self,
        request: NarrationRequest,
        on_token: Callable[[str], None] | None = None,
        on_reset: Callable[[], None] | None = None,
    ) -> Utterance:
        """Run the narrator on a frozen request (may be called from a worker thread).

        ``on_token`` sees the text as it streams; ``on_reset`` says a streamed
        attempt was refused by the guard and a retry follows.
        """
        kwargs: dict[str, Any] = {}
        if on_token is not None:
            kwargs["on_token"] = on_token
        if on_reset is not None:
            kwargs["on_reset"] = on_reset
        return self.narrator.narrate(
            request.situation, request.frame, request.snapshot, request.decision, self.narration_rng, **kwargs
        )

    def fallback_narrate(self, request: NarrationRequest) -> Utterance:
        """The rules narrator's line for a request whose model narration failed."""
        from core.language.rules.narrator import RulesNarrator

        utt = RulesNarrator(language=self.narrator.language).narrate(
            request.situation, request.frame, request.snapshot, request.decision, self.narration_rng
        )
        return replace(utt, source="fallback")

    def camera_image(self, width: int, height: int) -> Any:
        """The front camera's RGB image (height x width x 3, uint8), rendered now.

        A renderer taken unprobed is probed here, at the first image (once per process, see
        :func:`core.sim.renderer.choose`); where it does not draw, the camera falls back to
        TinyRenderer and a notice says why.
        """
        sim = self.robot.sim
        if self.camera_unprobed:
            self.camera_unprobed = False
            choice = render_choice.choose(sim.renderer)
            if choice.name != sim.renderer:
                sim.renderer, sim.render_notice = choice.name, choice.notice
                if choice.notice:
                    self.notice(choice.notice)
        return sim.camera_image(width, height)

    def pop_backend_notices(self) -> list[str]:
        """What the language backend reported (a model timed out, a server went away) since the last call."""
        return list(self.language.pop_notices())

    def publish_utterance(
        self, utt: Utterance, snap: Snapshot, extra: dict[str, Any] | None = None, decision: Decision | None = None
    ) -> None:
        """Log a robot line to the transcript and the recording, and show it (``decision``: what it answers)."""
        line = robot_line(utt, snap, extra, decision)
        self._log_line(line)
        self._emit(SessionEvent("utterance", snap.t, line, utterance=utt))

    def _log_line(self, line: dict[str, Any]) -> None:
        line = json_safe(line)
        self.transcript.append(line)
        self._record_json("/chat", line)
        if self._transcript:
            self._transcript.write(json.dumps(line, ensure_ascii=False) + "\n")
            self._transcript.flush()

    def set_frame(self, frame: Frame | str, cause: str = "user") -> Frame:
        """Switch the explanation frame; it applies from the next utterance, logged as an event."""
        new = Frame.parse(frame) if isinstance(frame, str) else frame
        if new != self.frame:
            self._deliberate([Event(self.time, "frame_changed", {"frame": new.value, "cause": cause})])
            self._record_json("/frame", {"t": self.time, "frame": new.value, "cause": cause})
            self._emit(SessionEvent("frame", self.time, {"frame": new.value, "cause": cause}))
            if self.narration_handler is not None:
                try:
                    self.language.warm(self.world, new, self.snapshot())  # the new frame's prompt, in the background
                except Exception:  # a cold prompt only costs time: the first line falls back on the rules
                    log.debug("warming the %s prompt failed", new.value, exc_info=True)
            self.anticipate()
        return new

    def anticipate(self) -> None:
        """While a goal is active, let a model backend start on the arrival line in the background.

        Only for a session whose narrations run off the loop (a model); the rules have
        nothing to prepare. Called after each line is said and at a frame switch.
        """
        if self.narration_handler is None or not self.robot.navigator.active:
            return
        try:
            self.language.anticipate("arrived", self.frame, self.snapshot())
        except Exception:  # a line not prepared ahead is made when it is due
            log.debug("anticipating the arrival line failed", exc_info=True)

    # ---- recording and the end -------------------------------------------
    def attach_recorder(self, recorder: SessionRecorder) -> None:
        """Start recording now (the map and the current frame are written first)."""
        self.detach_recorder()
        self.recorder = recorder
        self._recorder_error_reported = False
        self._last_plan_id = None
        cm = self.robot.costmap
        self._record(lambda r: r.occupancy_grid(self.time, cm.cost, cm.params.resolution, *cm.origin))
        self._record_json("/frame", {"t": self.time, "frame": self.frame.value, "cause": "recording_started"})

    def detach_recorder(self) -> None:
        """Stop recording and finalize the file; the session goes on."""
        if self.recorder is not None:
            self._close_recorder()
        self.recorder = None

    def _close_recorder(self) -> None:
        assert self.recorder is not None
        try:
            self.recorder.close()
        except Exception as exc:  # the session goes on (or ends) whatever the file's fate
            log.warning("the recording could not be finalized: %s", exc, exc_info=log.isEnabledFor(logging.DEBUG))

    def close(self) -> None:
        """Finalize the recording and the transcript, free the language backend; idempotent."""
        if self.closed:
            return
        self.closed = True
        if self.recorder is not None:
            self._close_recorder()
        if self._transcript:
            self._transcript.close()
        try:
            self.language.close()
        except Exception:  # closing frees threads and memory; the session is over either way
            log.debug("closing the language backend failed", exc_info=True)
        self.robot.close()
