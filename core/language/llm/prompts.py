"""The model layers' prompts, as data: prompt files, the command prompt of a world, the narration turn.

Every prompt is a file of ``prompts/`` (``llm_command.txt``, ``llm_narrator_FRAME.txt``,
``llm.toml``): a byte-stable system prompt and fixed few-shot turns, then one
variable user turn. The command prompt holds the world's waypoint knowledge, a
short belief snapshot and the user's words, never the explanation frame; its reply
is one JSON object (:func:`decision_schema`, :func:`decision_gbnf`,
:func:`decision_options`), checked by :func:`parse_decision`. A narration's user
turn is a SITUATION line and FACTS, with the numbers already formatted by the rules
narrator's ``format_number``.
"""

from __future__ import annotations

import json
import random
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from importlib import resources
from typing import Any

from core.language.interfaces import Engine
from core.language.llm.generation import Messages, prefix_key
from core.language.notices import Notices
from core.language.rules.narrator import snapshot_fields
from core.language.rules.text import stem, words
from core.language.types import PAST_QUERIES, QUERIES, SITUATIONS, Decision, Frame, Snapshot
from core.nav.status import ACTIVE_STATUSES, SUCCEEDED
from core.world import World

NONE = "none"
# Queries a model never answers with: refusing input is the rules' call, and asking which of two
# places is the semantic layer's (core.language.semantic.dialogue), which knows the two.
# Nor with a question about the past: the rules recognise those (core.language.rules.past) and the memory answers.
MODEL_NEVER = frozenset({"invalid", "clarify"}) | PAST_QUERIES

_SECTION = re.compile(r"^\[(system|user|assistant)\]\s*$")
PLACEHOLDER = re.compile(r"\{(\w+)\}")  # a field of a prompt file, a fact line or a lead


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
        return PLACEHOLDER.sub(lambda m: fields.get(m.group(1), m.group(0)), body)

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
def _language_settings(language: str) -> dict[str, Any]:
    """``prompts/llm.<language>.toml``: the FACTS lines and the leads in another language than English."""
    from core.language.locale import suffixed

    data = tomllib.loads(_prompt_text(suffixed("llm.toml", language)))
    missing = sorted(llm_settings()["facts"].keys() - data.get("facts", {}).keys())
    if missing:
        raise ValueError(f"prompts/{suffixed('llm.toml', language)} lacks facts: {', '.join(missing)}")
    return data


def lead_settings(language: str = "en") -> dict[str, Any]:
    """The [leads] of each frame: ``prompts/llm.toml``'s for English, ``prompts/llm.<language>.toml``'s else."""
    if language == "en":
        return dict(llm_settings().get("leads", {}))
    return dict(_language_settings(language).get("leads", {}))


def fact_settings(language: str = "en") -> dict[str, str]:
    """The FACTS lines (``[facts]``) the model gets: llm.toml's, or llm.<language>.toml's."""
    return dict((llm_settings() if language == "en" else _language_settings(language))["facts"])


@cache
def narrator_prompt(frame: Frame, language: str = "en") -> ChatPrompt:
    """The frame's prompt file, ``prompts/llm_narrator_FRAME.txt`` (``llm_narrator_FRAME.<language>.txt``)."""
    from core.language.locale import suffixed

    return parse_chat_prompt(_prompt_text(suffixed(f"llm_narrator_{frame.value}.txt", language)))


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


def skip_cold(engine: Engine, messages: Messages, wait: bool, notices: Notices, label: str) -> bool:
    """Whether to skip the model this time because its prompt prefix is not evaluated yet.

    On one core a cold prefix costs seconds (~80 tokens/s); rather than make the
    user wait, the prefix is evaluated in the background and the rules answer.
    """
    if wait or not engine.capabilities.prefetch or engine.is_cached(messages):
        return False
    engine.prefetch(messages)
    notices.failure(
        f"cold-{prefix_key(messages)}",
        f"{label}: evaluating a new prompt in the background; the rules answer meanwhile"
        " (`mentalist prepare` evaluates a session's prompts ahead, once)",
    )
    return True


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
    elif snapshot.target is not None and snapshot.nav.status in ACTIVE_STATUSES:
        state = f"(The robot is going to {snapshot.target.id}.)\n"
    elif snapshot.target is not None and snapshot.nav.status == SUCCEEDED:
        state = f"(The robot is at {snapshot.target.id}.)\n"
    else:
        state = ""
    # Whitespace collapsed: the words are data, and newlines would imitate prompt structure.
    return state + " ".join(text.split())[:400]


# Facts that hold for as long as a goal does: a line that starts with them can be evaluated
# before it is said (LLMNarrator.anticipate).
STABLE_FACTS = frozenset({"target", "target_name", "target_xy", "places", "mentioned", "world"})


def _narration_parts(
    situation: str, frame: Frame, snapshot: Snapshot, decision: Decision | None, language: str = "en"
) -> tuple[str, list[tuple[str, str]]]:
    """The SITUATION line and the (fact key, fact line) pairs of one narration (the facts' names and
    values in ``language``: the line says them so)."""
    cfg = llm_settings()
    sit = cfg["situations"][situation]
    fields = snapshot_fields(snapshot, decision, random.Random(0), language)
    lines = []
    facts = fact_settings(language)
    for key in sit.get(f"facts_{frame.value}", sit.get("facts", [])):
        template = facts[key]
        names = set(PLACEHOLDER.findall(template))
        if names <= fields.keys():
            lines.append((key, template.format_map(fields)))
    return f"SITUATION: {sit['say']}", lines


def narration_user_turn(
    situation: str, frame: Frame, snapshot: Snapshot, decision: Decision | None, language: str = "en"
) -> str:
    """SITUATION and FACTS for one narration (the variable part of the prompt)."""
    head, lines = _narration_parts(situation, frame, snapshot, decision, language)
    facts = "\n".join(line for _, line in lines) if lines else "(none)"
    return f"{head}\nFACTS:\n{facts}"


def narration_head(
    situation: str, frame: Frame, snapshot: Snapshot, decision: Decision | None = None, language: str = "en"
) -> str:
    """The start of :func:`narration_user_turn` that stays the same while the goal does:
    the SITUATION line and the leading facts in :data:`STABLE_FACTS`."""
    head, lines = _narration_parts(situation, frame, snapshot, decision, language)
    text = f"{head}\nFACTS:\n"
    for i, (key, line) in enumerate(lines):
        if key not in STABLE_FACTS:
            break
        text += line + ("\n" if i + 1 < len(lines) else "")
    return text
