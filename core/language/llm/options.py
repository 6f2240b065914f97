"""Choosing among given options by a greedy walk of their token trie (:meth:`LocalEngine.choose`).

This is constrained decoding with the constraint as a finite set of strings (the
canonical JSON instances of a small schema): tokens all the remaining options share
are appended without sampling and evaluated in one batch, and the model's logits are
read only where options diverge. That is a few evaluations per call, where
llama.cpp's grammar sampler spends ~0.2 s per token on this machine checking the
whole vocabulary. It runs on the model's worker thread.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from core.language.llm.generation import Choice
from core.language.llm.jobs import Job
from core.language.llm.kv_states import PrefixStates


def walk_options(
    llama: Any, kv: PrefixStates, prompt: list[int], options: Sequence[str], job: Job, timeout: float, t0: float
) -> Choice:
    """The option the model finds likeliest after ``prompt``; stops when ``job`` does."""
    seqs = [llama.tokenize(o.encode("utf-8"), add_bos=False, special=False) for o in options]
    alive = list(range(len(seqs)))
    path: list[int] = []
    prob, evals, first = 1.0, 0, None
    while True:
        if job.stopped():
            return Choice(error="canceled" if job.cancel.is_set() else f"timeout after {timeout:.1f} s")
        depth = len(path)
        ended = [i for i in alive if len(seqs[i]) == depth]
        alive = [i for i in alive if len(seqs[i]) > depth]
        if not alive or (len(alive) == 1 and not ended):
            pick = (alive or ended)[0]
            break
        nxt = sorted({seqs[i][depth] for i in alive})
        if not ended and len(nxt) == 1:
            path.append(nxt[0])  # shared by every option left: no choice to make
            continue
        logits = kv.logits_after(prompt + path)
        evals += 1
        if first is None:
            first = time.monotonic() - t0
        allowed = np.array([logits[t] for t in nxt] + ([logits[llama.token_eos()]] if ended else []))
        p = np.exp(allowed - allowed.max())
        p /= p.sum()
        k = int(np.argmax(p))
        prob *= float(p[k])
        if k >= len(nxt):  # ending here beats every longer option
            pick = ended[0]
            break
        path.append(nxt[k])
        alive = [i for i in alive if seqs[i][depth] == nxt[k]]
    return Choice(
        text=options[pick],
        index=pick,
        prob=prob,
        evals=evals,
        prompt_tokens=len(prompt),
        first_eval_s=first or 0.0,
        total_s=time.monotonic() - t0,
    )
