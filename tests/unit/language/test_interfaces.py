"""The language parts provide their declared interfaces (``core/language/interfaces.py``), without probing."""

from __future__ import annotations

import ast
import random
from pathlib import Path

from core.language.backends import at_rest, make_backend
from core.language.interfaces import Engine, EngineCapabilities, Interpreter, LanguageBackend, Narrator
from core.language.llm.command import LLMInterpreter
from core.language.llm.engine import LocalEngine
from core.language.llm.narrator import LLMNarrator
from core.language.llm.server import ServerEngine
from core.language.types import Frame
from tests.conftest import world

LANGUAGE = Path(__file__).resolve().parents[3] / "core" / "language"
# Nothing listens on the discard port: a layer that called this server would get a failure back.
NOWHERE = "http://127.0.0.1:9/v1"


def _members(protocol: type) -> set[str]:
    """The methods and data members a protocol declares."""
    return {n for n in vars(protocol) if not n.startswith("_")} | set(protocol.__annotations__)


def test_the_rules_backend_provides_every_member_the_session_calls() -> None:
    w = world("bookstore")
    backend = make_backend("rules")
    assert isinstance(backend, LanguageBackend)
    assert isinstance(backend.interpreter, Interpreter) and isinstance(backend.narrator, Narrator)
    assert (backend.blocking, backend.notes, backend.describe()) == (False, [], "rules")
    snap = at_rest(w)
    backend.warm(w, Frame.INTENTIONAL, snap)
    backend.anticipate("arrived", Frame.INTENTIONAL, snap)
    assert backend.narrator.anticipate("arrived", Frame.INTENTIONAL, snap) is False  # nothing to queue
    backend.cancel_narration()
    backend.cancel()
    assert backend.pop_notices() == []
    # The layers work the same after the no-ops; wait_cold is a settable flag on both (scripted runs set it).
    backend.interpreter.wait_cold = backend.narrator.wait_cold = True
    assert backend.interpreter.interpret("Go to the cash desk.", w, snap, random.Random(0)).target == "cash"
    assert backend.narrator.narrate("answer_position", Frame.MECHANISTIC, snap, None, random.Random(0)).text
    backend.close()
    backend.close()  # idempotent


def test_a_server_engine_says_what_it_cannot_do_and_keeps_the_methods() -> None:
    engine = ServerEngine(NOWHERE, "any")  # no connection is made until a call
    assert isinstance(engine, Engine)
    assert engine.capabilities == EngineCapabilities(prefill=False, prefetch=False, choose=False, grammar=False)
    messages = [{"role": "system", "content": "s"}, {"role": "user", "content": "u"}]
    assert engine.is_cached(messages)  # nothing to wait for: a server evaluates when called
    assert engine.prefetch(messages) is None and engine.compile_gbnf('root ::= "a"') is None
    assert engine.wait_idle(0.0)
    assert not engine.choose(messages, ["a", "b"]).ok
    # The layers read the capabilities: no choice among options, no grammar, no lead, nothing anticipated.
    interpreter = LLMInterpreter(engine, constrain="choice")
    assert interpreter.constrain == "grammar"
    assert interpreter._prepared(world("small_house"))[1] is None
    narrator = LLMNarrator(engine)
    assert narrator.lead("arrived", Frame.INTENTIONAL) == ""
    snap = at_rest(world("bookstore"))
    assert narrator.anticipate("arrived", Frame.INTENTIONAL, snap) is False


def test_the_local_engine_has_every_engine_member() -> None:
    missing = sorted(_members(Engine) - set(dir(LocalEngine)))
    assert not missing, missing
    assert LocalEngine.capabilities == EngineCapabilities(
        prefill=True, prefetch=True, choose=True, grammar=True, avoid=True
    )


def test_the_model_layers_have_every_layer_member() -> None:
    for cls, protocol in ((LLMInterpreter, Interpreter), (LLMNarrator, Narrator)):
        methods = {n for n in vars(protocol) if not n.startswith("_")}
        assert not methods - set(dir(cls)), (cls.__name__, methods - set(dir(cls)))
    engine = ServerEngine(NOWHERE, "any")
    assert isinstance(LLMInterpreter(engine), Interpreter) and isinstance(LLMNarrator(engine), Narrator)


def test_no_language_module_probes_for_members() -> None:
    probes = []
    for path in sorted(LANGUAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Name)
                and node.func.id in ("getattr", "hasattr")
            ):
                probes.append(f"{path.relative_to(LANGUAGE)}:{node.lineno} {node.func.id}")
    assert not probes, probes


def test_no_language_module_is_over_400_lines() -> None:
    sizes = {
        p.relative_to(LANGUAGE).as_posix(): len(p.read_text(encoding="utf-8").splitlines())
        for p in LANGUAGE.rglob("*.py")
    }
    assert {name: n for name, n in sizes.items() if n > 400} == {}
    assert len(sizes) >= 20  # the split is there: engine, jobs, prompt store, server, prompts, guard...
