"""Model-backed language layers: a command interpreter and a narrator over an engine.

:class:`LLMInterpreter` turns the user's words into a :class:`Decision`. The
prompt holds the world's waypoint knowledge, a short belief snapshot and the
user's words — never the explanation frame — and the reply is constrained to
one JSON object (a grammar for llama.cpp, a JSON schema for servers), then
validated. By default (``mode="combined"``) the rules interpreter decides
whatever it can decide outright (a place named, a stop, a clear question,
refused input) and the model is consulted only when the rules found no place
(an indirect reference they could not ground); see :func:`needs_model`.

:class:`LLMNarrator` says a snapshot in the active frame. The frame prompts are
editable files (``prompts/llm_narrator_FRAME.txt``), the facts go in as lines
with the numbers already formatted by the rules narrator's ``format_number``
(``prompts/llm.toml``), and every finished text passes a guard (the audit plus
sanity checks, :func:`guard`) or is refused: one retry, then the rules
narrator's line. Refused generations are kept in ``Utterance.rejected``.

Every model call has a deadline; any failure (timeout, garbage, server down,
cancel) gives the rules' answer for that call and a notice
(:meth:`Notices.pop`) for the session to show and record.
"""

from __future__ import annotations

import json
import math
import random
import re
import threading
import time
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from functools import cache
from importlib import resources
from typing import Any, Protocol

from core.language.audit import audit_utterance
from core.language.llm.engine import Generation, Messages, TokenSink, prefix_key
from core.language.rules.interpreter import ACTIVE_STATUSES, RulesInterpreter, stem, words
from core.language.rules.narrator import RulesNarrator, format_number, snapshot_fields
from core.language.types import QUERIES, SITUATIONS, Decision, Frame, Snapshot, Utterance
from core.world import World

NONE = "none"
MODES = ("combined", "llm", "rules")
CANCELED = "canceled"  # the reason recorded for a narration a new command superseded
DECIDE, NARRATE = "decide", "narrate"  # engine job tags: one engine may serve both layers
# Chat queries the rules answer outright; "other" and "unknown_place" mean they found no place.
RULES_SURE_QUERIES = frozenset(QUERIES) - {"other", "unknown_place"}
# Queries a model never answers with: refusing input is the rules' call, and asking which of two
# places is the semantic layer's (core.language.semantic.dialogue), which knows the two.
MODEL_NEVER = frozenset({"invalid", "clarify"})


class Engine(Protocol):
    """What the layers need of a model (``llm_engine.LocalEngine`` or ``ServerEngine``)."""

    def generate(
        self,
        messages: Messages,
        *,
        schema: dict[str, Any] | None = None,
        grammar: Any = None,
        max_tokens: int = 60,
        temperature: float = 0.0,
        stop: Sequence[str] = (),
        on_token: TokenSink | None = None,
        timeout: float = 10.0,
        first_token_timeout: float | None = None,
        repeat_penalty: float = 1.1,
        seed: int = 0,
        prefill: str = "",
        tag: str = "",
    ) -> Generation: ...

    def cancel(self, tag: str | None = None) -> None: ...

    def close(self) -> None: ...


# ---------------------------------------------------------------- notices


class Notices:
    """Human-readable notices for the session, thread-safe, one per change of state.

    A failing server would otherwise say "server down" on every call: a
    failure is reported once per key until a success on that key, which is
    reported too ("answering again").
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._items: list[str] = []
        self._failing: set[str] = set()

    def add(self, message: str) -> None:
        """Queue a notice."""
        with self._lock:
            self._items.append(message)

    def failure(self, key: str, message: str) -> None:
        """Queue ``message`` unless ``key`` is already failing."""
        with self._lock:
            if key not in self._failing:
                self._failing.add(key)
                self._items.append(message)

    def success(self, key: str, message: str) -> None:
        """Queue ``message`` if ``key`` was failing (it recovered)."""
        with self._lock:
            if key in self._failing:
                self._failing.discard(key)
                self._items.append(message)

    def pop(self) -> list[str]:
        """The notices since the last call, oldest first."""
        with self._lock:
            items, self._items = self._items, []
        return items


# ---------------------------------------------------------------- prompt files

_SECTION = re.compile(r"^\[(system|user|assistant)\]\s*$")
_PLACEHOLDER = re.compile(r"\{(\w+)\}")


@dataclass(frozen=True)
class ChatPrompt:
    """A system prompt and fixed few-shot turns: the byte-stable prefix of every call."""

    system: str
    turns: tuple[tuple[str, str], ...]  # (role, content), user/assistant alternating

    def messages(self, user: str) -> list[dict[str, str]]:
        """The chat for one call: the fixed prefix, then ``user``."""
        out = [{"role": "system", "content": self.system}]
        out += [{"role": role, "content": content} for role, content in self.turns]
        out.append({"role": "user", "content": user})
        return out


def _prompt_text(name: str) -> str:
    return resources.files("prompts").joinpath(name).read_text(encoding="utf-8")


def parse_chat_prompt(text: str, fields: Mapping[str, str] | None = None) -> ChatPrompt:
    """A prompt file: ``#`` comment lines, then ``[system]``, ``[user]``, ``[assistant]`` sections.

    ``{name}`` is replaced for the names in ``fields`` only, so JSON braces in
    the examples stay as written.
    """
    fields = fields or {}
    sections: list[tuple[str, list[str]]] = []
    for line in text.splitlines():
        m = _SECTION.match(line)
        if m:
            sections.append((m.group(1), []))
        elif sections:
            sections[-1][1].append(line)
        elif line.strip() and not line.lstrip().startswith("#"):
            raise ValueError(f"text before the first section: {line!r}")

    def fill(lines: list[str]) -> str:
        body = "\n".join(lines).strip()
        return _PLACEHOLDER.sub(lambda m: fields.get(m.group(1), m.group(0)), body)

    if not sections or sections[0][0] != "system":
        raise ValueError("a prompt starts with a [system] section")
    turns = tuple((role, fill(lines)) for role, lines in sections[1:])
    for i, (role, _) in enumerate(turns):
        if role != ("user" if i % 2 == 0 else "assistant"):
            raise ValueError("the example turns must alternate [user], [assistant]")
    if len(turns) % 2:
        raise ValueError("the last example [user] turn has no [assistant] reply")
    return ChatPrompt(fill(sections[0][1]), turns)


@cache
def llm_settings() -> dict[str, Any]:
    """``prompts/llm.toml``: situation descriptions and fact lines for the narrator."""
    data = tomllib.loads(_prompt_text("llm.toml"))
    missing = [s for s in SITUATIONS if s not in data.get("situations", {})]
    if missing:
        raise ValueError(f"prompts/llm.toml lacks situations: {', '.join(missing)}")
    return data


@cache
def narrator_prompt(frame: Frame) -> ChatPrompt:
    """The frame's prompt file, ``prompts/llm_narrator_FRAME.txt``."""
    return parse_chat_prompt(_prompt_text(f"llm_narrator_{frame.value}.txt"))


# ---------------------------------------------------------------- command layer


def decision_schema(world: World) -> dict[str, Any]:
    """The JSON schema of a decision in ``world``: a waypoint id or "none", one of QUERIES or "none"."""
    return {
        "type": "object",
        "properties": {
            "action": {"type": "string", "enum": ["move", "chat", "stop"]},
            "target": {"type": "string", "enum": [*world.waypoint_ids, NONE]},
            "query": {"type": "string", "enum": [*(q for q in QUERIES if q != "clarify"), NONE]},
        },
        "required": ["action", "target", "query"],
        "additionalProperties": False,
    }


def _gbnf_alt(options: Sequence[str]) -> str:
    return " | ".join(json.dumps(o) for o in options)


def decision_gbnf(world: World) -> str:
    """A llama.cpp grammar for the canonical instances of :func:`decision_schema`.

    Tighter than the schema (and than llama.cpp's generic schema grammar): keys
    in order, no free whitespace, and the fields consistent with the action (a
    move has a target, a chat a query), so a small model spends no tokens on
    layout and cannot produce a move without a place.
    """
    q = '"\\"query\\": \\""'
    t = '"\\"target\\": \\""'
    return "\n".join(
        [
            'root ::= "{\\"action\\": \\"" (move | chat | stop)',
            f'move ::= "move\\", " {t} place "\\", " {q} "none\\"}}"',
            f'chat ::= "chat\\", " {t} "none\\", " {q} query "\\"}}"',
            f'stop ::= "stop\\", " {t} "none\\", " {q} "none\\"}}"',
            f"place ::= {_gbnf_alt(world.waypoint_ids)}",
            f"query ::= {_gbnf_alt([q for q in QUERIES if q not in MODEL_NEVER])}",
        ]
    )


def decision_options(world: World) -> list[str]:
    """Every canonical instance of :func:`decision_schema` that makes sense (a move has a place, a chat a query).

    The same texts :func:`decision_gbnf` admits, as a list: the embedded engine picks one of them.
    """

    def js(action: str, target: str, query: str) -> str:
        return json.dumps({"action": action, "target": target, "query": query})

    out = [js("move", wp, NONE) for wp in world.waypoint_ids]
    out += [js("chat", NONE, q) for q in QUERIES if q not in MODEL_NEVER]
    out.append(js("stop", NONE, NONE))
    return out


def parse_decision(text: str, world: World) -> tuple[Decision | None, str]:
    """The model's reply as a Decision, or (None, why it is not one)."""
    try:
        data = json.loads(text.strip())
    except ValueError:
        return None, f"not JSON: {text[:60]!r}"
    if not isinstance(data, dict):
        return None, "not a JSON object"
    action, target, query = data.get("action"), data.get("target"), data.get("query")
    if action not in ("move", "chat", "stop"):
        return None, f"unknown action {action!r}"
    if action == "move":
        if target not in world.waypoint_ids:
            return None, f"target {target!r} is not a waypoint of {world.name}"
        return Decision("move", target=target), ""
    if action == "stop":
        return Decision("stop"), ""
    if query not in QUERIES or query in MODEL_NEVER:
        query = "other"
    return Decision("chat", query=query), ""


def _cold(engine: Engine, messages: Messages, wait: bool, notices: Notices, label: str) -> bool:
    """Whether to skip the model this time because its prompt prefix is not evaluated yet.

    On one core a cold prefix costs seconds (~80 tokens/s); rather than make the
    user wait, the prefix is evaluated in the background and the rules answer.
    """
    is_cached = getattr(engine, "is_cached", None)
    if wait or is_cached is None or is_cached(messages):
        return False
    engine.prefetch(messages)  # type: ignore[attr-defined]
    notices.failure(
        f"cold-{prefix_key(messages)}",
        f"{label}: evaluating a new prompt in the background; the rules answer meanwhile"
        " (`mentalist prepare` evaluates a session's prompts ahead, once)",
    )
    return True


def needs_model(rules: Decision) -> bool:
    """Whether the combined interpreter asks the model after the rules decided ``rules``.

    The rules are reliable when they decide something: a place named or
    grounded, a random pick, a stop, a recognised question, refused input
    (which must never reach the model as an instruction). What they cannot do
    is resolve an indirect reference whose words the world file lacks: those
    end as "other" or "unknown_place", and only those go to the model.
    """
    return rules.action == "chat" and rules.query not in RULES_SURE_QUERIES


def _clue(world: World, index: int) -> str:
    """A description word of waypoint ``index`` that no other waypoint's text has (for an example)."""
    wp = world.waypoints[index]
    others = {
        stem(w)
        for o in world.waypoints
        if o.id != wp.id
        for w in words(" ".join([o.name, o.id, *o.aliases, o.description]))
    }
    own = {stem(w) for w in words(" ".join([wp.name, wp.id, *wp.aliases]))}
    for w in words(wp.description):
        if len(w) > 3 and stem(w) not in others and stem(w) not in own:
            return w
    return wp.name


def command_prompt(world: World) -> ChatPrompt:
    """The command prompt for ``world`` (``prompts/llm_command.txt``), from the world file alone."""
    places = []
    for wp in world.waypoints:
        aliases = [a for a in wp.aliases if a.lower() not in (wp.name.lower(), wp.id)]
        also = f"; {', '.join(aliases)}" if aliases else ""
        places.append(f"{wp.id}: {wp.name}{also}; {wp.description}")
    a = world.waypoints[0]
    b = world.waypoints[1 if len(world.waypoints) > 1 else 0]
    fields = {
        "world": world.display_name or world.name,
        "places": "\n".join(places),
        "id_a": a.id,
        "name_a": a.name,
        "id_b": b.id,
        "name_b": b.name,
        "clue_b": _clue(world, 1 if len(world.waypoints) > 1 else 0),
    }
    return parse_chat_prompt(_prompt_text("llm_command.txt"), fields)


def command_user_turn(text: str, snapshot: Snapshot | None) -> str:
    """The variable part of a command prompt: a short belief snapshot, then the user's words."""
    if snapshot is None:
        state = ""
    elif snapshot.target is not None and snapshot.nav.status in ("ACCEPTED", "EXECUTING"):
        state = f"(The robot is going to {snapshot.target.id}.)\n"
    elif snapshot.target is not None and snapshot.nav.status == "SUCCEEDED":
        state = f"(The robot is at {snapshot.target.id}.)\n"
    else:
        state = ""
    # Whitespace collapsed: the words are data, and newlines would imitate prompt structure.
    return state + " ".join(text.split())[:400]


class LLMInterpreter:
    """The user's words -> :class:`Decision`, with the model, the rules, or both (see the module doc).

    ``mode``: ``combined`` (the default: the rules first, the model for what
    they cannot ground), ``llm`` (the model decides everything except refused
    input), ``rules`` (no model; for measurements). Greedy decoding and a
    frame-free prompt make the decision a function of the words, the world
    and the snapshot only.
    """

    def __init__(
        self,
        engine: Engine,
        *,
        mode: str = "combined",
        timeout: float = 8.0,
        notices: Notices | None = None,
        rules: RulesInterpreter | None = None,
        label: str = "language model",
        constrain: str = "choice",
        min_prob: float = 0.0,
        wait_cold: bool = False,
    ) -> None:
        if constrain not in ("choice", "grammar"):
            raise ValueError(f"unknown constraint {constrain!r}; use choice or grammar")
        if mode not in MODES:
            raise ValueError(f"unknown interpreter mode {mode!r}; use one of {', '.join(MODES)}")
        self.engine = engine
        self.mode = mode
        self.timeout = timeout
        self.notices = notices or Notices()
        self.rules = rules or RulesInterpreter()
        self.label = label
        # Combined mode: a model's move needs at least this probability (where the engine reports one).
        self.min_prob = min_prob
        # False: a prompt not evaluated yet (a new world, seconds of prefill on one core) is
        # evaluated in the background while the rules decide; True: wait for it.
        self.wait_cold = wait_cold
        # The embedded engine picks among the schema's instances (see LocalEngine.choose); a server,
        # or constrain="grammar", generates under a grammar or JSON schema instead.
        self.constrain = constrain if hasattr(engine, "choose") else "grammar"
        self._prompts: dict[int, tuple[World, ChatPrompt, Any]] = {}
        self.last: Any = None  # the last model call, a Generation or a Choice (for benchmarks and logs)

    def _prepared(self, world: World) -> tuple[ChatPrompt, Any]:
        hit = self._prompts.get(id(world))
        if hit is not None and hit[0] is world:
            return hit[1], hit[2]
        prompt = command_prompt(world)
        compile_gbnf = getattr(self.engine, "compile_gbnf", None)
        grammar = compile_gbnf(decision_gbnf(world)) if compile_gbnf and self.constrain == "grammar" else None
        self._prompts[id(world)] = (world, prompt, grammar)
        return prompt, grammar

    def messages(self, text: str, world: World, snapshot: Snapshot | None = None) -> list[dict[str, str]]:
        """The chat the model gets for ``text`` (for tests and benchmarks)."""
        return self._prepared(world)[0].messages(command_user_turn(text, snapshot))

    def warm(self, world: World) -> None:
        """Evaluate the world's prompt prefix in the background (an in-process model), so the first command is fast."""
        prefetch = getattr(self.engine, "prefetch", None)
        if prefetch is not None:
            prefetch(self.messages("hello", world))

    def ask(self, text: str, world: World, snapshot: Snapshot | None = None) -> tuple[Decision | None, str]:
        """The model's own decision for ``text``, or (None, why there is none); no rules involved."""
        prompt, grammar = self._prepared(world)
        messages = prompt.messages(command_user_turn(text, snapshot))
        if _cold(self.engine, messages, self.wait_cold, self.notices, self.label):
            return None, "warming up (its prompt is being evaluated)"
        if self.constrain == "choice":
            gen: Any = self.engine.choose(  # type: ignore[attr-defined]
                messages, decision_options(world), timeout=self.timeout, tag=DECIDE
            )
        else:
            gen = self.engine.generate(
                messages,
                schema=decision_schema(world),
                grammar=grammar,
                max_tokens=48,
                temperature=0.0,
                timeout=self.timeout,
                repeat_penalty=1.0,
                tag=DECIDE,
            )
        self.last = gen
        if not gen.ok:
            self.notices.failure("decide", f"{self.label}: {gen.error}; the rules decide until it answers")
            return None, gen.error
        self.notices.success("decide", f"{self.label}: answering again")
        decision, why = parse_decision(gen.text, world)
        if decision is None:
            return None, f"reply off the schema ({why})"
        return decision, ""

    def interpret(
        self, text: str, world: World, snapshot: Snapshot | None = None, rng: random.Random | None = None
    ) -> Decision:
        """Decide what to do about one utterance. Never raises, never depends on the frame."""
        # The rules always run first: they are the fallback, they refuse bad input before any
        # model sees it, and they draw from ``rng`` the same way in every mode.
        rules = self.rules.interpret(text, world, snapshot, rng)
        if self.mode == "rules" or rules.query == "invalid":
            return rules
        if self.mode == "combined" and not needs_model(rules):
            return replace(rules, reason=f"rules: {rules.reason}")
        try:
            model, why = self.ask(text, world, snapshot)
        except Exception as exc:  # a broken engine must not cost the user an answer
            model, why = None, f"engine error: {exc}"
        if model is None:
            return replace(rules, reason=f"rules fallback ({self.label}: {why}): {rules.reason}")
        if self.mode == "llm":
            if model.action == "chat" and model.query == "unknown_place":
                model = replace(model, mentioned=rules.mentioned)
            return replace(model, reason=f"llm: {model.action} {model.target or model.query or ''}".strip())
        # Combined: the model is asked only to find a place the rules could not ground.
        prob = getattr(self.last, "prob", None)
        if model.action == "move" and prob is not None and prob < self.min_prob:
            return replace(
                rules, reason=f"rules: the model's {model.target} was too unsure (p={prob:.2f}): {rules.reason}"
            )
        if model.action == "move":
            return replace(model, reason=f"llm grounded {model.target} (rules: {rules.reason})")
        return replace(rules, reason=f"rules, the model found no place either: {rules.reason}")

    def cancel(self) -> None:
        """Cancel the running decision (it falls back to the rules)."""
        self.engine.cancel(DECIDE)


# ---------------------------------------------------------------- narration guard

MAX_CHARS = 320
MIN_WORDS = 3
_MARKUP = re.compile(r"[{}\[\]<>|`*#\\]|https?:|<\|")
# The prompt's own structure said back: its headings, or a chat role label opening a sentence.
_ROLE = re.compile(r"\b(SITUATION|FACTS)\b|(?:^|[.!?]\s+)(?i:user|assistant|situation|facts)\s*:")
_QUOTED = re.compile(r"“[^”]*”|\"[^\"]*\"")
_SENTENCE_END = re.compile(r"[.!?][\"”')\]]*$")
# "I don't know..." where the robot does know is a small model's confusion, not modesty.
_DENIAL = re.compile(
    r"\b(sorry|don'?t know|do not know|not sure|unsure|no idea|can'?t find|cannot find|not a (known|mapped)"
    r"|not in the waypoint|not on the map|lookup failed|no goal|not anywhere|nowhere|not going anywhere)\b",
    re.IGNORECASE,
)
NEAR_M = 0.5
_PUNCT = frozenset(".,;:!?'\"()-=%/_’‘“”…")
_PAIR = re.compile(r"\(\s*([-+]?\d+(?:\.\d+)?)\s*,\s*([-+]?\d+(?:\.\d+)?)\s*\)")
# Words right before a coordinate pair that say whose it is (only unambiguous ones: "the goal
# is cancelled at (x, y)" names the robot's own position).
_POSE_CUES = ("i'm at", "i am at", "i'm currently at", "i am currently at", "i'm now at", "position is", "robot is at")
_TARGET_CUES = ("it's at", "it is at")
CUE_GAP = 3  # characters allowed between the cue and the "("
# Claims the snapshot must back: an arrival only once NavigateToPose SUCCEEDED, motion only while it runs.
_ARRIVAL = re.compile(r"\b(reached|arrived|accomplished|achieved|succeeded|made it)\b", re.IGNORECASE)
_MOTION = re.compile(
    r"\b(moving towards|heading to|heading towards|on my way|navigating to|remaining to)\b", re.IGNORECASE
)
# Situations whose line may list places (so naming a place other than the target is no error).
LISTING_SITUATIONS = frozenset(
    {"answer_places", "answer_capability", "answer_greeting", "answer_other", "answer_unknown_place", "answer_identity"}
)


def _looping(text: str) -> bool:
    sentences = [s.strip().lower() for s in re.split(r"(?<=[.!?])\s+", text) if s.strip()]
    if len(sentences) != len(set(sentences)):
        return True
    ws = re.findall(r"[a-z0-9']+", text.lower())
    grams = [tuple(ws[i : i + 5]) for i in range(len(ws) - 4)]
    if len(grams) != len(set(grams)):  # five words said twice: a loop in a one- or two-sentence line
        return True
    return any(ws[i] == ws[i + 1] == ws[i + 2] for i in range(len(ws) - 2))


def _mentions(text: str, name: str) -> bool:
    return bool(name.strip()) and re.search(rf"(?<!\w){re.escape(name)}(?!\w)", text, re.IGNORECASE) is not None


def _says_number(text: str, number: str) -> bool:
    return re.search(rf"(?<![\w.-]){re.escape(number)}(?![\d])", text) is not None


def _pair_problem(text: str, snapshot: Snapshot, targets: set[str]) -> str | None:
    """A coordinate pair said as the wrong thing: the target's after "I'm at", the pose after its name.

    The audit checks that a pair is the pose or the target; a small model swaps them.
    """
    if snapshot.target is None:
        return None
    pose = (format_number(snapshot.pose.x, "coord"), format_number(snapshot.pose.y, "coord"))
    goal = (format_number(snapshot.target.x, "coord"), format_number(snapshot.target.y, "coord"))
    if math.hypot(snapshot.pose.x - snapshot.target.x, snapshot.pose.y - snapshot.target.y) < NEAR_M:
        return None  # at the target either pair is right
    lowered = text.lower()
    cues = [(c, "pose") for c in _POSE_CUES] + [(c, "target") for c in _TARGET_CUES]
    cues += [(f"{n.lower()} at", "target") for n in targets]
    for m in _PAIR.finditer(text):
        before = lowered[max(0, m.start() - 48) : m.start()].rstrip()
        roles = {role for cue, role in cues if cue in before[-len(cue) - CUE_GAP :]}
        if len(roles) != 1:
            continue
        role = roles.pop()
        pair = (m.group(1), m.group(2))
        if role == "pose" and pair == goal:
            return f"says the target's coordinates {m.group(0)} as its own position"
        if role == "target" and pair == pose:
            return f"says its own position {m.group(0)} as the target's"
    return None


_NEGATION = re.compile(r"\b(not|never|no longer|cannot)\b|n't\b", re.IGNORECASE)


def _affirmed(pattern: re.Pattern[str], text: str) -> str | None:
    """The first match of ``pattern`` not negated just before ("could not be achieved")."""
    for m in pattern.finditer(text):
        if not _NEGATION.search(text[max(0, m.start() - 16) : m.start()]):
            return m.group(0)
    return None


def _target_names(snapshot: Snapshot, decision: Decision | None) -> set[str]:
    if snapshot.target is not None:
        return {snapshot.target.name, snapshot.target.id.replace("_", " ")}
    if decision is not None and decision.target:
        return {decision.target.replace("_", " ")}
    return set()


@cache
def _example_names() -> frozenset[str]:
    """Place names the few-shot examples use: said about another world, they were copied."""
    names: set[str] = set()
    for frame in Frame:
        for role, content in narrator_prompt(frame).turns:
            if role != "user":
                continue
            for line in content.splitlines():
                m = re.match(r"(target|asked place|known places): (.*?)(, x = | at \(| \(|$)", line)
                if m:
                    names.update(n.strip() for n in m.group(2).split(",") if n.strip())
    return frozenset(names)


def _content_problem(
    text: str, frame: Frame, situation: str, snapshot: Snapshot, decision: Decision | None, fields: Mapping[str, str]
) -> str | None:
    """Whether the line says what the situation needs, and nothing the snapshot contradicts."""
    sit = llm_settings()["situations"][situation]
    targets = _target_names(snapshot, decision)
    said = text
    text = _QUOTED.sub(" ", text)  # quoted words are an example command or the user's, not a claim
    for need in sit.get(f"must_{frame.value}", sit.get("must", ())):
        if need == "target" and targets and not any(_mentions(text, n) for n in targets):
            return f"does not name the target ({sorted(targets)[0]})"
        if need == "pose" and not (_says_number(text, fields["x"]) and _says_number(text, fields["y"])):
            return f"does not say the position ({fields['x']}, {fields['y']})"
        if need == "confidence" and not re.search(
            rf"(?<![\d.]){re.escape(fields['confidence_pct'])}\s*(%|percent)", text, re.IGNORECASE
        ):
            return f"does not say the confidence ({fields['confidence_pct']}%)"
        if need == "mentioned" and "mentioned" in fields:
            head = fields["mentioned"].rstrip("…").split()[-1]
            if not _mentions(said, head):
                return f"does not name the place asked for ({fields['mentioned']})"
    if not sit.get("denial_ok", False) and _DENIAL.search(text):
        return f"says it does not know or cannot ({_DENIAL.search(text).group(0)!r})"  # type: ignore[union-attr]
    known = {p.lower() for p in snapshot.places} | {n.lower() for n in targets}
    if "mentioned" in fields:
        known.add(fields["mentioned"].lower())
    for name in _example_names():
        if name.lower() not in known and not any(name.lower() in k for k in known) and _mentions(text, name):
            return f"names {name}, copied from the examples"
    if targets and situation not in LISTING_SITUATIONS:
        rest = text
        for n in sorted(targets, key=len, reverse=True):
            rest = re.sub(rf"(?<!\w){re.escape(n)}(?!\w)", " ", rest, flags=re.IGNORECASE)
        for place in sorted(snapshot.places, key=len, reverse=True):
            if place.lower() not in {t.lower() for t in targets} and _mentions(rest, place):
                return f"names {place}, not the target"
    pair = _pair_problem(text, snapshot, targets)
    if pair:
        return pair
    arrived = snapshot.nav.status == "SUCCEEDED"
    moving = snapshot.target is not None and snapshot.nav.status in ACTIVE_STATUSES
    claim = _affirmed(_ARRIVAL, text)
    if claim and not arrived:
        return f"claims an arrival ({claim!r}) while the navigation is {snapshot.nav.status}"
    claim = _affirmed(_MOTION, text)
    if claim and (not moving or situation in ("stop", "stop_idle", "arrived")):
        return f"claims motion ({claim!r}) while not moving"
    say = re.findall(r"[a-z']+", sit["say"].lower())
    spoken = " ".join(re.findall(r"[a-z']+", text.lower()))
    for i in range(len(say) - 4):
        if " ".join(say[i : i + 5]) in spoken:
            return "repeats the prompt's situation line"
    return None


def guard(text: str, frame: Frame, situation: str, snapshot: Snapshot, decision: Decision | None = None) -> str | None:
    """Why a finished generation must not be said, or None.

    Sanity first (length, markup, prompt leaks, loops, an unfinished sentence),
    then content (what the situation needs; no confused denials; no place copied
    from the examples or other than the target), then :func:`audit_utterance`
    (frame markers present, forbidden ones absent, every number grounded).
    """
    t = text.strip()
    if len(t.split()) < MIN_WORDS:
        return "empty or too short"
    if len(t) > MAX_CHARS:
        return f"too long ({len(t)} characters)"
    if _MARKUP.search(t):
        return "markup or JSON"
    if _ROLE.search(t):
        return "prompt structure leaked"
    letters = sum(c.isalpha() for c in t)
    junk = sum(not (c.isalnum() or c.isspace() or c in _PUNCT) for c in t)
    if junk > 0.05 * len(t) or sum("a" <= c.lower() <= "z" for c in t) < 0.8 * letters:
        return "not English prose"
    if _looping(t):
        return "repeats itself"
    if not _SENTENCE_END.search(t):
        return "unfinished sentence"
    fields = snapshot_fields(snapshot, decision, random.Random(0))
    problem = _content_problem(t, frame, situation, snapshot, decision, fields)
    if problem:
        return problem
    result = audit_utterance(t, frame, snapshot)
    if not result.ok:
        return "audit: " + "; ".join(result.problems)
    return None


def _partial_problem(text: str, snapshot: Snapshot) -> bool:
    """Whether text still being generated is already lost: an ungrounded number, markup, rambling.

    Only checks that later tokens cannot repair: a finished number that is not in the
    snapshot (checked at a space, outside an open parenthesis), markup, length.
    """
    if len(text) > MAX_CHARS or _MARKUP.search(text) or _ROLE.search(text):
        return True
    if not text or not text[-1].isspace() or text.count("(") != text.count(")"):
        return False
    if not re.search(r"\d", text):
        return False
    return not audit_utterance(text, Frame.INTENTIONAL, snapshot).grounded


MAX_SENTENCES = 2  # what the prompts ask for; a small model that goes on usually drifts
_BOUNDARY = re.compile(r"[.!?][\"”')]*(?=\s+[\"“(]?[A-Z])")


def sentence_ends(text: str) -> list[int]:
    """Where the complete sentences of ``text`` end (a full stop before a capital, not "0.42")."""
    return [m.end() for m in _BOUNDARY.finditer(text)]


def tidy(text: str, finish: str) -> str:
    """The generation as it would be said: one line, no role label, two sentences, a cut-off tail dropped."""
    t = text.strip().split("\n", 1)[0].strip()
    t = re.sub(r"^(robot|assistant)\s*:\s*", "", t, flags=re.IGNORECASE)
    t = re.sub(r"\(\s+", "(", re.sub(r"\s+\)", ")", t))  # the prompt's "( x, y )" said as "(x, y)"
    ends = sentence_ends(t)
    if len(ends) >= MAX_SENTENCES:
        t = t[: ends[MAX_SENTENCES - 1]]
    elif not _SENTENCE_END.search(t):
        if finish == "length" and ends:
            t = t[: ends[-1]]  # cut by max_tokens: keep the complete sentences
        elif finish != "length" and re.search(r"[\w)%]$", t):
            t += "."  # ended at a newline without its full stop: the sentence is complete
    return t.strip()


# ---------------------------------------------------------------- narrator


# Facts that hold for as long as a goal does: a line that starts with them can be evaluated
# before it is said (LLMNarrator.anticipate).
STABLE_FACTS = frozenset({"target", "target_name", "target_xy", "places", "mentioned", "world"})


def _narration_parts(
    situation: str, frame: Frame, snapshot: Snapshot, decision: Decision | None
) -> tuple[str, list[tuple[str, str]]]:
    """The SITUATION line and the (fact key, fact line) pairs of one narration."""
    cfg = llm_settings()
    sit = cfg["situations"][situation]
    fields = snapshot_fields(snapshot, decision, random.Random(0))
    lines = []
    for key in sit.get(f"facts_{frame.value}", sit.get("facts", [])):
        template = cfg["facts"][key]
        names = set(_PLACEHOLDER.findall(template))
        if names <= fields.keys():
            lines.append((key, template.format_map(fields)))
    return f"SITUATION: {sit['say']}", lines


def narration_user_turn(situation: str, frame: Frame, snapshot: Snapshot, decision: Decision | None) -> str:
    """SITUATION and FACTS for one narration (the variable part of the prompt)."""
    head, lines = _narration_parts(situation, frame, snapshot, decision)
    facts = "\n".join(line for _, line in lines) if lines else "(none)"
    return f"{head}\nFACTS:\n{facts}"


def narration_head(situation: str, frame: Frame, snapshot: Snapshot, decision: Decision | None = None) -> str:
    """The start of :func:`narration_user_turn` that stays the same while the goal does:
    the SITUATION line and the leading facts in :data:`STABLE_FACTS`."""
    head, lines = _narration_parts(situation, frame, snapshot, decision)
    text = f"{head}\nFACTS:\n"
    for i, (key, line) in enumerate(lines):
        if key not in STABLE_FACTS:
            break
        text += line + ("\n" if i + 1 < len(lines) else "")
    return text


MIN_RETRY_S = 1.0  # a retry needs at least this much of the narration's budget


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
        retries: int = 1,
        max_tokens: int = 60,
        temperatures: Sequence[float] = (0.0, 0.7),
        notices: Notices | None = None,
        rules: RulesNarrator | None = None,
        label: str = "language model",
        wait_cold: bool = False,
    ) -> None:
        self.engine = engine
        self.wait_cold = wait_cold  # see LLMInterpreter
        self.timeout = timeout
        self.first_token_timeout = first_token_timeout
        self.retries = retries
        self.max_tokens = max_tokens
        self.temperatures = tuple(temperatures)
        self.notices = notices or Notices()
        self.rules = rules or RulesNarrator()
        self.label = label
        self.last: list[Generation] = []  # the model calls of the last narration (for benchmarks)

    def messages(
        self, situation: str, frame: Frame | str, snapshot: Snapshot, decision: Decision | None = None
    ) -> list[dict[str, str]]:
        """The chat the model gets (for tests and benchmarks)."""
        frame = Frame(frame)
        return narrator_prompt(frame).messages(narration_user_turn(situation, frame, snapshot, decision))

    def lead(
        self, situation: str, frame: Frame | str, active: bool = False, fields: Mapping[str, str] | None = None
    ) -> str:
        """The words the reply starts with (``prompts/llm.toml`` [leads]); empty for a server."""
        if not getattr(self.engine, "supports_prefill", False):
            return ""
        leads = llm_settings().get("leads", {}).get(Frame(frame).value, {})
        state = "active" if active else "idle"
        lead = str(leads.get(f"{situation}_{state}", leads.get(situation, "")))
        if fields is not None and _PLACEHOLDER.search(lead):
            if not set(_PLACEHOLDER.findall(lead)) <= fields.keys():
                return ""
            lead = lead.format_map(fields)
        return lead

    def warm(self, frame: Frame | str, snapshot: Snapshot) -> None:
        """Evaluate the frame's prompt prefix in the background (an in-process model), so the first line is fast."""
        prefetch = getattr(self.engine, "prefetch", None)
        if prefetch is not None:
            prefetch(self.messages("answer_position", frame, snapshot))

    def anticipate(
        self, situation: str, frame: Frame | str, snapshot: Snapshot, decision: Decision | None = None
    ) -> bool:
        """Start evaluating, in the background, the prompt of a line expected soon (an in-process model).

        The session calls it for ``arrived`` while the robot drives: the frame's prompt and
        the start of the line that will not change (SITUATION, the target) are evaluated
        now, so at arrival only the last facts are. Returns whether anything was queued.
        """
        prefetch = getattr(self.engine, "prefetch", None)
        if prefetch is None or situation in llm_settings().get("rules_only", ()):
            return False
        frame = Frame(frame)
        messages = self.messages(situation, frame, snapshot, decision)
        prefetch(messages, head=narration_head(situation, frame, snapshot, decision))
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
        self.last = []
        if situation in llm_settings().get("rules_only", ()):
            return fallback
        try:
            utt = self._generate(situation, frame, snapshot, decision, fallback, seed, on_token, on_reset, t0)
        except Exception as exc:  # a broken engine must not silence the robot
            utt = replace(fallback, source="fallback", rejected=(("", f"engine error: {exc}"),))
        return replace(utt, line_s=time.monotonic() - t0)

    def _generate(
        self,
        situation: str,
        frame: Frame,
        snapshot: Snapshot,
        decision: Decision | None,
        fallback: Utterance,
        seed: int,
        on_token: Callable[[str], None] | None,
        on_reset: Callable[[], None] | None,
        t0: float,
    ) -> Utterance:
        messages = self.messages(situation, frame, snapshot, decision)
        if _cold(self.engine, messages, self.wait_cold, self.notices, self.label):
            return replace(fallback, source="fallback", rejected=(("", "warming up (its prompt is being evaluated)"),))
        active = snapshot.target is not None and snapshot.nav.status in ACTIVE_STATUSES
        lead = self.lead(situation, frame, active, snapshot_fields(snapshot, decision, random.Random(0)))
        rejected: list[tuple[str, str]] = []
        first: float | None = None
        # ``timeout`` bounds the whole narration, retry included: the session waits for one line.
        end = time.monotonic() + self.timeout
        for attempt in range(1 + self.retries):
            left = end - time.monotonic()
            if attempt and left < MIN_RETRY_S:
                rejected.append(("", f"no time left for a retry ({left:.1f} s)"))
                break
            if attempt and on_reset is not None:
                on_reset()
            if lead and on_token is not None:
                on_token(lead)
            sink = _Sink(snapshot, on_token, lead)
            called = time.monotonic() - t0
            gen = self.engine.generate(
                messages,
                max_tokens=self.max_tokens,
                temperature=self.temperatures[min(attempt, len(self.temperatures) - 1)],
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
            text = tidy(gen.text, gen.finish)
            why = guard(text, frame, situation, snapshot, decision)
            if why is None:
                return Utterance(text, frame, situation, "llm", snapshot, tuple(rejected), first)
            rejected.append((gen.text, why))
        return replace(fallback, source="fallback", rejected=tuple(rejected), first_token_s=first)

    def cancel(self) -> None:
        """Cancel the running narration: it returns the rules' line with a ``canceled`` rejection."""
        self.engine.cancel(NARRATE)


class _Sink:
    """Passes tokens on and stops a generation that is already lost (see :func:`_partial_problem`)."""

    def __init__(self, snapshot: Snapshot, on_token: Callable[[str], None] | None, lead: str = "") -> None:
        self.snapshot = snapshot
        self.on_token = on_token
        self.text = lead
        self.aborted = ""
        self.enough = False

    def __call__(self, piece: str) -> bool:
        self.text += piece
        if self.on_token is not None:
            self.on_token(piece)
        if _partial_problem(self.text, self.snapshot):
            self.aborted = "ungrounded number or markup while generating"
            return True
        if len(sentence_ends(self.text)) >= MAX_SENTENCES:
            self.enough = True  # tidy() keeps two sentences: the rest would be generated for nothing
            return True
        return False


def is_canceled(utterance: Utterance) -> bool:
    """Whether a narration was cut short by :meth:`LLMNarrator.cancel` (a new command superseded it)."""
    return bool(utterance.rejected) and utterance.rejected[-1][1] == CANCELED
