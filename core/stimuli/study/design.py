"""The study file: what a stimulus set is made of, parsed and checked.

```toml
name = "paper"
seed = 0
frames = ["intentional", "teleological", "mechanistic"]   # any subset
views = ["plan", "front"]
fps = 10
size = "640x480"
llm = "rules"            # the narrator and decider of every task: any --llm value
design = "between"       # frame between participants (the default), or "within"
burn_in = false          # also write each explained item's videos with its subtitles drawn in
language = "en"          # the participant's language (en, it): pages, measures, robot lines, audit lexicons
# languages = ["en", "it"]   # or several: a between-participants factor, the lists made once per language
matching = "strict"      # the frames matched (facts, length): "strict" fails the build where not, "report" says
description = "What the study asks."     # these three travel into the data export's metadata
authors = ["A. Researcher", "B. Researcher"]
license = "CC-BY-4.0"    # the data's licence: a name or (better) a URL

[completion]             # where participants go at the end (all optional)
url = "https://app.prolific.com/submissions/complete?cc={code}"
code = "C1A2B3"          # one code for all; without it each participant gets a random one
screened_out_url = "https://app.prolific.com/submissions/complete?cc={code}"
screened_out_code = "NOCONSENT"

[[task]]
id = "wellness"
scenario = "paper_bookstore"          # a shipped scenario, or a path relative to this file
ist_mentalistic = "The robot wanted to find the wellness books."      # this task's IST pair
ist_mechanistic = "The robot was programmed to drive to a shelf's coordinates."  # (both or neither)

[[task]]
id = "fridge"
world = "small_house"
steps = [{say = "Go to the fridge.", it = "Vai al frigorifero."}, {until = "arrived", timeout = 120}]
```

A ``say`` step's words are English: the command layer reads them. What the subtitles show of
them in another language of the study is the step's text in that language (``it = "..."`` beside
``say``); a task that plays a scenario gives them as ``say_text = { it = ["...", ...] }``, one per
say step of the scenario in order. A study in another language refuses a say step without its text.
In a study of several languages a task's IST pair is given per language
(``ist_mentalistic = { en = "...", it = "..." }``, the same for ``ist_mechanistic``).

Every error names the file, the task, the field and the fix (:class:`StudyError`). The format is
:class:`StudyFile` with its :class:`TaskEntry` and :class:`CompletionTable` (pydantic models).
A task's ``seed`` overrides the study's, which otherwise seeds every task's session.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

from pydantic import (
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from core.errors import MentalistError
from core.formats import At, TomlModel, describe
from core.formats.stimulus_set import BARE, Completion, ISTSentences
from core.language.types import Frame
from core.session.scenario import STEP_KINDS, Scenario, ScenarioError, load_scenario, parse_scenario
from core.world import WorldError, load_world

VIEWS = ("plan", "front")
DESIGNS = ("between", "within")
MATCHING = ("strict", "report")  # the study's matching: fail the build where frames are not matched, or say so
TOP_KEYS = {
    "name", "description", "seed", "frames", "views", "fps", "size", "llm", "design", "burn_in", "completion", "task",
    "matching",
    "authors", "license", "language", "languages",
}  # fmt: skip
TASK_KEYS = {
    "id", "scenario", "world", "steps", "seed", "description", "ist_mentalistic", "ist_mechanistic", "say_text",
}  # fmt: skip
COMPLETION_KEYS = ("url", "code", "screened_out_url", "screened_out_code")
_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")
# Folder names the layout uses itself: a task may not take them.
RESERVED_IDS = frozenset({BARE, "index", "manifest", "lists", "session", *(f.value for f in Frame)})


class StudyError(MentalistError, ValueError):
    """A study file that cannot be built; the message says file, task, field and fix."""


@dataclass(frozen=True)
class StudyTask:
    """One task of a study: one scripted session, simulated once, narrated in every frame."""

    id: str
    scenario: Scenario
    seed: int
    source: str  # the shipped scenario's name, a scenario file's path, or "inline"
    ist: ISTSentences | None = None  # the task's own InStance-Test sentences (not part of its behaviour)
    # The screen's text of each say step, in order, per language other than English (not part of its behaviour).
    say_text: dict[str, tuple[str, ...]] = field(default_factory=dict)
    # In a study of several languages: the task's IST pair in each of them (``ist`` is the first's).
    ist_by_language: dict[str, ISTSentences] = field(default_factory=dict)

    def spec(self) -> dict[str, Any]:
        """What the behaviour depends on, as plain data (hashed into the task's item keys)."""
        steps = [{"kind": s.kind, "value": s.value, "timeout": s.timeout} for s in self.scenario.steps]
        return {"id": self.id, "world": self.scenario.world, "seed": self.seed, "steps": steps}


@dataclass(frozen=True)
class Study:
    """A parsed, checked study file."""

    name: str
    path: Path
    sha256: str  # of the study file's bytes
    seed: int
    frames: tuple[str, ...]
    views: tuple[str, ...]
    fps: int
    size: tuple[int, int]
    llm: str
    design: str
    tasks: tuple[StudyTask, ...]
    burn_in: bool = False  # explained items' videos also with their subtitles drawn in (<task>/<frame>/)
    completion: Completion = field(default_factory=Completion)  # where participants go at the end
    description: str | None = None  # what the study asks; with authors and license, for the data's metadata
    authors: tuple[str, ...] = ()
    license: str | None = None  # the data's licence: a name or a URL
    matching: str = "strict"  # the frames' match (core/stimuli/matching.py): "strict" fails the build, "report" says
    language: str = "en"  # the participant's language: pages, instruments, the robot's words, the audit's lexicons
    # Every language of the study (the first is ``language``): a between-participants factor, lists per language.
    languages: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not self.languages:
            object.__setattr__(self, "languages", (self.language,))

    @property
    def conditions(self) -> tuple[str, ...]:
        """Every condition an item can be in: ``bare`` and each frame."""
        return (BARE, *self.frames)

    def folder_language(self, language: str) -> str | None:
        """The language as its items' names hold it: None in a set of one language (``<task>/<condition>``)."""
        return language if len(self.languages) > 1 else None

    def item(self, task: str, condition: str, language: str) -> str:
        """The name (and folder) of ``task``'s item in ``condition`` and ``language``."""
        from core.formats.stimulus_set import item_name

        return item_name(task, condition, self.folder_language(language))


def _fail(source: str, place: str, message: str) -> None:
    raise StudyError(f"{source}: {place}: {message}")


def _int_in(key: str, lo: int, hi: int) -> Any:
    """An integer from ``lo`` to ``hi``; the message gives the field's default (from the context) as example."""

    def check(value: Any, info: ValidationInfo) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            example = (info.context or {}).get(key, {"seed": 0, "fps": 10}.get(key))
            raise ValueError(f"expected an integer from {lo} to {hi}, got {value!r}; e.g. {key} = {example}")
        return value

    return BeforeValidator(check)


def _names(key: str, parse: Any, example: str) -> Any:
    """A non-empty list of names, each parsed by ``parse`` (its ValueError says why not) and listed once."""

    def check(raw: Any) -> tuple[str, ...]:
        if not isinstance(raw, list) or not raw or not all(isinstance(x, str) for x in raw):
            raise ValueError(f"expected a non-empty list of names, got {raw!r}; e.g. {key} = {example}")
        out: list[str] = []
        for x in raw:
            try:
                value = parse(x)
            except ValueError as exc:
                raise ValueError(f"{exc}; e.g. {key} = {example}") from None
            if value in out:
                raise ValueError(f"{x!r} is listed twice; list each once")
            out.append(value)
        return tuple(out)

    return BeforeValidator(check)


def _view(text: str) -> str:
    key = text.strip().lower()
    if key not in VIEWS:
        raise ValueError(f"unknown view {text!r}: choose plan or front")
    return key


def _size(value: Any) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d{2,5})\s*x\s*(\d{2,5})\s*", value) if isinstance(value, str) else None
    w, h = (int(m.group(1)), int(m.group(2))) if m else (0, 0)
    if not m or w < 16 or h < 16 or w % 2 or h % 2 or w > 3840 or h > 2160:
        raise ValueError(f'expected "WIDTHxHEIGHT", both even, 16 to 3840x2160, got {value!r}; e.g. "640x480"')
    return w, h


def _llm(spec: Any, base: Path) -> str:
    """The language backend spec checked for its form (a gguf path made relative to ``base``); ValueError if not."""
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f'expected a backend name, got {spec!r}; e.g. llm = "rules"')
    spec = spec.strip()
    if spec in ("rules", "embedded", "auto"):
        return spec
    if spec.startswith("gguf:") and spec[5:].strip():
        path = Path(spec[5:].strip()).expanduser()
        path = path if path.is_absolute() else (base / path)
        if not path.is_file():
            raise ValueError(f"{path}: no such model file; give the path of a .gguf file")
        return f"gguf:{path.resolve()}"
    if spec.startswith("openai:") and spec[7:].strip():
        return spec
    raise ValueError(f"unknown backend {spec!r}; use rules, embedded, gguf:PATH or openai:URL#MODEL")


def check_llm(spec: Any, base: Path, source: str, place: str = "llm") -> str:
    """The language backend spec checked for its form (a gguf path made relative to ``base``)."""
    try:
        return _llm(spec, base)
    except ValueError as exc:
        raise StudyError(f"{source}: {place}: {exc}") from None


def _text(value: Any) -> str:
    if not isinstance(value, str) or not value.strip():
        raise ValueError(f"expected text, got {value!r}")
    return value.strip()


def _language_code(language: Any) -> str:
    """A study language: a code with all its data files and its subtitles' speaker labels; ValueError if not."""
    from core.language.locale import LanguageError, check_language
    from core.stimuli.subtitles import SubtitleLabelsError, speaker_labels

    try:
        speaker_labels(check_language(language))
    except (LanguageError, SubtitleLabelsError) as exc:
        raise ValueError(str(exc)) from None
    return language


def _authors(value: Any) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(a, str) and a.strip() for a in value):
        raise ValueError(f'expected a list of names, got {value!r}; e.g. authors = ["A. Researcher"]')
    return tuple(a.strip() for a in value)


class CompletionTable(TomlModel):
    """``[completion]``: where participants go at the end (all optional; ``{code}`` in a URL is replaced)."""

    model_config = ConfigDict(extra="forbid")

    url: Annotated[str, BeforeValidator(_text)] | None = None
    code: Annotated[str, BeforeValidator(_text)] | None = None
    screened_out_url: Annotated[str, BeforeValidator(_text)] | None = None
    screened_out_code: Annotated[str, BeforeValidator(_text)] | None = None

    @model_validator(mode="before")
    @classmethod
    def _keys(cls, raw: Any) -> Any:
        if not isinstance(raw, dict):
            raise ValueError(f"expected a table: [completion] with {', '.join(COMPLETION_KEYS)}")
        unknown = sorted(set(raw) - set(COMPLETION_KEYS))
        if unknown:
            raise At((", ".join(unknown),), f"unknown key(s); [completion] has {', '.join(COMPLETION_KEYS)}")
        return raw

    @model_validator(mode="after")
    def _urls(self) -> CompletionTable:
        for key in ("url", "screened_out_url"):
            value = getattr(self, key)
            if value is not None and not value.startswith(("https://", "http://")):
                raise At((key,), f"expected an http(s) URL ({{code}} is replaced), got {value!r}")
        return self


class TaskEntry(TomlModel):
    """One ``[[task]]`` (its ``id`` checked before, as it names the task in every message): a shipped
    scenario or a scenario file, or a world with inline steps; a seed; the task's own IST pair."""

    id: str
    scenario: str | None = Field(None, description="a shipped scenario's name, or a path relative to the study file")
    world: Any = Field(None, description="with steps: the world the inline steps play in")
    steps: list[Any] | None = Field(None, description="inline [[steps]] tables, as in a scenario file")
    seed: Annotated[int, _int_in("seed", 0, 2**31 - 1)] | None = Field(None, description="overrides the study's")
    description: Any = None
    ist_mentalistic: Any = Field(None, description="this task's mentalistic IST sentence (both or neither)")
    ist_mechanistic: Any = Field(None, description="this task's mechanistic IST sentence (both or neither)")
    say_text: dict[str, list[str]] | None = Field(
        None, description="with scenario: the screen's text of each say step per language, e.g. { it = [...] }"
    )

    @model_validator(mode="before")
    @classmethod
    def _keys(cls, raw: Any) -> Any:
        unknown = sorted(set(raw) - TASK_KEYS) if isinstance(raw, dict) else []
        if unknown:
            raise At((", ".join(unknown),), f"unknown key(s); a task has {', '.join(sorted(TASK_KEYS))}")
        return raw

    @field_validator("scenario", mode="before")
    @classmethod
    def _ref(cls, ref: Any) -> Any:
        if not isinstance(ref, str) or not ref.strip():
            raise ValueError(f'expected a scenario name or path, got {ref!r}; e.g. "paper_bookstore"')
        return ref

    @field_validator("steps", mode="before")
    @classmethod
    def _steps(cls, steps: Any) -> Any:
        if not isinstance(steps, list):
            raise ValueError(f"expected a list of step tables, each with one of {', '.join(STEP_KINDS)}")
        return steps

    @model_validator(mode="after")
    def _consistent(self) -> TaskEntry:
        given = {k: getattr(self, f"ist_{k}") for k in ("mentalistic", "mechanistic")}
        if any(v is not None for v in given.values()):
            for k, v in given.items():
                per_language = isinstance(v, dict) and v and all(isinstance(x, str) and x.strip() for x in v.values())
                if not (isinstance(v, str) and v.strip()) and not per_language:
                    raise At(
                        (f"ist_{k}",),
                        'give both IST sentences of the task as text (or per language: { en = "...", it = "..." }), '
                        "or neither",
                    )
            if type(given["mentalistic"]) is not type(given["mechanistic"]) or (
                isinstance(given["mentalistic"], dict) and set(given["mentalistic"]) != set(given["mechanistic"])
            ):
                raise At(("ist_mechanistic",), "give both IST sentences in the same form, for the same languages")
        if (self.scenario is None) == (self.steps is None):
            raise At((), 'give either scenario = "NAME" or world = "..." with steps = [...], not both or neither')
        if self.scenario is not None and "world" in self.model_fields_set:
            raise At(("world",), "the scenario names its world; remove world (or use inline steps)")
        if self.say_text is not None and self.steps is not None:
            raise At(("say_text",), 'inline steps give their text beside each say: { say = "...", it = "..." }')
        return self

    def ist(self) -> ISTSentences | None:
        if self.ist_mentalistic is None or isinstance(self.ist_mentalistic, dict):
            return None
        return ISTSentences(mentalistic=self.ist_mentalistic.strip(), mechanistic=self.ist_mechanistic.strip())

    def ist_by_language(self) -> dict[str, ISTSentences]:
        """The IST pair of each language the task gives it in (``{ en = "...", it = "..." }``)."""
        if not isinstance(self.ist_mentalistic, dict):
            return {}
        return {
            lang: ISTSentences(mentalistic=text.strip(), mechanistic=self.ist_mechanistic[lang].strip())
            for lang, text in self.ist_mentalistic.items()
        }


class StudyFile(TomlModel):
    """A study file (``studies/*.toml``): what a stimulus set is made of. Its tasks are checked one by
    one (:class:`TaskEntry`), each named by its id."""

    name: Any = Field(None, description="the study's name (default: the file's stem)")
    description: Annotated[str, BeforeValidator(_text)] | None = Field(None, description="what the study asks")
    authors: Annotated[tuple[str, ...], BeforeValidator(_authors)] = Field((), description="who made the study")
    license: Annotated[str, BeforeValidator(_text)] | None = Field(None, description="the data's licence (a URL)")
    seed: Annotated[int, _int_in("seed", 0, 2**31 - 1)] = Field(0, description="seeds every task's session")
    frames: Annotated[tuple[str, ...], _names("frames", lambda x: Frame.parse(x).value, '["intentional"]')] = Field(
        tuple(f.value for f in Frame), description="the frames narrated (any subset)"
    )
    views: Annotated[tuple[str, ...], _names("views", _view, '["plan", "front"]')] = Field(
        VIEWS, description="the videos of each item: plan, front"
    )
    fps: Annotated[int, _int_in("fps", 1, 60)] = 10
    size: Annotated[tuple[int, int], BeforeValidator(_size)] = Field((640, 480), description='"WIDTHxHEIGHT", even')
    llm: str = Field("rules", description="the narrator and decider of every task: any --llm value")
    design: str = Field("between", description="the frame between participants, or within")
    burn_in: bool = Field(False, description="also write each explained item's videos with its subtitles drawn in")
    matching: str = Field("strict", description='"strict": the build fails where the frames are not matched; "report"')
    completion: CompletionTable | None = None
    language: str = Field("en", description="the participant's language, a code with its data files (en, it)")
    languages: Annotated[tuple[str, ...], _names("languages", _language_code, '["en", "it"]')] | None = Field(
        None, description='several languages, a between-participants factor (lists per language): ["en", "it"]'
    )
    task: list[Any] = Field(description="[[task]], at least one")

    @model_validator(mode="before")
    @classmethod
    def _keys(cls, data: Any) -> Any:
        if isinstance(data, dict):
            unknown = sorted(set(data) - TOP_KEYS)
            if unknown:
                raise At((", ".join(unknown),), f"unknown key(s); a study has {', '.join(sorted(TOP_KEYS))}")
            if not isinstance(data.get("task"), list) or not data["task"]:
                raise At(
                    ("task",),
                    'a study needs at least one [[task]] with an id and a scenario or steps; e.g. id = "t1"',
                )
            if "language" in data and "languages" in data:
                raise At(("languages",), 'give language = "it" (one) or languages = ["en", "it"] (several), not both')
        return data

    @field_validator("name", mode="before")
    @classmethod
    def _name(cls, name: Any) -> Any:
        if not isinstance(name, str) or not name.strip():
            raise ValueError(f'expected a string, got {name!r}; e.g. name = "paper"')
        return name

    @field_validator("llm", mode="before")
    @classmethod
    def _backend(cls, spec: Any, info: ValidationInfo) -> str:
        return _llm(spec, (info.context or {}).get("base", Path()))

    @field_validator("design", mode="before")
    @classmethod
    def _design(cls, design: Any) -> Any:
        if design not in DESIGNS:
            raise ValueError(f'expected "between" or "within", got {design!r}')
        return design

    @field_validator("matching", mode="before")
    @classmethod
    def _matching(cls, value: Any) -> Any:
        if value not in MATCHING:
            raise ValueError(f'expected "strict" or "report", got {value!r}; e.g. matching = "report"')
        return value

    @field_validator("language", mode="before")
    @classmethod
    def _language(cls, language: Any) -> str:
        return _language_code(language)

    @property
    def all_languages(self) -> tuple[str, ...]:
        """The study's languages: ``languages``, or the one ``language``."""
        return self.languages or (self.language,)

    @field_validator("burn_in", mode="before")
    @classmethod
    def _flag(cls, value: Any) -> Any:
        if not isinstance(value, bool):
            raise ValueError(f"expected true or false, got {value!r}; e.g. burn_in = true")
        return value


def _text_of(value: Any, where: str, source: str) -> str:
    if not isinstance(value, str) or not value.strip():
        _fail(source, where, f"expected the say step's words on the screen as text, got {value!r}")
    return " ".join(value.split())


def _split_texts(steps: list[Any], here: str, source: str) -> tuple[list[Any], dict[str, list[str | None]]]:
    """Inline steps without their say texts in other languages, and those texts per language (one per
    say step in order, None where a step has none); a key that is no language with its files is refused."""
    plain: list[Any] = []
    texts: dict[str, list[str | None]] = {}
    n_say = 0
    for n, step in enumerate(steps, 1):
        if not (isinstance(step, dict) and "say" in step):
            plain.append(step)
            continue
        own = {}
        for key in sorted(set(step) - {*STEP_KINDS, "timeout"}):
            try:
                _language_code(key)
            except ValueError as exc:
                _fail(source, f"{here}: step {n}: {key}", f"not a step key nor a study language ({exc})")
            own[key] = _text_of(step[key], f"{here}: step {n}: {key}", source)
        for lang in set(texts) | set(own):
            texts.setdefault(lang, [None] * n_say).append(own.get(lang))
        n_say += 1
        plain.append({k: v for k, v in step.items() if k not in own})
    return plain, texts


def _scenario_texts(t: TaskEntry, scenario: Scenario, here: str, source: str) -> dict[str, list[str | None]]:
    """A scenario task's ``say_text``: one text per say step of the scenario, per language."""
    n_say = sum(1 for step in scenario.steps if step.kind == "say")
    texts: dict[str, list[str | None]] = {}
    for lang, given in (t.say_text or {}).items():
        try:
            _language_code(lang)
        except ValueError as exc:
            _fail(source, f"{here}: say_text.{lang}", str(exc))
        if len(given) != n_say:
            _fail(source, f"{here}: say_text.{lang}", f"{len(given)} text(s) for the scenario's {n_say} say step(s)")
        texts[lang] = [_text_of(x, f"{here}: say_text.{lang}", source) for x in given]
    return texts


def _say_text(
    scenario: Scenario,
    texts: dict[str, list[str | None]],
    languages: tuple[str, ...],
    here: str,
    source: str,
    inline: bool,
) -> dict[str, tuple[str, ...]]:
    """Each study language's (but English's) text of every say step; one line naming the step where one has none."""
    out: dict[str, tuple[str, ...]] = {}
    for lang in (x for x in languages if x != "en"):
        given = texts.get(lang, [])
        says = [(n, step) for n, step in enumerate(scenario.steps, 1) if step.kind == "say"]
        for k, (n, step) in enumerate(says):
            if k >= len(given) or given[k] is None:
                fix = f'add {lang} = "..." beside say' if inline else f"give the task say_text = {{ {lang} = [...] }}"
                _fail(source, f"{here}: step {n} (say {step.value!r})", f"no {lang!r} text for the screen; {fix}")
        out[lang] = tuple(str(x) for x in given[: len(says)])
    return out


def _ist(
    t: TaskEntry, languages: tuple[str, ...], here: str, source: str
) -> tuple[ISTSentences | None, dict[str, ISTSentences]]:
    """The task's IST pair (of the study's first language) and, in a study of several, each language's."""
    by = t.ist_by_language()
    if t.ist_mentalistic is None:
        return None, {}
    if not by:
        if len(languages) > 1:
            example = ", ".join(f'{lang} = "..."' for lang in languages)
            _fail(
                source,
                f"{here}: ist_mentalistic",
                f"a study of several languages gives the pair in each: {{ {example} }}",
            )
        return t.ist(), {}
    missing = [lang for lang in languages if lang not in by]
    if missing:
        _fail(source, f"{here}: ist_mentalistic", f"no IST pair in {', '.join(missing)}; give one per study language")
    return by[languages[0]], ({lang: by[lang] for lang in languages} if len(languages) > 1 else {})


def _task(
    raw: Any, i: int, base: Path, source: str, seed: int, seen: set[str], languages: tuple[str, ...] = ("en",)
) -> StudyTask:
    where = f"task[{i}]"
    if not isinstance(raw, dict):
        _fail(source, where, "each task must be a table ([[task]] with an id)")
    tid = raw.get("id")
    if not isinstance(tid, str) or not _ID.fullmatch(tid):
        _fail(source, f"{where}.id", f"expected a name of letters, digits, _ or - (up to 64), got {tid!r}")
    if tid in RESERVED_IDS:
        _fail(source, f"task {tid}: id", f"{tid!r} is a folder name of the layout; choose another id")
    if tid in seen:
        _fail(source, f"task {tid}: id", "two tasks have this id; give each task its own")
    seen.add(tid)
    here = f"task {tid}"
    try:
        t = TaskEntry.model_validate(raw, context={"seed": seed})
    except ValidationError as exc:
        raise describe(f"{source}: {here}", exc, error=StudyError) from None
    task_seed = seed if t.seed is None else t.seed
    ist, ist_by = _ist(t, languages, here, source)
    if t.scenario is not None:
        path = base / t.scenario
        try:
            scenario = load_scenario(path if path.suffix == ".toml" and path.exists() else t.scenario)
        except ScenarioError as exc:
            _fail(source, f"{here}: scenario", f"{exc}")
        texts = _say_text(scenario, _scenario_texts(t, scenario, here, source), languages, here, source, False)
        return StudyTask(tid, scenario, task_seed, t.scenario, ist, texts, ist_by)
    steps, given = _split_texts(list(t.steps or []), here, source)
    try:
        scenario = parse_scenario({"name": tid, "world": t.world, "steps": steps}, f"{source}: {here}")
    except ScenarioError as exc:
        raise StudyError(str(exc)) from None
    texts = _say_text(scenario, given, languages, here, source, True)
    return StudyTask(tid, scenario, task_seed, "inline", ist, texts, ist_by)


def parse_study(data: dict[str, Any], path: Path, sha256: str = "") -> Study:
    """Check a decoded study table (``path`` names it in errors and anchors relative paths)."""
    source = str(path)
    try:
        f = StudyFile.model_validate(data, context={"base": path.parent})
    except ValidationError as exc:
        raise describe(source, exc, error=StudyError) from None
    name = path.stem if f.name is None else f.name.strip()
    seen: set[str] = set()
    languages = f.all_languages
    tasks = tuple(_task(raw, i, path.parent, source, f.seed, seen, languages) for i, raw in enumerate(f.task))
    for task in tasks:  # the robot names the world's places in each language: a world lacking a name is refused
        for lang in languages:
            try:
                load_world(task.scenario.world).check_names(lang)
            except WorldError as exc:
                _fail(source, f"task {task.id}: world", str(exc))
    completion = Completion(**(f.completion.model_dump(exclude_unset=True) if f.completion else {}))
    return Study(
        name, path, sha256, f.seed, f.frames, f.views, f.fps, f.size, f.llm, f.design, tasks, f.burn_in, completion,
        f.description, f.authors, f.license, f.matching,
        language=languages[0], languages=languages,
    )  # fmt: skip


def load_study(path: str | Path) -> Study:
    """Read and check a study file; StudyError (file / task / field / fix) for anything wrong."""
    import tomllib

    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise StudyError(f"{path}: no such study file; give a .toml file's path (e.g. studies/paper.toml)") from None
    except OSError as exc:
        raise StudyError(f"{path}: cannot read the study file ({exc.strerror or exc})") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise StudyError(f"{path}: not UTF-8 text; save the study file as UTF-8") from None
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"{path}: not valid TOML ({exc}); fix the syntax at that line") from None
    return parse_study(data, path, hashlib.sha256(raw).hexdigest())


__all__ = ["DESIGNS", "VIEWS", "Study", "StudyError", "StudyTask", "check_llm", "load_study", "parse_study"]
