"""The facts each situation's robot line carries, whatever the frame: ``prompts/situations.toml``, typed.

:func:`situation_facts` loads and checks the file once. :meth:`SituationFacts.required`
says which facts a line must carry at one moment (the situation's case that holds, the
facts whose fields are available), and :func:`missing_facts` which of them a text does
not say. The rules narrator's phrasings, the audit and the model narrator's guard all
use them, so that the three frames say the same facts.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from functools import cache
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from core.errors import MentalistError
from core.language.rules.text import load_prompt

NUMBER_FIELDS = frozenset({"x", "y", "yaw", "tx", "ty", "tyaw", "distance", "eta", "nav_time", "recoveries"})
PERCENT_FIELDS = frozenset({"confidence_pct"})


class SituationsError(MentalistError):
    """prompts/situations.toml is malformed."""


class Fact(BaseModel):
    """One fact: said when every field of one of its groups is said."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    doc: str = ""
    any_of: tuple[tuple[str, ...], ...] = Field(min_length=1)

    @field_validator("any_of")
    @classmethod
    def _groups_not_empty(cls, v: tuple[tuple[str, ...], ...]) -> tuple[tuple[str, ...], ...]:
        if any(not group for group in v):
            raise ValueError("a group of fields is empty")
        return v

    def available(self, fields: Mapping[str, str]) -> list[tuple[str, ...]]:
        """The groups whose fields all have values now."""
        return [g for g in self.any_of if all(f in fields for f in g)]


class Situation(BaseModel):
    """What one situation's line carries: ``facts``, or a case's own list while the case holds."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    doc: str = ""
    facts: tuple[str, ...] = ()
    cases_: dict[str, tuple[str, ...]] = Field(default_factory=dict, alias="cases")  # case -> facts, in order

    def cases(self) -> list[tuple[str, tuple[str, ...]]]:
        """(case, facts) in the order written, then ("any", facts)."""
        return [*self.cases_.items(), ("any", self.facts)]

    def all_facts(self) -> set[str]:
        return {f for _, facts in self.cases() for f in facts}


class SituationFacts(BaseModel):
    """``prompts/situations.toml``: the facts, and each situation's list of them."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    facts: dict[str, Fact]
    situations: dict[str, Situation]

    @model_validator(mode="after")
    def _known_facts(self) -> SituationFacts:
        for name, sit in self.situations.items():
            unknown = sorted(sit.all_facts() - self.facts.keys())
            if unknown:
                raise ValueError(f"situation {name!r} names unknown facts {', '.join(unknown)}")
        return self

    def situation(self, name: str) -> Situation:
        try:
            return self.situations[name]
        except KeyError:
            raise SituationsError(
                f"prompts/situations.toml has no situation {name!r}; add it with the facts its line carries"
            ) from None

    def case_facts(self, situation: str, holds: Mapping[str, bool]) -> tuple[str, tuple[str, ...]]:
        """(case, facts) of the first case of ``situation`` whose condition ``holds``."""
        for case, facts in self.situation(situation).cases():
            if case == "any" or holds.get(case, False):
                return case, facts
        raise AssertionError("unreachable: 'any' always holds")  # pragma: no cover

    def required(self, situation: str, holds: Mapping[str, bool], fields: Mapping[str, str]) -> list[str]:
        """The facts a line of ``situation`` must say now: its case's, those whose fields are available."""
        _, facts = self.case_facts(situation, holds)
        return [f for f in facts if self.facts[f].available(fields)]

    def missing(
        self, text: str, situation: str, holds: Mapping[str, bool], fields: Mapping[str, str], language: str = "en"
    ) -> list[str]:
        """The required facts ``text`` does not say (see :func:`says_fields`); ``language``: the line's
        (a name is said with or without its article there: "alla cassa" says "la cassa")."""
        return [
            f
            for f in self.required(situation, holds, fields)
            if not any(says_fields(text, g, fields, language) for g in self.facts[f].available(fields))
        ]


def _says_name(text: str, value: str, language: str = "en") -> bool:
    v = value.rstrip("…").strip()
    if not v:
        return True
    forms = [v]
    if language != "en":
        from core.language.wording import values

        forms = values(language).forms(v)
    return any(re.search(rf"(?<!\w){re.escape(f)}(?!\w)", text, re.IGNORECASE) is not None for f in forms)


def _says_number(text: str, value: str) -> bool:
    return re.search(rf"(?<![\w.]){re.escape(value)}(?![\d])", text) is not None


def says_field(text: str, name: str, value: str, language: str = "en") -> bool:
    """Whether ``text`` says the field ``name`` with the value ``value`` (as the narrator formats it)."""
    if name in PERCENT_FIELDS:
        return re.search(rf"(?<![\d.]){re.escape(value)}\s*(%|percent\b)", text, re.IGNORECASE) is not None
    if name in NUMBER_FIELDS:
        return _says_number(text.replace("\u2212", "-"), value)
    if name == "places":  # a list: said when two thirds of it are (a model drops some of a long list)
        names = value.split(", ")
        return 3 * sum(_says_name(text, p, language) for p in names) >= 2 * len(names)
    return _says_name(text, value, language)


def says_fields(text: str, group: Sequence[str], fields: Mapping[str, str], language: str = "en") -> bool:
    return all(says_field(text, f, fields[f], language) for f in group)


def template_says(template_fields: set[str], facts: SituationFacts, fact: str) -> bool:
    """Whether a phrasing naming ``template_fields`` says ``fact`` whenever it can be used.

    A template is used only when all its fields are available, so it says the fact when it
    names every field of one group.
    """
    return any(set(g) <= template_fields for g in facts.facts[fact].any_of)


def parse_situations(data: Mapping[str, Any], source: str = "prompts/situations.toml") -> SituationFacts:
    """The decoded TOML, typed; a clear one-line :class:`SituationsError` when it is malformed."""
    from core.language.rules.narrator import case_names

    known = case_names()
    raw = dict(data)
    sits = {}
    for name, table in dict(raw.get("situations", {})).items():
        table = dict(table)
        cases = {k: table.pop(k) for k in list(table) if k not in ("doc", "facts")}
        unknown = [k for k in cases if k not in known or k == "any"]
        if unknown:
            raise SituationsError(
                f"{source}: situations.{name}: unknown case {unknown[0]!r}; use one of "
                f"{', '.join(k for k in known if k != 'any')} (or facts)"
            )
        sits[name] = {**table, "cases": cases}
    raw["situations"] = sits
    try:
        return SituationFacts.model_validate(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"])
        raise SituationsError(f"{source}: {where}: {err['msg']}") from None


@cache
def situation_facts() -> SituationFacts:
    """``prompts/situations.toml``, loaded once."""
    return parse_situations(load_prompt("situations.toml"))


__all__ = [
    "Fact",
    "Situation",
    "SituationFacts",
    "SituationsError",
    "parse_situations",
    "says_field",
    "says_fields",
    "situation_facts",
    "template_says",
]
