"""The rules backend's command layer: the user's words grounded in the world's waypoints.

No model is involved. :class:`RulesInterpreter` checks and normalises the
user's words (:mod:`~core.language.rules.text`), works out what kind of
utterance it is (a move request, a need, a question, a stop, a greeting) from
generic English cues kept as data in ``prompts/rules_cues.toml``
(:mod:`~core.language.rules.clauses`), and grounds any place it refers to in
the world's own data: each waypoint's id, name, aliases and description
(:mod:`~core.language.rules.grounding`). Nothing in this package names a place
of a particular world.

The decision never depends on the explanation frame: the interpreter is
not told it.

``RulesInterpreter(language="it")`` reads another language: its cue file
(``prompts/rules_cues.it.toml``), its words and stems, and the places by the world's
names in that language (``[names.it]`` of the world file), with the same spelling
tolerance over those names and cues. The questions about the robot's past
(:mod:`~core.language.rules.past`) are English only: in another language they read as
questions about the present.
"""

from __future__ import annotations

import logging
import math
import random
from collections.abc import Sequence

from core.language.rules.clauses import (
    Clause,
    Cues,
    asked_query,
    classify,
    content_words,
    cues,
    has_cue,
    split_clauses,
    take_corrections,
)
from core.language.rules.grounding import (
    THRESHOLD_EXPLICIT,
    THRESHOLD_IMPLICIT,
    Scored,
    WorldIndex,
    destination,
    head_ok,
    score_places,
    world_index,
)
from core.language.rules.past import past_decision
from core.language.rules.spelling import corrected
from core.language.rules.text import fold, invalid_reason
from core.language.types import Decision, Snapshot
from core.world import World

log = logging.getLogger(__name__)

NEAR_WAYPOINT_M = 0.6  # a random pick avoids the waypoint the robot stands at


class RulesInterpreter:
    """Words -> :class:`Decision`, by cue lists and overlap with the world's waypoint data.

    It needs no warm-up and has nothing to cancel: :meth:`warm` and :meth:`cancel` are
    no-ops, there for the :class:`~core.language.interfaces.Interpreter` interface.
    """

    wait_cold = False  # nothing is ever cold here (see LLMInterpreter.wait_cold)

    def __init__(self, language: str = "en") -> None:
        self.language = language  # the words it reads: rules_cues.toml or rules_cues.<language>.toml

    def interpret(
        self,
        text: str,
        world: World,
        snapshot: Snapshot | None = None,
        rng: random.Random | None = None,
    ) -> Decision:
        """Decide what to do about one user utterance. Never raises, never depends on the frame.

        ``rng`` draws the place of a random-choice request (the caller seeds it, so runs
        replay); without one a fresh unseeded generator is used.
        """
        try:
            return self._interpret(text, world, snapshot, rng)
        except Exception as exc:  # any string must get an answer; the reason keeps the bug visible in logs
            log.warning("the rules failed on %r (a bug): answered as invalid", text, exc_info=True)
            return Decision("chat", query="invalid", reason=f"internal error: {exc!r}")

    def warm(self, world: World) -> None:
        """Nothing to evaluate ahead (the world's index is built at the first command)."""

    def cancel(self) -> None:
        """Nothing runs in the background to cancel."""

    def _interpret(self, text: str, world: World, snapshot: Snapshot | None, rng: random.Random | None) -> Decision:
        why = invalid_reason(text)
        if why:
            return Decision("chat", query="invalid", reason=why)
        if isinstance(text, bytes | bytearray):
            text = bytes(text).decode("utf-8")
        language = self.language
        cs = cues(language)
        folded = fold(text)
        for pattern in cs.injection:
            if pattern.search(folded):
                return Decision("chat", query="invalid", reason="instruction-override attempt")
        text = corrected(text, world, language)  # "wher can i chek my emial": misspelt words mended (rules/spelling.py)
        clauses = split_clauses(text, language)
        if not clauses:
            return Decision("chat", query="invalid", reason="no words")
        for c in clauses:
            classify(c, cs)
        if cs.corrections:  # "vai alla scrivania, anzi no, al balcone" (no such cue in English)
            take_corrections(clauses, cs)
        idx = world_index(world, language)
        kinds = [c.kind for c in clauses]

        acting = [c for c in clauses if c.kind in ("stop", "request")]
        if acting and acting[-1].kind == "stop":
            return Decision("stop", reason="stop cue")
        if acting:
            return self._move(clauses, acting[-1], idx, world, snapshot, rng, cs)
        # A question about what the robot did (its cues are English's).
        past = past_decision(text, idx, cs, snapshot) if language == "en" else None
        if past is not None:
            return past
        if "need" in kinds:
            query = asked_query(clauses, cs, strong_only=True)
            if query:
                return Decision("chat", query=query, reason="need to know")
            scored = score_places(clauses, idx, cs)
            if scored and scored[0].score >= THRESHOLD_IMPLICIT:
                return _go(scored[0], "need grounded in the place's description")
            if _random_cue(clauses, cs):
                return _random_move(world, snapshot, rng, "need with the choice left to the robot")
        if "question" in kinds:
            query = asked_query([c for c in clauses if c.kind == "question"], cs) or asked_query(clauses, cs)
            if query:
                return Decision("chat", query=query, reason="question")
            scored = score_places(clauses, idx, cs)
            if scored and scored[0].score >= THRESHOLD_IMPLICIT:
                return Decision("chat", query="places", reason=f"question about {scored[0].place.waypoint.id}")
            return Decision("chat", query="other", reason="question")
        if "greeting" in kinds:
            return Decision("chat", query="greeting", reason="greeting")
        if _random_cue(clauses, cs) and not any(w in cs.negations for c in clauses for w in c.words):
            return _random_move(world, snapshot, rng, "the choice left to the robot")
        bare = self._bare_place(clauses, idx, cs)
        if bare is not None:
            return bare
        query = asked_query(clauses, cs, strong_only=True)
        if query:
            return Decision("chat", query=query, reason="statement naming a query")
        return Decision("chat", query="other", reason="no command recognised")

    def _move(
        self,
        clauses: list[Clause],
        request: Clause,
        idx: WorldIndex,
        world: World,
        snapshot: Snapshot | None,
        rng: random.Random | None,
        cs: Cues,
    ) -> Decision:
        """A request clause: a known place, a random one, or an unknown place (no motion)."""
        dest = destination(request, idx, cs)
        wants_random = _random_cue([request], cs, places=True)
        scored = score_places(clauses, idx, cs)
        if dest.explicit:
            for r in scored:
                if r.score < THRESHOLD_EXPLICIT:
                    break
                if head_ok(r.place, dest):
                    return _go(r, f"named destination {dest.mentioned!r}")
            if wants_random:
                return _random_move(world, snapshot, rng, "random place requested")
            return Decision("chat", query="unknown_place", mentioned=dest.mentioned, reason="no waypoint matches")
        if scored and scored[0].score >= THRESHOLD_IMPLICIT:
            return _go(scored[0], "destination grounded in the utterance")
        if wants_random or _random_cue(clauses, cs):
            return _random_move(world, snapshot, rng, "random place requested")
        # No place fits. Name what the user talked about, if anything, for the reply.
        talked = [c.words[k] for c in clauses for k, _ in content_words(c, cs)]
        if request.motion_at < 0 and not talked:
            return Decision("chat", query="other", reason="suggestion without a place")
        if not talked:
            return Decision("chat", query="other", reason="motion verb without a destination")
        return Decision("chat", query="unknown_place", mentioned=" ".join(talked[:4]), reason="no waypoint fits")

    def _bare_place(self, clauses: list[Clause], idx: WorldIndex, cs: Cues) -> Decision | None:
        """A short utterance that is only a place name: "The cash desk, please."."""
        content = [s for c in clauses for _, s in content_words(c, cs)]
        if not content or len(content) > 4 or len(clauses) > 2:
            return None
        if any(w in cs.pronouns for c in clauses for w in c.words):
            return None  # "I like pizza" is a statement about the user, not a place name
        scored = score_places(clauses, idx, cs)
        best = scored[0] if scored else None
        if best is None or best.score < THRESHOLD_IMPLICIT:
            return None
        # A word of one or two letters names a place only as the whole of one of its names ("TV"),
        # not as a piece of one ("fi" of "sci-fi", which a stray byte or two can spell).
        named = any(s in best.place.name_tokens and (len(s) > 2 or (s,) in best.place.phrases) for s in content)
        if named and all(best.place.matches(s) for s in content if s not in idx.generic):
            return _go(best, "bare place name")
        return None


def _go(r: Scored, why: str) -> Decision:
    return Decision("move", target=r.place.waypoint.id, reason=f"{why} (score {r.score:.2f})")


def _random_cue(clauses: Sequence[Clause], cs: Cues, places: bool = False) -> bool:
    """Whether the choice is left to the robot; ``places`` also counts "anywhere", "somewhere"."""
    return any(has_cue(c.stems, cs.random) or (places and has_cue(c.stems, cs.random_places)) for c in clauses)


def _random_move(world: World, snapshot: Snapshot | None, rng: random.Random | None, why: str) -> Decision:
    """A waypoint drawn from ``rng``: not the current target, nor the one the robot stands at."""
    rng = rng or random.Random()
    avoid: set[str] = set()
    if snapshot is not None:
        if snapshot.target is not None:
            avoid.add(snapshot.target.id)
        for wp in world.waypoints:
            if math.hypot(wp.pose.x - snapshot.pose.x, wp.pose.y - snapshot.pose.y) < NEAR_WAYPOINT_M:
                avoid.add(wp.id)
    pool = [wp.id for wp in world.waypoints if wp.id not in avoid] or list(world.waypoint_ids)
    return Decision("move", target=rng.choice(pool), random_choice=True, reason=why)
