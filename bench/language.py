"""Benchmarks of the language layers with the embedded model (SmolLM2-135M, llama.cpp, CPU).

:func:`bench_language` measures, in one process: grounding accuracy of the
command layer (rules only, model only, combined) on the shared eval commands
and on :data:`evaluation.language.HELD_OUT`; cold and warm decision latency; narration time to
first token and decode speed; the guard's acceptance rate per frame; peak RSS;
and the pipeline's overhead against a raw llama.cpp call on the same prompt.
"""

from __future__ import annotations

import contextlib
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any
from unittest import mock

from bench.figures import Figure, figure
from bench.narration import narration_figures, run_narrations, session_variety
from core.language.types import Frame
from core.world import World, load_world
from evaluation.language import HELD_OUT, grounding, load_commands, sample_snapshots


def _rss_mb() -> float:
    with contextlib.suppress(OSError, ValueError, IndexError), open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    return 0.0


def _shared_private_mb() -> tuple[float, float]:
    """(file-backed pages of the resident set: the model's memory map, libraries; the rest, private),
    from /proc/self/smaps_rollup; (0, 0) where there is none."""
    kb: dict[str, int] = {}
    with contextlib.suppress(OSError, ValueError), open("/proc/self/smaps_rollup") as f:
        for line in f:
            name, _, rest = line.partition(":")
            if rest.strip().endswith("kB"):
                kb[name] = int(rest.split()[0])
    rss, anon = kb.get("Rss", 0), kb.get("Anonymous", 0)
    return (rss - anon) / 1024, anon / 1024


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB on Linux


def bench_language(quick: bool = False) -> list[Figure]:
    """The language layers with the embedded model; an empty list when it is not installed."""
    from core.language.backends import BackendError, make_backend

    g = "language"
    rss0 = _rss_mb()
    # A prompt cache of its own, empty at start: "cold" figures are evaluations, every run.
    with (
        tempfile.TemporaryDirectory(prefix="mentalist-bench-cache-") as cache,
        mock.patch.dict(os.environ, {"MENTALIST_CACHE_DIR": cache}),
    ):
        t0 = time.perf_counter()
        try:
            backend = make_backend("embedded", decision_timeout=60.0, narration_timeout=60.0)
        except BackendError as exc:
            print(f"language benchmark skipped: {exc}")
            return []
        load_s = time.perf_counter() - t0
        figs = [figure(g, "backend load (model, sha256)", load_s, "s")]
        try:
            figs += _bench(backend, quick, rss0)
        finally:
            backend.close()
        if not quick:
            figs += _session_first_tokens()
        figs += session_variety(quick)
    return figs


def _bench(backend: Any, quick: bool, rss0: float) -> list[Figure]:
    from core.language.llm.command import LLMInterpreter

    g = "language"
    figs: list[Figure] = []
    (engine,) = backend.engines  # one model serves both layers
    # The measurements wait for cold prompts (a session answers by the rules meanwhile).
    combined = backend.interpreter
    combined.wait_cold = backend.narrator.wait_cold = True
    llm_only = LLMInterpreter(engine, mode="llm", timeout=60.0, wait_cold=True)
    rules_only = LLMInterpreter(engine, mode="rules")
    bookstore = load_world("bookstore")

    # -- decisions: cold (the world prompt evaluated from scratch), then warm
    texts = [c[1] for c in HELD_OUT if c[0] == "bookstore"]
    t = time.perf_counter()
    llm_only.interpret(texts[0], bookstore)
    cold = time.perf_counter() - t
    warm = []
    for text in texts[1 : 6 if quick else 12]:
        t = time.perf_counter()
        llm_only.interpret(text, bookstore)
        warm.append(time.perf_counter() - t)
    figs += [
        figure(g, "decision latency, cold (world prompt)", cold, "s"),
        figure(g, "decision latency, warm (median)", statistics.median(warm), "s", "< 1.0"),
    ]

    # -- grounding accuracy
    for label, cases in (("eval commands.toml", load_commands()), ("held-out (world knowledge)", HELD_OUT)):
        if not cases:
            continue
        for name, interp in (("rules", rules_only), ("llm", llm_only), ("combined", combined)):
            right, total, _ = grounding(interp, cases)
            figs.append(figure(g, f"grounding {name}, {label}", right / total, "ratio"))

    # -- narration: acceptance per frame, first token, decode speed (bench/narration.py)
    figs += narration_figures(run_narrations(backend, quick))
    figs.append(figure(g, "peak RSS (process)", _peak_rss_mb(), "MB", "< 450"))
    figs.append(figure(g, "RSS added by the backend", _rss_mb() - rss0, "MB"))
    shared, private = _shared_private_mb()
    figs.append(figure(g, "RSS now: file-backed (model map, libraries)", shared, "MB"))
    figs.append(figure(g, "RSS now: anonymous (the process's own)", private, "MB"))

    # -- overhead: the engine path (worker thread, streaming, cancel checks, guard) against a raw
    # llama.cpp completion of the same prompt, both warm, same greedy tokens.
    figs.append(_overhead(engine, backend.narrator, bookstore, reps=3 if quick else 5))
    if not quick:
        figs += _model_files(engine, backend.narrator, bookstore)
    return figs


def _model_files(engine: Any, narrator: Any, world: World, reps: int = 5) -> list[Figure]:
    """Prompt evaluation and decoding from the shipped Q4_1 file and from its Q8_0 copy
    (core.language.llm.requantize), the two loaded side by side and timed in turns on the
    user turn of one narration after its evaluated prefix."""

    from core.language.llm.model_file import embedded_model_path

    shipped = embedded_model_path()
    if shipped is None or Path(engine.path) == shipped:
        return []  # no copy in use: nothing to compare
    moving, _ = sample_snapshots(world)[0]
    head = engine._format(narrator.messages("answer_state", Frame.INTENTIONAL, moving)[:-1])
    whole = engine._format(narrator.messages("answer_state", Frame.INTENTIONAL, moving))
    rates: dict[str, tuple[list[float], list[float]]] = {"shipped Q4_1": ([], []), "Q8_0 copy": ([], [])}
    models = {}
    try:
        for name, path in (("shipped Q4_1", shipped), ("Q8_0 copy", engine.path)):
            models[name] = _raw_llama(engine, path)
        for _ in range(reps):
            for name, llm in models.items():
                prefix = llm.tokenize(head.encode("utf-8"), add_bos=False, special=True)
                tokens = llm.tokenize(whole.encode("utf-8"), add_bos=False, special=True)
                n = next((i for i, (a, b) in enumerate(zip(prefix, tokens, strict=False)) if a != b), len(prefix))
                llm.reset()
                llm.eval(tokens[:n])
                t0 = time.perf_counter()
                llm.eval(tokens[n:])
                t1 = time.perf_counter()
                for _ in range(16):
                    llm.eval([llm.sample(temp=0.0)])
                t2 = time.perf_counter()
                rates[name][0].append((len(tokens) - n) / (t1 - t0))
                rates[name][1].append(16 / (t2 - t1))
    finally:
        for llm in models.values():
            llm.close()
    figs = []
    for name, (prompt, decode) in rates.items():
        figs.append(figure("language", f"prompt evaluation, {name} (median)", statistics.median(prompt), "tok/s"))
        figs.append(figure("language", f"decoding, {name} (median)", statistics.median(decode), "tok/s"))
    ratio = statistics.median(rates["Q8_0 copy"][0]) / statistics.median(rates["shipped Q4_1"][0])
    figs.append(figure("language", "prompt evaluation, Q8_0 copy / shipped Q4_1", ratio, "x"))
    return figs


def _session_first_tokens(scenario: str = "paper_bookstore") -> list[Figure]:
    """First tokens as a user meets them: a shipped scenario in real time, the simulator beside the model.

    Its own backend with a session's settings. A session's prompts are evaluated once and
    kept (core.paths.prompt_cache_dir): the first run of a scenario evaluates them, later
    runs load them. Both are timed here, then the session runs as a later run does.
    """
    from core.language.backends import make_backend
    from core.session.scenario import load_scenario
    from core.session.script import run_script

    sc = load_scenario(scenario)
    world = load_world(sc.world)
    snap = sample_snapshots(world)[0][0]
    g = "language"
    starts = []
    for _ in range(2):  # evaluated (and kept), then loaded
        backend = make_backend("embedded")
        try:
            t = time.perf_counter()
            backend.warm(world, sc.frame or "intentional", snap)
            backend.engines[0].wait_idle(120.0)
            starts.append(time.perf_counter() - t)
        finally:
            backend.close()
    figs = [figure(g, "session prompts at start: evaluated, a first run", starts[0], "s")]
    figs.append(figure(g, "session prompts at start: loaded, a later run", starts[1], "s"))
    result = run_script(sc, llm="embedded", fast=False)
    lines = [x for x in result.transcript if x["role"] == "robot" and "first_token_s" in x.get("latency", {})]
    if not lines:
        return figs
    first = [x["latency"]["first_token_s"] for x in lines]
    waited = [x["latency"]["first_token_s"] + x["latency"].get("queued_s", 0.0) for x in lines]
    robot = sum(x["role"] == "robot" for x in result.transcript)
    return [
        *figs,
        figure(g, f"model lines in a real-time session ({robot} lines)", len(lines) / max(1, robot), "ratio"),
        figure(g, f"first token in a real-time session (median, {len(first)} lines)", statistics.median(first), "s"),
        figure(g, "first token in a real-time session (max)", max(first), "s"),
        figure(g, "first token in a session, queue included (median)", statistics.median(waited), "s"),
    ]


def _raw_llama(engine: Any, path: Path | str) -> Any:
    """A plain llama.cpp model on ``path``, with the engine's context, threads and batch sizes."""
    from llama_cpp import Llama

    return Llama(
        model_path=str(path),
        n_ctx=engine.n_ctx,
        n_threads=engine.n_threads,
        n_threads_batch=engine.n_threads_batch,
        n_batch=128,
        n_ubatch=128,
        verbose=False,
    )


def _overhead(engine: Any, narrator: Any, world: World, reps: int) -> Figure:

    from core.language.llm.guard import guard, tidy

    moving, _ = sample_snapshots(world)[0]
    messages = narrator.messages("answer_state", Frame.INTENTIONAL, moving)
    raw = _raw_llama(engine, engine.path)
    try:
        prompt = raw.tokenize(engine._format(messages).encode("utf-8"), add_bos=False, special=True)
        params = {"max_tokens": 40, "temperature": 0.0, "repeat_penalty": 1.0, "stop": list(narrator.STOP)}

        def raw_call() -> float:
            t = time.perf_counter()
            for _ in raw.create_completion(prompt, stream=True, **params):
                pass
            return time.perf_counter() - t

        def pipeline_call() -> float:
            t = time.perf_counter()
            gen = engine.generate(messages, on_token=lambda _p: None, timeout=60.0, **params)
            guard(tidy(gen.text, gen.finish), Frame.INTENTIONAL, "answer_state", moving)
            return time.perf_counter() - t

        raw_call(), pipeline_call()  # warm both caches
        raws, pipes = [], []
        for _ in range(reps):
            raws.append(raw_call())
            pipes.append(pipeline_call())
    finally:
        raw.close()
    return figure(
        "language", "pipeline / raw llama.cpp time", statistics.median(pipes) / statistics.median(raws), "x", "<= 1.10"
    )


if __name__ == "__main__":
    for f in bench_language(quick=True):
        print(f.row())
