"""Study server benchmark: concurrent bots on loopback, SQLite and PostgreSQL.

A real ``mentalist study serve`` (uvicorn, one process) on a real stimulus set; 50 bots at once
walk the whole path. Two runs per database:

- *paced*: each bot waits about THINK s before each step (a fast participant; real ones take
  tens of seconds per video), so 50 bots offer a load the server can serve. Figure: the p95
  latency of a response submission, from sending the answers to the acknowledgement (which
  comes after the commit), target < 100 ms.
- *flat out*: no waiting, 50 requests always in flight. Figures: throughput (submissions/s and
  requests/s over the whole path); latency there is queueing (50 / throughput), shown untargeted.

The bots run in this process, so on a small machine they share its cores with the server.
"""

from __future__ import annotations

import asyncio
import os
import secrets
import statistics
import tempfile
import time
from pathlib import Path

import httpx

from bench.run import Figure, figure
from bench.study_support import Server, build_set, new_database, postgres_server
from core.study.simulate import BotConfig, simulate

CONCURRENCY = 50
THINK = 1.0  # s, mean wait of a paced bot before each step


def _set_dir() -> Path:
    root = Path(tempfile.gettempdir()) / "mentalist-bench" / "study-set-1"
    if not (root / "manifest.json").is_file():
        work = Path(tempfile.mkdtemp(prefix="mentalist-bench-set-"))
        tmp = root.with_suffix(".partial")
        if tmp.exists():
            import shutil

            shutil.rmtree(tmp)
        build_set(tmp, work)
        tmp.rename(root)
    return root


def _run(server: Server, participants: int, think: float) -> tuple[list[float], int, int, float]:
    """Latencies (ms) of every submission, bots completed, requests sent and the run's wall time."""
    requests = 0

    async def count(request: httpx.Request) -> None:
        nonlocal requests
        requests += 1

    async def go() -> tuple[list, float]:
        limits = httpx.Limits(max_connections=CONCURRENCY * 2, max_keepalive_connections=CONCURRENCY * 2)
        hooks = {"request": [count]}
        async with httpx.AsyncClient(base_url=server.url, timeout=60, limits=limits, event_hooks=hooks) as client:
            t0 = time.perf_counter()
            config = BotConfig(seed=int(think * 10), researcher_token=server.token, think=think)
            results = await simulate(client, participants, config, CONCURRENCY)
            return results, time.perf_counter() - t0

    results, wall = asyncio.run(go())
    latencies = sorted(x for r in results for x in r.submit_latencies_ms)
    return latencies, sum(1 for r in results if r.completion_code), requests, wall


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux /proc): the server's own cost, whatever the load."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _p95(values: list[float]) -> float:
    return values[int(0.95 * (len(values) - 1))]


def _figures(set_dir: Path, db_url: str, label: str, participants: int) -> list[Figure]:
    g = "study"
    with Server(set_dir, db_url, secrets.token_urlsafe(12)) as server:
        paced, done_paced, _, _ = _run(server, CONCURRENCY, THINK)
        cpu0 = _cpu_seconds(server.proc.pid)
        flat, done_flat, requests, wall = _run(server, participants, 0.0)
        cpu = _cpu_seconds(server.proc.pid) - cpu0
    return [
        figure(g, f"{label}: bots completed", done_paced + done_flat, "bots", f">= {CONCURRENCY + participants}"),
        figure(g, f"{label}: paced, submission latency median", statistics.median(paced), "ms"),
        figure(g, f"{label}: paced, submission latency p95", _p95(paced), "ms", "< 100"),
        figure(g, f"{label}: flat out, submissions/s", len(flat) / wall, "1/s"),
        figure(g, f"{label}: flat out, requests/s (whole path)", requests / wall, "1/s"),
        figure(g, f"{label}: flat out, submission latency p95", _p95(flat), "ms"),
        figure(g, f"{label}: server CPU per request", cpu / requests * 1e3, "ms"),
        figure(g, f"{label}: machine load average during the run", os.getloadavg()[0], "procs"),
    ]


def bench_study(quick: bool = False) -> list[Figure]:
    """50 concurrent bots against a real server, on SQLite (WAL) and on a real PostgreSQL."""
    participants = 50 if quick else 100
    set_dir = _set_dir()
    figures: list[Figure] = []
    with tempfile.TemporaryDirectory(prefix="mentalist-bench-db-") as tmp:
        figures += _figures(set_dir, f"sqlite:///{tmp}/study.db", "sqlite", participants)
    with postgres_server() as prefix:
        figures += _figures(set_dir, new_database(prefix), "postgresql", participants)
    return figures
