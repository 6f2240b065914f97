"""The session core, shared by the TUI, scripted runs and replay.

:class:`SessionCore` is synchronous and deterministic: one control cycle per
:meth:`SessionCore.tick` (sim, navigation, perception, deliberation,
narration, recording). :class:`Session` runs it as asyncio tasks — the sim
loop, the command layer and the narration layer — in real time or as fast
as possible. In fast mode the sim waits while the language layers work, so a
scripted run gives the same trajectory whatever the machine or the model's
speed; in real time the robot keeps driving while a model thinks.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import random
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

from core.agent.bdi import Action, Agent, Event, Percept
from core.language.types import Decision, Frame, NavState, PoseState, Snapshot, TargetState, Utterance, narration_rng
from core.nav.navigator import GoalStatus, NavEvent
from core.nav.robot import CONTROL_DT, Robot, RobotConfig
from core.sim.simulator import SCAN_EVERY
from core.world import World

KEYFRAME_EVERY = 60  # physics ticks: a /bdi/state keyframe at 4 Hz, as often as the app redraws its tables
DEFERRED_SITUATIONS = ("move", "move_random")
CONFIDENCE_RADIUS = 0.05  # m: confidence = P(the true position is within this of the belief)


class Interpreter(Protocol):
    def interpret(
        self, text: str, world: World, snapshot: Snapshot | None = None, rng: random.Random | None = None
    ) -> Decision: ...


class Narrator(Protocol):
    def narrate(
        self,
        situation: str,
        frame: Frame,
        snapshot: Snapshot,
        decision: Decision | None = None,
        rng: random.Random | None = None,
    ) -> Utterance: ...


class RecorderLike(Protocol):
    error: str | None

    def odom(
        self,
        t: float,
        topic: str,
        x: float,
        y: float,
        yaw: float,
        v: float,
        w: float,
        cov: Any = None,
        frame_id: str = "odom",
        child_frame_id: str = "base_footprint",
    ) -> None: ...
    def tf(self, t: float, transforms: list[tuple[str, str, float, float, float]]) -> None: ...
    def cmd_vel(self, t: float, linear_x: float, angular_z: float) -> None: ...
    def scan(self, t: float, ranges: Any) -> None: ...
    def occupancy_grid(self, t: float, cost: Any, resolution: float, origin_x: float, origin_y: float) -> None: ...
    def plan(self, t: float, poses: list[tuple[float, float]]) -> None: ...
    def json(self, t: float, topic: str, payload: dict) -> None: ...
    def close(self) -> None: ...


def confidence_from_sigma(sigma: float) -> float:
    """P(|true - believed| < CONFIDENCE_RADIUS) for an isotropic Gaussian with total sigma."""
    if sigma <= 1e-9:
        return 1.0
    return 1.0 - math.exp(-(CONFIDENCE_RADIUS**2) / (sigma**2))


@dataclass(frozen=True)
class SessionEvent:
    """Something the UI may show: kind is utterance | user | tick | frame | notice | transition | nav."""

    kind: str
    t: float
    data: dict[str, Any] = field(default_factory=dict)
    utterance: Utterance | None = None


@dataclass(frozen=True)
class NarrationRequest:
    """What to narrate: the situation, and the frame and snapshot as they were when it arose."""

    situation: str
    frame: Frame
    snapshot: Snapshot
    decision: Decision | None = None
    created: float = field(default_factory=time.monotonic, compare=False)  # wall clock, for latencies


class FramePolicy:
    """How the frame is chosen: fixed (switchable any time), drawn from a seed, or scheduled by a scenario."""

    def __init__(self, frame: Frame | str = Frame.INTENTIONAL, seed: int = 0) -> None:
        if isinstance(frame, str) and frame.strip().lower() in ("draw", "random", "counterbalance"):
            # Counterbalancing: seeds 3k, 3k+1, 3k+2 get the three frames in an order
            # drawn from k, so any run of consecutive seeds is balanced within one.
            order = random.Random(f"frames-block-{seed // 3}").sample(list(Frame), 3)
            self.initial = order[seed % 3]
            self.mode = "drawn"
        else:
            self.initial = Frame.parse(frame) if isinstance(frame, str) else frame
            self.mode = "fixed"


class SessionCore:
    """Sim, navigation, BDI, narration and recording, one control cycle at a time."""

    def __init__(
        self,
        world: World,
        *,
        interpreter: Interpreter,
        narrator: Narrator,
        seed: int = 0,
        frame: Frame | str = Frame.INTENTIONAL,
        recorder: RecorderLike | None = None,
        transcript: str | Path | None = None,
        backend: str = "rules",
        robot: Robot | None = None,
        language: Any = None,
    ) -> None:
        self.world = world
        self.seed = seed
        self.interpreter = interpreter
        self.narrator = narrator
        self.backend = backend
        # The language backend object (core.language.backends.Backend), when there is one.
        self.language = language
        self.backend_blocking = bool(getattr(language, "blocking", False))
        # A new command cancels the narration in progress, not a decision (one model serves both).
        self.backend_cancel = getattr(language, "cancel_narration", None) or getattr(language, "cancel", None)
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
        if recorder:
            cm = self.robot.costmap
            self._record(lambda r: r.occupancy_grid(0.0, cm.cost, cm.params.resolution, *cm.origin))
        self._deliberate([Event(0.0, "session_start", {"world": world.name, "seed": seed})])
        for note in getattr(language, "notes", None) or []:
            self.notice(note)
        self._record_json("/frame", {"t": 0.0, "frame": self.frame.value, "cause": self.policy.mode})

    # ---- plumbing -------------------------------------------------------
    def subscribe(self, listener: Callable[[SessionEvent], None]) -> None:
        self._listeners.append(listener)

    def _emit(self, event: SessionEvent) -> None:
        for listener in self._listeners:
            try:
                listener(event)
            except Exception as exc:  # a broken listener must not stop the robot
                self.notices.append(f"listener error: {exc}")

    def _record(self, write: Callable[[RecorderLike], None]) -> None:
        r = self.recorder
        if r is None or r.error:
            return
        try:
            write(r)
        except Exception as exc:
            r.error = r.error or str(exc)
        if r.error and not self._recorder_error_reported:
            self._recorder_error_reported = True
            self.notice(f"recording stopped: {r.error}; the session goes on", level="error")

    def _record_json(self, topic: str, payload: dict[str, Any]) -> None:
        self._record(lambda r: r.json(payload.get("t", self.time), topic, payload))

    def notice(self, text: str, level: str = "warning") -> None:
        """A visible notice, kept in the recording's /events."""
        self.notices.append(text)
        self._record_json("/events", {"t": self.time, "type": "notice", "payload": {"level": level, "text": text}})
        self._emit(SessionEvent("notice", self.time, {"text": text, "level": level}))

    @property
    def time(self) -> float:
        return self.robot.time

    @property
    def frame(self) -> Frame:
        return self.agent.frame

    # ---- state ----------------------------------------------------------
    def snapshot(self) -> Snapshot:
        """The belief state now: the only source of numbers in the robot's speech."""
        robot = self.robot
        pose = robot.pose
        goal = robot.navigator.goal
        target = None
        if goal is not None:
            wp = next((w for w in self.world.waypoints if w.id == goal.label), None)
            target = TargetState(goal.label, wp.name if wp else goal.label, goal.pose.x, goal.pose.y, goal.pose.yaw)
            fb = goal.feedback
            nav = NavState(
                goal.status.name,
                fb.distance_remaining,
                fb.estimated_time_remaining,
                fb.navigation_time,
                fb.number_of_recoveries,
                goal.error_msg,
            )
        else:
            nav = NavState("IDLE")
        return Snapshot(
            t=self.time,
            world=self.world.name,
            pose=PoseState(pose.x, pose.y, pose.yaw),
            confidence=confidence_from_sigma(robot.position_sigma),
            position_source="odometry",
            target=target,
            nav=nav,
            cmd_vel_linear=robot.cmd[0],
            cmd_vel_angular=robot.cmd[1],
            places=tuple(w.name for w in self.world.waypoints),
            recovery=self._recovery,
        )

    def _percept(self, snap: Snapshot) -> Percept:
        return Percept(
            snap.pose.x,
            snap.pose.y,
            snap.pose.yaw,
            snap.confidence,
            snap.nav.status,
            snap.target.id if snap.target else None,
            snap.nav.distance_remaining,
            snap.nav.eta,
            snap.nav.recoveries,
            snap.cmd_vel_linear,
            snap.cmd_vel_angular,
        )

    # ---- the cycle ------------------------------------------------------
    def tick(self) -> None:
        """One 20 Hz control cycle."""
        if self.closed:
            return
        robot = self.robot
        robot.step()
        events = [self._bdi_event(e) for e in self._nav_events]
        self._nav_events.clear()
        snap = self.snapshot()
        self.agent.perceive(self._percept(snap))
        if events:
            self._deliberate(events)
        deferred, self._deferred = self._deferred, []
        for situation, decision in deferred:
            self.speak(situation, decision)
        # Recorded after deliberation, so the keyframe holds this cycle's B, D and I.
        self._record_tick(snap)
        self._emit(SessionEvent("tick", self.time, {"snapshot": snap}))

    def _bdi_event(self, e: NavEvent) -> Event:
        kind = {
            "accepted": "goal_accepted",
            "executing": "goal_accepted",
            "succeeded": "goal_reached",
            "aborted": "goal_aborted",
            "canceled": "goal_canceled",
            "recovery": "recovery",
        }.get(e.kind, f"nav_{e.kind}")
        if e.kind == "recovery":
            self._recovery = e.detail
        payload = {
            "goal_id": e.goal.goal_id,
            "target": e.goal.label,
            "status": e.goal.status.name,
            "detail": e.detail,
            "error_code": e.goal.error_code,
        }
        if e.kind == "canceled" and e.goal.error_code == "PREEMPTED":
            payload["preempted"] = True
        return Event(e.t, kind, payload)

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

        def write(r: RecorderLike) -> None:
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
                r.json(t, "/bdi/state", _jsonable(self.keyframe(snap)))

        self._record(write)
        if plan is not None and goal is not None:
            self._last_plan_id = goal.goal_id

    def _plan_preview(self) -> list[list[float]]:
        nav = self.robot.navigator
        if nav.plan is None or not nav.active:
            return []
        poses = nav.plan.poses[nav.controller.closest_index :]
        thinned = poses[::4] + ([poses[-1]] if len(poses) % 4 != 1 else [])
        return [[round(x, 3), round(y, 3)] for x, y in thinned]

    def keyframe(self, snap: Snapshot) -> dict[str, Any]:
        """The whole visible state at one moment, so a replay can seek with a short read."""
        agent = self.agent
        return {
            "t": snap.t,
            "frame": self.frame.value,
            "snapshot": snap.to_dict(),
            "beliefs": [asdict(b) for b in agent.beliefs.all()],
            "desires": [asdict(d) for d in agent.desires],
            "intention": asdict(agent.intention) if agent.intention else None,
            "chat_count": len(self.transcript),
            "plan_t": self._last_plan_t,
            "active": self.robot.navigator.active,
            # The remaining plan, thinned to about 20 cm, so a seek needs no second read.
            "plan": self._plan_preview(),
        }

    def _deliberate(self, events: list[Event]) -> None:
        now = self.time
        actions = self.agent.step(now, events)
        for event in events:
            self._record_json("/events", {"t": event.t, "type": event.type, "payload": _jsonable(event.payload)})
        for tr in self.agent.last_transitions:
            self._record_json("/bdi/transition", _jsonable(tr.to_dict()))
            self._emit(SessionEvent("transition", now, {"transition": tr}))
        rejected = False
        for action in actions:
            if rejected and action.kind == "say" and action.situation in ("move", "move_random"):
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
        self.publish_utterance(utt, request.snapshot)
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
        from dataclasses import replace

        from core.language.rules.narrator import RulesNarrator

        utt = RulesNarrator().narrate(
            request.situation, request.frame, request.snapshot, request.decision, self.narration_rng
        )
        return replace(utt, source="fallback")

    def pop_backend_notices(self) -> list[str]:
        pop = getattr(self.language, "pop_notices", None)
        return list(pop()) if pop else []

    def publish_utterance(self, utt: Utterance, snap: Snapshot, extra: dict[str, Any] | None = None) -> None:
        """Log a robot line to the transcript and the recording, and show it."""
        if utt.rejected:
            extra = {**(extra or {}), "rejected": [{"text": t, "reason": r} for t, r in utt.rejected]}
        if utt.line_s is not None:
            # How long the user waited (wall clock): a confound a study may need to control.
            latency = {"line_s": round(utt.line_s, 3)}
            if utt.first_token_s is not None:
                latency["first_token_s"] = round(utt.first_token_s, 3)
            extra = {**(extra or {}), "latency": {**latency, **(extra or {}).get("latency", {})}}
        line = {
            "t": snap.t,
            "role": "robot",
            "frame": utt.frame.value,
            "text": utt.text,
            "source": utt.source,
            "situation": utt.situation,
            "state": snap.to_dict(),
        }
        if extra:
            line.update(extra)
        self._log_line(line)
        self._emit(SessionEvent("utterance", snap.t, line, utterance=utt))

    def _log_line(self, line: dict[str, Any]) -> None:
        line = _jsonable(line)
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
            warm = getattr(self.language, "warm", None)
            if warm is not None and self.narration_handler is not None:
                with contextlib.suppress(Exception):
                    warm(self.world, new, self.snapshot())  # the new frame's prompt, in the background
            self.anticipate()
        return new

    def anticipate(self) -> None:
        """While a goal is active, let a model backend start on the arrival line in the background.

        Only for a session whose narrations run off the loop (a model); the rules have
        nothing to prepare. Called after each line is said and at a frame switch.
        """
        fn = getattr(self.language, "anticipate", None)
        if fn is None or self.narration_handler is None or not self.robot.navigator.active:
            return
        with contextlib.suppress(Exception):
            fn("arrived", self.frame, self.snapshot())

    def attach_recorder(self, recorder: RecorderLike) -> None:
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
            with contextlib.suppress(Exception):
                self.recorder.close()
        self.recorder = None

    def close(self) -> None:
        """Finalize the recording and the transcript; idempotent."""
        if self.closed:
            return
        self.closed = True
        if self.recorder is not None:
            with contextlib.suppress(Exception):
                self.recorder.close()
        if self._transcript:
            self._transcript.close()
        close_language = getattr(self.language, "close", None)
        if close_language is not None:
            with contextlib.suppress(Exception):
                close_language()
        self.robot.close()


def _jsonable(obj: Any) -> Any:
    """Plain JSON values: dataclasses and enums flattened, non-finite floats to None."""
    if isinstance(obj, Decision):
        return obj.to_dict()
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, str | int | bool) or obj is None:
        return obj
    if hasattr(obj, "value"):
        return obj.value
    return str(obj)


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
        self.blocking = bool(getattr(core, "backend_blocking", False))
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
            warm = getattr(self.core.language, "warm", None)
            if warm is not None:
                # Evaluate the prompts in the background: until then the rules answer, with a notice.
                with contextlib.suppress(Exception):
                    warm(self.core.world, self.core.frame, self.core.snapshot())
            self._tasks.append(asyncio.create_task(self._narration_loop(), name="narration"))

    async def stop(self) -> None:
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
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
        cancel = getattr(core, "backend_cancel", None)
        if cancel is not None:
            cancel()
        snap = core.snapshot()  # taken here: PyBullet is only touched from the loop's thread
        try:
            return await asyncio.wait_for(
                asyncio.to_thread(core.interpreter.interpret, text, core.world, snap, core.decision_rng),
                self.decision_timeout,
            )
        except Exception as exc:
            # The user's words are never lost: the rules decide this one.
            from core.language.rules.interpreter import RulesInterpreter

            core.notice(f"command layer failed ({exc or type(exc).__name__}); the rules backend decided")
            return RulesInterpreter().interpret(text, core.world, snap, core.decision_rng)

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
                core.notice(f"narration failed ({exc or type(exc).__name__}); using the rules narrator")
                utt = None
            try:
                if utt is None:
                    utt = core.fallback_narrate(request)
                # Time in the queue (behind another line) is part of what the user waits.
                core.publish_utterance(
                    utt, request.snapshot, {"latency": {"queued_s": round(started - request.created, 3)}}
                )
                for text in core.pop_backend_notices():
                    core.notice(text)
                if self._narrations.empty():
                    core.anticipate()
            finally:
                self._busy -= 1
                if self._busy == 0:
                    self._idle.set()
