"""Types shared by every language backend: frames, decisions, snapshots, utterances.

The command layer maps the user's words to a :class:`Decision`; it never
sees the frame. The narrator turns a :class:`Snapshot` (the belief state of
one moment) into an :class:`Utterance` in the active :class:`Frame`. Every
number an utterance says must come from its snapshot.
"""

from __future__ import annotations

import collections
import math
import random
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from typing import Any, Literal

# A snapshot's navigation status is the goal's GoalStatus by name, or IDLE when there is no goal.
from core.nav.status import IDLE


class Frame(StrEnum):
    """The three explanation frames (Dennett's three stances)."""

    INTENTIONAL = "intentional"
    TELEOLOGICAL = "teleological"
    MECHANISTIC = "mechanistic"

    @classmethod
    def parse(cls, text: str) -> Frame:
        """A frame from its name or an alias (agentive/mentalistic, design, physical)."""
        key = (text or "").strip().lower()
        aliases = {
            "intentional": cls.INTENTIONAL,
            "agentive": cls.INTENTIONAL,
            "mentalistic": cls.INTENTIONAL,
            "teleological": cls.TELEOLOGICAL,
            "design": cls.TELEOLOGICAL,
            "mechanistic": cls.MECHANISTIC,
            "physical": cls.MECHANISTIC,
        }
        if key not in aliases:
            raise ValueError(
                f"unknown frame {text!r}: choose intentional (agentive, mentalistic), "
                "teleological (design) or mechanistic (physical)"
            )
        return aliases[key]

    def next(self) -> Frame:
        order = list(Frame)
        return order[(order.index(self) + 1) % len(order)]


# What the robot does about an utterance (not the BDI agent's ``core.agent.bdi.Action``).
DecisionAction = Literal["move", "chat", "stop"]

# What a chat decision is about; the narrator has phrasings for each.
QUERIES = (
    "state",  # "What is your state?"
    "position",  # "Where are you?"
    "goal",  # "Where are you going?" / "What is your goal?"
    "reason",  # "Why are you going there?"
    "confidence",  # "How sure are you of your position?"
    "identity",  # "Who are you?"
    "capability",  # "What can you do?"
    "places",  # "Where can you go?"
    "greeting",  # "Hello"
    "unknown_place",  # a place the robot does not know: no motion
    "clarify",  # two places fit about equally well: the robot asks which one (Alternatives.options), no motion
    "invalid",  # empty, garbage, binary, too long, injection attempts: no motion
    "other",  # anything else: a polite reply, no motion
    # Questions about the robot's own past, answered from its episodic memory (Snapshot.episodes):
    "past_previous",  # "Where were you before you came here?" / "What did you do before this?"
    "past_first",  # "What was the first place you went to?"
    "past_places",  # "Which places have you been to so far?"
    "past_why",  # "Why did you go to the travel bookshelf?" (Decision.target: the place, if named)
    "past_duration",  # "How long did it take you to get to the cash desk?"
    "past_arrival",  # "When did you get to the cash desk?"
    "past_problems",  # "Did anything go wrong on the way?"
    "past_contrast",  # "Why didn't you go to the sofa?" (Alternatives.options: the place gone to, the foil)
    "past_unknown",  # "Where did you go yesterday?": a past the robot has no memory of
)
PAST_QUERIES = frozenset(q for q in QUERIES if q.startswith("past_"))


@dataclass(frozen=True)
class Decision:
    """What the robot will do about one user utterance. Never depends on the frame."""

    action: DecisionAction
    target: str | None = None  # a waypoint id when action == "move"
    query: str | None = None  # one of QUERIES when action == "chat"
    random_choice: bool = False  # the target was picked at random on request
    mentioned: str = ""  # the place the user named when it is unknown (for the reply)
    reason: str = ""  # why the interpreter decided so (for logs, never shown as robot speech)

    def to_dict(self) -> dict[str, Any]:
        return {"action": self.action, "target": self.target}


@dataclass(frozen=True)
class Alternatives(Decision):
    """A decision that knows the places it weighed (the semantic layer's dialogue): a
    "clarify" chat asks between ``options``; a move keeps (target, the other one) for "no,
    the other one". A subclass, so that every other decision keeps its recorded form."""

    options: tuple[str, ...] = ()  # waypoint ids, in the order said
    option_names: tuple[str, ...] = ()  # their display names, for the reply


@dataclass(frozen=True)
class PoseState:
    x: float
    y: float
    yaw: float


@dataclass(frozen=True)
class TargetState:
    id: str
    name: str
    x: float
    y: float
    yaw: float


@dataclass(frozen=True)
class NavState:
    status: str  # IDLE, or a GoalStatus name: ACCEPTED, EXECUTING, SUCCEEDED, CANCELED, ABORTED
    distance_remaining: float = 0.0
    eta: float = 0.0
    navigation_time: float = 0.0
    recoveries: int = 0
    error: str = ""  # the abort reason, when ABORTED


EPISODE_OUTCOMES = ("active", "succeeded", "aborted", "canceled", "preempted", "rejected")


@dataclass(frozen=True)
class EpisodeState:
    """One errand of the robot's episodic memory (``core.agent.episodes``), as a snapshot carries it.

    Built from the transition log: the goal, who asked and in which words (``meaning`` says how
    an indirect request was read), when it started and ended (session seconds), how it ended,
    and what it took. ``end`` and ``duration`` of an active episode are up to the snapshot's time.
    """

    id: int  # 1, 2, ... in the order the episodes started
    goal: str  # waypoint id
    goal_name: str
    start: float
    end: float | None = None  # None while active
    outcome: str = "active"  # one of EPISODE_OUTCOMES
    requested_by: str = "user"  # user | random (the user left the choice to the robot)
    words: str = ""  # the request, as the user said it
    meaning: str = ""  # how the words were read: "named" (the place was named) or "indirect"
    reason: str = ""  # abort or rejection reason (the controller's message)
    preempted_by: str = ""  # the words of the request that replaced it
    duration: float = 0.0  # s, end - start (or now - start while active)
    path_length: float = 0.0  # m, along the believed poses
    recoveries: int = 0
    questions: tuple[str, ...] = ()  # the user's questions while it ran

    def to_dict(self) -> dict[str, Any]:
        # Every field is a plain value, so a shallow dict is asdict's without its deep copy (a
        # keyframe carries up to 200 episodes four times a second: asdict was a seventh of a soak).
        d = dict(vars(self))  # the fields, in their order
        d["questions"] = list(self.questions)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EpisodeState:
        end = d.get("end")
        outcome = str(d.get("outcome", "active"))
        if outcome not in EPISODE_OUTCOMES:
            raise ValueError(f"unknown episode outcome {outcome!r}; use one of {', '.join(EPISODE_OUTCOMES)}")
        return cls(
            id=int(d["id"]),
            goal=str(d["goal"]),
            goal_name=str(d.get("goal_name") or d["goal"]),
            start=float(d["start"]),
            end=None if end is None else float(end),
            outcome=outcome,
            requested_by=str(d.get("requested_by", "user")),
            words=str(d.get("words", "")),
            meaning=str(d.get("meaning", "")),
            reason=str(d.get("reason", "")),
            preempted_by=str(d.get("preempted_by", "")),
            duration=float(d.get("duration", 0.0)),
            path_length=float(d.get("path_length", 0.0)),
            recoveries=int(d.get("recoveries", 0)),
            questions=tuple(str(q) for q in d.get("questions", ())),
        )


@dataclass(frozen=True)
class Snapshot:
    """The belief state narrated at one moment; the only source of numbers in speech."""

    t: float
    world: str
    pose: PoseState  # the believed pose (map frame), yaw in rad
    confidence: float  # in [0, 1], from the position uncertainty
    position_source: str  # e.g. "odometry"
    target: TargetState | None
    nav: NavState
    cmd_vel_linear: float  # linear.x (m/s) being published
    cmd_vel_angular: float  # angular.z (rad/s) being published
    places: tuple[str, ...] = ()  # display names of the waypoints known
    recovery: str = ""  # the recovery behaviour running or just run (spin, backup, wait)
    extra: dict[str, Any] = field(default_factory=dict)
    episodes: tuple[EpisodeState, ...] = ()  # the episodic memory, oldest first (core.agent.episodes)

    def to_dict(self) -> dict[str, Any]:
        """The transcript's ``state`` object."""
        d = {
            "t": self.t,
            "world": self.world,
            "pose": asdict(self.pose),
            "confidence": self.confidence,
            "position_source": self.position_source,
            "target": asdict(self.target) if self.target else None,
            "nav": {
                "status": self.nav.status,
                "distance_remaining": self.nav.distance_remaining,
                "eta": self.nav.eta,
                "navigation_time": self.nav.navigation_time,
                "recoveries": self.nav.recoveries,
                "error": self.nav.error,
            },
            "cmd_vel": {"linear": {"x": self.cmd_vel_linear}, "angular": {"z": self.cmd_vel_angular}},
            "places": list(self.places),
            "recovery": self.recovery,
        }
        if self.extra:
            d["extra"] = dict(self.extra)
        if self.episodes:
            d["episodes"] = [e.to_dict() for e in self.episodes]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Snapshot:
        target = d.get("target")
        nav = d.get("nav") or {}
        cmd = d.get("cmd_vel") or {}
        return cls(
            t=float(d.get("t", 0.0)),
            world=str(d.get("world", "")),
            pose=PoseState(**{k: float(v) for k, v in d["pose"].items()}),
            confidence=float(d.get("confidence", 0.0)),
            position_source=str(d.get("position_source", "odometry")),
            target=TargetState(**target) if target else None,
            nav=NavState(
                status=str(nav.get("status", IDLE)),
                distance_remaining=float(nav.get("distance_remaining", 0.0)),
                eta=float(nav.get("eta", 0.0)),
                navigation_time=float(nav.get("navigation_time", 0.0)),
                recoveries=int(nav.get("recoveries", 0)),
                error=str(nav.get("error", "")),
            ),
            cmd_vel_linear=float((cmd.get("linear") or {}).get("x", 0.0)),
            cmd_vel_angular=float((cmd.get("angular") or {}).get("z", 0.0)),
            places=tuple(d.get("places", ())),
            recovery=str(d.get("recovery", "")),
            extra=dict(d.get("extra", {})),
            episodes=tuple(EpisodeState.from_dict(e) for e in d.get("episodes", ())),
        )


# Situations the narrator speaks in: replies to a decision, and unprompted reports.
SITUATIONS = (
    "move",  # accepted a move command (decision.target set)
    "move_random",  # picked a random place on request
    "move_same",  # asked to go where it already is or is already going
    "stop",  # asked to stop while moving
    "stop_idle",  # asked to stop while not moving
    "arrived",  # the goal SUCCEEDED (unprompted)
    "aborted",  # the goal was ABORTED (unprompted), nav.error says why
    "recovery",  # a recovery behaviour started (unprompted), snapshot.recovery says which
    "rejected",  # a move could not even start (goal rejected at once), nav.error says why
    *(f"answer_{q}" for q in QUERIES),
)


@dataclass(frozen=True)
class Utterance:
    """One robot line."""

    text: str
    frame: Frame
    situation: str
    source: str = "rules"  # rules | llm | fallback
    snapshot: Snapshot | None = None
    # Generations the guard refused before this one: (text, reason) pairs, kept in the recording.
    rejected: tuple[tuple[str, str], ...] = ()
    # A model's line: seconds from the narration call to the first token the model generated
    # (of its first attempt, which streamed even if the guard refused it; the words a prompt's
    # lead starts the reply with are not counted), and to the finished line.
    first_token_s: float | None = None
    line_s: float | None = None
    language: str = "en"  # the line's language (core.language.locale): its transcript line names another


def finite(x: float, default: float = 0.0) -> float:
    return x if math.isfinite(x) else default


class NarrationStream(random.Random):
    """A session's narration stream: its random draws, and the last lines said (oldest first).

    The model narrator keeps a line's wording away from the lines in ``recent``
    (``core.language.llm.variety``) and adds each line it says, its own or the rules',
    with :meth:`said`; the rules narrator draws its phrasings only.
    Both are fixed by the seed and the lines asked for, so the same seed gives the same lines.
    """

    WINDOW = 8  # lines: about a scripted session's worth

    def __init__(self, x: Any = None) -> None:
        super().__init__(x)
        self.recent: collections.deque[str] = collections.deque(maxlen=self.WINDOW)

    def said(self, text: str) -> None:
        """Note a line that was said (the oldest one leaves the window)."""
        self.recent.append(text)

    def __reduce__(self) -> tuple[Any, ...]:  # the window travels with the draws (copy, pickle)
        return _restore_stream, (self.getstate(), tuple(self.recent))


def _restore_stream(state: Any, recent: tuple[str, ...]) -> NarrationStream:
    stream = NarrationStream()
    stream.setstate(state)
    stream.recent.extend(recent)
    return stream


def narration_rng(seed: int) -> NarrationStream:
    """The narrator's random stream for a session seed: the live session and re-narration draw
    phrasings from this very stream, so re-narrating a recording into its frame reproduces it."""
    return NarrationStream(f"narrate-{seed}")
