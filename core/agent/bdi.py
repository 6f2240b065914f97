"""The BDI agent of the paper: beliefs, desires, intentions, events, transitions.

Beliefs b = (category, content, confidence, source); desires d = (name,
desired state, priority, origin); intentions I = (action, parameters, status);
events e = (t, type, payload). :meth:`Agent.step` is the deliberation cycle:
a pure step function with the clock passed in, so live sessions, fast
headless runs and replays drive it identically. Every event it handles is
logged as a transition lambda = (event, beliefs, desires, intention, action).

Desires are promoted directly to intentions when a suitable action exists
(the paper's simplified promotion strategy). The agent decides what to do;
it never chooses words — the narrator does, in the active frame.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Literal

from core.agent.episodes import EpisodicMemory
from core.language.types import Decision, EpisodeState, Frame
from core.nav.status import ACTIVE_STATUSES, IDLE
from core.world import World

# "episodes": the episodic memory (core.agent.episodes), one belief per errand, keyed by its number.
CATEGORIES = ("identity", "capability", "position", "locations", "navigation", "user_intent", "episodes")
SOURCES = ("system", "configuration", "odometry", "navigation", "user_input", "memory")
EVENT_TYPES = (
    "session_start",
    "user_input",
    "goal_accepted",
    "goal_rejected",
    "goal_reached",
    "goal_aborted",
    "goal_canceled",
    "recovery",
    "frame_changed",
)
LOG_IN_MEMORY = 2000
IntentionStatus = Literal["pending", "active", "succeeded", "failed", "canceled", "done"]


@dataclass(frozen=True)
class Belief:
    category: str
    key: str
    content: dict[str, Any]
    confidence: float
    source: str

    def __post_init__(self) -> None:
        assert self.category in CATEGORIES, self.category
        assert self.source in SOURCES, self.source

    def fields(self) -> dict[str, Any]:
        """The belief as a dict, its content as it is (``asdict`` would deep-copy it): for a recorded
        payload, which ``json_safe`` copies next. A keyframe or a transition holds every belief, up to
        200 episodes among them, so the copy ``asdict`` makes was the larger part of recording them."""
        return {
            "category": self.category,
            "key": self.key,
            "content": self.content,
            "confidence": self.confidence,
            "source": self.source,
        }

    def describe(self) -> str:
        """The content as one short line (for tables)."""
        return ", ".join(f"{k}={_fmt(v)}" for k, v in self.content.items())


@dataclass(frozen=True)
class Desire:
    name: str
    desired_state: str
    priority: int
    origin: Literal["user_command", "internal"]


@dataclass(frozen=True)
class Intention:
    action: Literal["move", "chat", "stop"]
    parameters: dict[str, Any]
    status: IntentionStatus


@dataclass(frozen=True)
class Event:
    t: float
    type: str
    payload: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Action:
    """What the agent asks the body and the narrator to do now."""

    kind: Literal["move", "stop", "say", "none"]
    target: str | None = None  # waypoint id for move
    situation: str = ""  # for say: one of language.model.SITUATIONS
    decision: Decision | None = None


@dataclass(frozen=True)
class Transition:
    """lambda = (e, B, D, I, a), logged for every event the agent handles."""

    t: float
    event: Event
    beliefs: tuple[Belief, ...]
    desires: tuple[Desire, ...]
    intention: Intention | None
    actions: tuple[Action, ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "t": self.t,
            "event": asdict(self.event),
            "beliefs": [b.fields() for b in self.beliefs],
            "desires": [asdict(d) for d in self.desires],
            "intention": asdict(self.intention) if self.intention else None,
            "actions": [
                {
                    "kind": a.kind,
                    "target": a.target,
                    "situation": a.situation,
                    "decision": a.decision.to_dict() if a.decision else None,
                }
                for a in self.actions
            ],
        }


@dataclass(frozen=True)
class Percept:
    """What the body reports each cycle: belief pose, its uncertainty, navigation state."""

    x: float
    y: float
    yaw: float
    confidence: float
    nav_status: str
    target: str | None
    distance_remaining: float
    eta: float
    recoveries: int
    linear: float
    angular: float


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.2f}"
    return str(v)


class BeliefBase:
    """B: beliefs keyed by (category, key)."""

    def __init__(self) -> None:
        self._beliefs: dict[tuple[str, str], Belief] = {}

    def tell(self, belief: Belief) -> None:
        self._beliefs[(belief.category, belief.key)] = belief

    def get(self, category: str, key: str) -> Belief | None:
        return self._beliefs.get((category, key))

    def all(self) -> tuple[Belief, ...]:
        order = {c: i for i, c in enumerate(CATEGORIES)}
        return tuple(sorted(self._beliefs.values(), key=lambda b: (order[b.category], b.key)))

    def __len__(self) -> int:
        return len(self._beliefs)


class Agent:
    """The deliberation cycle over B, D, I."""

    def __init__(self, world: World, frame: Frame = Frame.INTENTIONAL, name: str = "Waffle") -> None:
        self.world = world
        self.frame = frame
        self.beliefs = BeliefBase()
        self.desires: list[Desire] = []
        self.intention: Intention | None = None
        # The full log goes to the recording; in memory only the recent past is
        # kept, so a session can run for hours without growing.
        self.transitions: deque[Transition] = deque(maxlen=LOG_IN_MEMORY)
        self.events: deque[Event] = deque(maxlen=LOG_IN_MEMORY)
        self.last_transitions: list[Transition] = []  # those of the latest step
        self.memory = EpisodicMemory({wp.id: wp.name for wp in world.waypoints})
        b = self.beliefs
        b.tell(
            Belief(
                "identity", "self", {"name": name, "platform": "TurtleBot3 Waffle", "world": world.name}, 1.0, "system"
            )
        )
        b.tell(Belief("capability", "move", {"max_linear": 0.26, "max_angular": 1.82}, 1.0, "configuration"))
        b.tell(Belief("capability", "chat", {"frames": "intentional, teleological, mechanistic"}, 1.0, "configuration"))
        for wp in world.waypoints:
            b.tell(Belief("locations", wp.id, {"name": wp.name, "x": wp.pose.x, "y": wp.pose.y}, 1.0, "configuration"))
        b.tell(Belief("navigation", "status", {"status": IDLE, "target": None}, 1.0, "navigation"))

    # ---- perception -----------------------------------------------------
    def perceive(self, percept: Percept) -> None:
        """Revise the position and navigation beliefs (every cycle; not a transition)."""
        b = self.beliefs
        self.memory.moved(percept.x, percept.y)
        b.tell(
            Belief(
                "position",
                "pose",
                {"x": percept.x, "y": percept.y, "yaw": percept.yaw},
                round(percept.confidence, 4),
                "odometry",
            )
        )
        b.tell(
            Belief(
                "navigation",
                "status",
                {
                    "status": percept.nav_status,
                    "target": percept.target,
                    "distance_remaining": percept.distance_remaining,
                    "eta": percept.eta,
                    "recoveries": percept.recoveries,
                },
                1.0,
                "navigation",
            )
        )

    # ---- deliberation ---------------------------------------------------
    def step(self, now: float, events: list[Event]) -> list[Action]:
        """Handle this cycle's events in order; return the actions to execute."""
        actions: list[Action] = []
        self.last_transitions = []
        for event in events:
            out = self._handle(event)
            self.memory.observe(event.t, event.type, event.payload, (a.kind for a in out))
            for ep in self.memory.changed:
                self.beliefs.tell(Belief("episodes", f"{ep.id:04d}", ep.to_dict(), 1.0, "memory"))
            tr = Transition(now, event, self.beliefs.all(), tuple(self.desires), self.intention, tuple(out))
            self.events.append(event)
            self.transitions.append(tr)
            self.last_transitions.append(tr)
            actions.extend(out)
        return actions

    def episodes(self, now: float | None = None) -> tuple[EpisodeState, ...]:
        """The episodic memory, oldest first (the running errand's duration up to ``now``)."""
        return self.memory.episodes(now)

    def _handle(self, e: Event) -> list[Action]:
        handler = getattr(self, f"_on_{e.type}", None)
        return handler(e) if handler else []

    def _on_session_start(self, e: Event) -> list[Action]:
        return []

    def _on_frame_changed(self, e: Event) -> list[Action]:
        self.frame = Frame.parse(e.payload["frame"])
        return []

    def _on_user_input(self, e: Event) -> list[Action]:
        d: Decision = e.payload["decision"]
        self.beliefs.tell(
            Belief(
                "user_intent",
                "last",
                {
                    "text": e.payload.get("text", "")[:200],
                    "action": d.action,
                    "target": d.target,
                    "query": d.query,
                },
                1.0,
                "user_input",
            )
        )
        if d.action == "move" and d.target:
            nav = self.beliefs.get("navigation", "status")
            status = nav.content if nav else {}
            current = self._current_move_target()
            pose = self.beliefs.get("position", "pose")
            wp = self.world.waypoint(d.target)
            here = pose is not None and math.hypot(pose.content["x"] - wp.pose.x, pose.content["y"] - wp.pose.y) < 0.3
            if current == d.target and status.get("status") in ACTIVE_STATUSES:
                return [Action("say", situation="move_same", decision=d)]
            if here and status.get("status") not in ACTIVE_STATUSES:
                return [Action("say", situation="move_same", decision=d)]
            self._drop_user_desires()
            self.desires.append(Desire(f"reach_{d.target}", f"at({d.target})", 1, "user_command"))
            self.intention = Intention("move", {"target": d.target, "x": wp.pose.x, "y": wp.pose.y}, "pending")
            situation = "move_random" if d.random_choice else "move"
            return [Action("move", target=d.target), Action("say", situation=situation, decision=d)]
        if d.action == "stop":
            if self.intention and self.intention.action == "move" and self.intention.status in ("pending", "active"):
                self.intention = Intention("stop", {"target": self.intention.parameters.get("target")}, "active")
                return [Action("stop"), Action("say", situation="stop", decision=d)]
            return [Action("say", situation="stop_idle", decision=d)]
        query = d.query or "other"
        self.desires.append(Desire("answer_user", f"answered({query})", 2, "internal"))
        previous = self.intention
        self.intention = Intention("chat", {"query": query}, "done")
        self.desires = [x for x in self.desires if x.name != "answer_user"]
        # A chat is a momentary intention: the standing move intention is kept.
        if previous and previous.action == "move" and previous.status in ("pending", "active"):
            self.intention = previous
        return [Action("say", situation=f"answer_{query}", decision=d)]

    def _current_move_target(self) -> str | None:
        if self.intention and self.intention.action == "move":
            return self.intention.parameters.get("target")
        return None

    def _drop_user_desires(self) -> None:
        self.desires = [d for d in self.desires if d.origin != "user_command"]

    def _on_goal_accepted(self, e: Event) -> list[Action]:
        if self.intention and self.intention.action == "move":
            self.intention = replace(self.intention, status="active")
        return []

    def _on_goal_rejected(self, e: Event) -> list[Action]:
        self._end_move("failed")
        return [Action("say", situation="rejected")]

    def _on_goal_reached(self, e: Event) -> list[Action]:
        self._end_move("succeeded")
        return [Action("say", situation="arrived")]

    def _on_goal_aborted(self, e: Event) -> list[Action]:
        self._end_move("failed")
        return [Action("say", situation="aborted")]

    def _on_goal_canceled(self, e: Event) -> list[Action]:
        if e.payload.get("preempted"):
            return []  # a new move replaced it; its own intention is already in place
        self._end_move("canceled")
        return []

    def _on_recovery(self, e: Event) -> list[Action]:
        return [Action("say", situation="recovery")]

    def _end_move(self, status: IntentionStatus) -> None:
        if self.intention and self.intention.action in ("move", "stop"):
            self.intention = replace(self.intention, status=status)
        self._drop_user_desires()
