"""Narration with the embedded model: guard acceptance per frame, first tokens, and variety per session.

:func:`narration_figures` narrates :func:`evaluation.language.narration_cases` in every frame
(both worlds) and gives the guard's acceptance per frame, the first-token times and the
decode speed; what the guard refused is kept per frame (``python -m bench.narration
--rejections`` prints it). :func:`session_variety` plays the paper's scripted sessions
in each frame with the embedded backend and gives the share of distinct word 2-grams
and 3-grams among all of them over a session's robot lines
(:func:`evaluation.narration.distinct_ngrams`): the fewer stock phrases a session repeats, the higher.
"""

from __future__ import annotations

import argparse
import collections
import os
import random
import re
import statistics
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any
from unittest import mock

from bench.figures import Figure, figure
from core.language.types import Frame
from core.world import load_world
from evaluation.language import NARRATION_SITUATIONS, narration_cases
from evaluation.narration import distinct_ngrams

GROUP = "language"
# The paper's dialogues as scripted sessions (scenarios/): one per world.
VARIETY_SCENARIOS = ("paper_bookstore", "paper_small_house")


@dataclass
class NarrationRun:
    """What :func:`run_narrations` measured."""

    accepted: dict[str, tuple[int, int]] = field(default_factory=dict)  # frame -> (accepted, total)
    questions: list[float] = field(default_factory=list)  # first tokens, unforeseen lines
    anticipated: list[float] = field(default_factory=list)  # first tokens, arrival lines evaluated ahead
    rates: list[float] = field(default_factory=list)  # decode tok/s per generation
    # frame -> (world, situation, final source, [(refused text, why)])
    rejections: dict[str, list[tuple[str, str, str, list[tuple[str, str]]]]] = field(default_factory=dict)
    first_by_case: list[tuple[str, str, float]] = field(default_factory=list)  # (frame, situation, first token)


def run_narrations(
    backend: Any, quick: bool = False, verbose: bool = False, frames: Sequence[Frame] = tuple(Frame), pairs: int = 2
) -> NarrationRun:
    """Narrate every case of :func:`evaluation.language.narration_cases` in every frame (the bench's acceptance set)."""
    (engine,) = backend.engines
    narrator = backend.narrator
    run = NarrationRun()
    worlds = [load_world("bookstore")] if quick else [load_world("bookstore"), load_world("small_house")]
    situations = NARRATION_SITUATIONS[:6] if quick else NARRATION_SITUATIONS
    for frame in frames:
        accepted = total = 0
        cold = True  # the frame's first line evaluates the frame prompt: not a first-token case
        refused = run.rejections.setdefault(frame.value, [])
        # The frame's prompt evaluated first, with no deadline: a cold prompt on a loaded
        # machine may take longer than a line's timeout, and acceptance is about the words.
        narrator.warm(frame, narration_cases(worlds[0], situations[:1], pairs=1)[0][1])
        engine.wait_idle(600.0)
        for world in worlds:
            for sit, snap, decision in narration_cases(world, situations, pairs=1 if quick else pairs):
                if sit == "arrived":
                    # As a session does while the robot drives there (Session._narration_loop).
                    narrator.anticipate(sit, frame, snap)
                    engine.wait_idle()
                utt = narrator.narrate(sit, frame, snap, decision, random.Random(total))
                total += 1
                accepted += utt.source == "llm"
                if utt.rejected:
                    refused.append((world.name, sit, utt.source, list(utt.rejected)))
                if verbose:
                    why = "; ".join(r for _, r in utt.rejected)
                    print(
                        f"{frame.value[:4]} {world.name[:5]} {sit:<20} {utt.source:<8} {utt.text!r} {why}", flush=True
                    )
                # The first attempt only: a retry finds its prompt evaluated already.
                gen = narrator.last[0] if narrator.last else None
                if gen is not None and gen.first_token_s is not None and gen.tokens > 1 and not cold:
                    (run.anticipated if sit == "arrived" else run.questions).append(gen.first_token_s)
                    run.first_by_case.append((frame.value, sit, gen.first_token_s))
                cold = False
                for gen in narrator.last:
                    if gen.first_token_s is not None and gen.tokens > 1 and gen.total_s > gen.first_token_s:
                        run.rates.append((gen.tokens - 1) / (gen.total_s - gen.first_token_s))
        run.accepted[frame.value] = (accepted, total)
    return run


def _quantile(values: Sequence[float], q: float) -> float:
    """The ``q`` quantile of ``values`` (nearest rank)."""
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, round(q * len(ordered)) - 1))]


def narration_figures(run: NarrationRun) -> list[Figure]:
    """The bench rows of a :class:`NarrationRun`."""
    figs = [
        figure(GROUP, f"guard acceptance, {f}", a / max(1, t), "ratio", ">= 0.95") for f, (a, t) in run.accepted.items()
    ]
    first = run.questions + run.anticipated
    if first:
        figs += [
            figure(GROUP, "narration first token (median)", statistics.median(first), "s", "< 0.5"),
            figure(GROUP, "narration first token (p90)", _quantile(first, 0.9), "s", "< 0.6"),
        ]
    for label, values in (("questions", run.questions), ("arrival anticipated", run.anticipated)):
        if values:
            figs.append(figure(GROUP, f"first token, {label} (median)", statistics.median(values), "s"))
    if run.rates:
        figs.append(figure(GROUP, "narration decode speed (median)", statistics.median(run.rates), "tok/s"))
    return figs


def session_lines(scenario: str, frame: str, llm: str = "embedded") -> list[dict[str, Any]]:
    """The robot lines of a shipped scenario played in ``frame`` (fast: the sim waits for the model)."""
    from core.session.scenario import load_scenario
    from core.session.script import run_script

    result = run_script(load_scenario(scenario), frame=frame, llm=llm, fast=True)
    return [x for x in result.transcript if x["role"] == "robot"]


def session_variety(quick: bool = False, llm: str = "embedded") -> list[Figure]:
    """Distinct 2-grams and 3-grams per session (mean over :data:`VARIETY_SCENARIOS`), per frame."""
    scenarios = VARIETY_SCENARIOS[:1] if quick else VARIETY_SCENARIOS
    figs = []
    for frame in Frame:
        sessions = []
        for s in scenarios:
            robot = session_lines(s, frame.value, llm)
            sessions.append([x["text"] for x in robot])
            model = sum(x.get("source") == "llm" for x in robot)
            print(
                f"# {s} {frame.value}: {model}/{len(robot)} model lines, distinct 2-grams "
                f"{distinct_ngrams(sessions[-1], 2):.3f}, 3-grams {distinct_ngrams(sessions[-1], 3):.3f}",
                flush=True,
            )
            for x in robot:
                print(f"#   [{x.get('source')}] {x['text']}", flush=True)
        lines = sum(len(s) for s in sessions)
        for n in (2, 3):
            ratio = statistics.mean(distinct_ngrams(s, n) for s in sessions)
            name = f"distinct {n}-grams per session, {frame.value} ({lines} lines)"
            figs.append(figure(GROUP, name, ratio, "ratio"))
    return figs


def _print_rejections(run: NarrationRun) -> None:
    for frame, refused in run.rejections.items():
        a, t = run.accepted[frame]
        reasons = collections.Counter(
            re.sub(r"\(.*?\)|'.*?'|\d+(\.\d+)?", "…", why) for *_, r in refused for _, why in r
        )
        print(f"\n== {frame}: {a}/{t} accepted; refusals by reason:")
        for why, count in reasons.most_common():
            print(f"  {count:3d}  {why}")
        for world, sit, source, rejected in refused:
            for text, why in rejected:
                print(f"  [{source}] {world} {sit}: {why}\n        {text!r}")


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m bench.narration [--quick] [--rejections] [--variety]``: the narration figures."""
    from core.language.backends import make_backend

    p = argparse.ArgumentParser(prog="python -m bench.narration", description=main.__doc__)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--rejections", action="store_true", help="print every line the guard refused, and why")
    p.add_argument("--variety", action="store_true", help="also play the scripted sessions (distinct n-grams)")
    p.add_argument("--frames", default=",".join(Frame), help="the frames to narrate in (comma-separated)")
    p.add_argument("--pairs", type=int, default=2, help="snapshot pairs per world (2: the bench's 40 lines a frame)")
    p.add_argument("--no-acceptance", action="store_true", help="skip the acceptance set")
    p.add_argument("--one-session", action="store_true", help="variety: the bookstore's session only (as --quick)")
    p.add_argument("--language", default="en", help="the narrator's language (its prompts, leads and guard): en, it")
    args = p.parse_args(argv)
    with (
        tempfile.TemporaryDirectory(prefix="mentalist-bench-cache-") as cache,
        mock.patch.dict(os.environ, {"MENTALIST_CACHE_DIR": cache}),
    ):
        backend = make_backend("embedded", decision_timeout=60.0, narration_timeout=60.0)
        if args.language != "en":
            backend.narrator = backend.narrator.in_language(args.language)
        backend.narrator.wait_cold = True
        try:
            frames = [Frame(f) for f in args.frames.split(",")] if not args.no_acceptance else []
            run = run_narrations(backend, args.quick, args.rejections, frames, args.pairs)
        finally:
            backend.close()
    figs = narration_figures(run)
    if args.variety:
        figs += session_variety(args.quick or args.one_session)
    if args.rejections:
        _print_rejections(run)
        print()
        for frame, sit, s in sorted(run.first_by_case, key=lambda c: -c[2])[:15]:
            print(f"  first token {s:.3f} s  {frame} {sit}")
    for f in figs:
        print(f.row())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
