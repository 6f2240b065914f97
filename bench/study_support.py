"""A real study on loopback for the study benchmark and tests: a stimulus set, a server, a PostgreSQL cluster.

- :func:`build_set` makes a real stimulus set in the layout the set builder (#12) writes, from real
  exported items: a short scripted recording in the small house, exported by ``core.stimuli.export``
  (videos, subtitles, transcripts), laid out as DIR/<task>/..., with counterbalanced lists.csv,
  study.toml and manifest.json.
- :class:`Server` runs ``mentalist study serve`` in a subprocess on a free port (SIGKILL and restart).
- :func:`postgres_server` starts a real PostgreSQL cluster from Debian's binaries on a temp dir and
  a free port. PostgreSQL refuses to run as root (CI runs as root): it then runs as the
  ``postgres`` system user Debian's package creates. Without the binaries it fails and says how
  to install them: nothing is mocked, nothing skips.
"""

from __future__ import annotations

import csv
import glob
import hashlib
import json
import os
import pwd
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx

from core.session.scenario import parse_scenario
from core.session.script import run_script
from core.stimuli.export import export

ROOT = Path(__file__).resolve().parents[1]


CONDITIONS = ("bare", "intentional", "mechanistic")
VIEWS = ("plan_view", "front_view")
STEPS = [
    {"say": "Go to the kitchen table"},
    {"wait": 1.5},
    {"say": "Go to the sofa"},
    {"wait": 1.5},
    {"say": "Stop"},
    {"wait": 0.5},
]
STUDY_TOML = """\
name = "test study"

[study]
completion_url = "https://app.prolific.com/submissions/complete?cc={code}"

[[task]]
name = "table"
ist_mentalistic = "The robot wanted to reach the kitchen table."
ist_mechanistic = "The robot was programmed to drive to the table's coordinates."
"""


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def build_set(out: Path, work: Path) -> Path:
    """Record, export and lay out a set of 2 tasks x 2 views in 3 counterbalanced lists."""
    scenario = parse_scenario({"world": "small_house", "seed": 0, "frame": "intentional", "steps": STEPS}, "study set")
    source = work / "session.mcap"
    result = run_script(scenario, fast=True, out=source)
    if result.recording_error:
        raise RuntimeError(f"recording failed: {result.recording_error}")
    exported = work / "exported"
    result = export(source, exported, ["intentional", "mechanistic"], fps=5, size=(160, 120))
    out.mkdir(parents=True, exist_ok=True)
    tasks = []
    for t in result["tasks"]:
        name = t["target"]
        src, dst = exported / t["folder"], out / name
        dst.mkdir()
        for view in VIEWS:
            shutil.copyfile(src / f"{view}.mp4", dst / f"{view}.mp4")
        (dst / "bare").mkdir()
        for frame in ("intentional", "mechanistic"):
            (dst / frame).mkdir()
            for sub in ("subtitles.vtt", "subtitles.srt"):
                shutil.copyfile(src / frame / sub, dst / frame / sub)
            lines = json.loads((src / frame / "transcript.json").read_text())["lines"]
            (dst / frame / "transcript.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
        tasks.append(name)
    items = [(task, view) for task in tasks for view in VIEWS]
    with (out / "lists.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["list_id", "position", "task", "condition", "view", "item"])
        for k in range(len(CONDITIONS)):
            for j, (task, view) in enumerate(items):
                w.writerow([f"L{k + 1}", j + 1, task, CONDITIONS[(j + k) % 3], view, f"{task}/{view}.mp4"])
    (out / "study.toml").write_text(STUDY_TOML)
    files = {str(p.relative_to(out)): sha256(p) for p in sorted(out.rglob("*")) if p.is_file()}
    manifest = {
        "format": "mentalist-stimulus-set/1",
        "study": {"name": "test study", "sha256": sha256(out / "study.toml")},
        "files": files,
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2))
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``mentalist study serve`` on uvicorn; ``kill()`` is SIGKILL, ``start()`` again reuses the port and database."""

    def __init__(self, set_dir: Path, db_url: str, token: str, port: int | None = None) -> None:
        self.set_dir, self.db_url, self.token = set_dir, db_url, token
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.proc: subprocess.Popen | None = None

    def start(self, timeout: float = 30.0) -> Server:
        cmd = [sys.executable, "-m", "tui.cli", "study", "serve", str(self.set_dir), "--db", self.db_url]
        cmd += ["--port", str(self.port), "--token", self.token]
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        self.proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited: {self.proc.stdout.read().decode()}")
            try:
                if httpx.get(self.url + "/", timeout=1).status_code == 200:
                    return self
            except httpx.TransportError:
                time.sleep(0.1)
        raise RuntimeError("server did not start")

    def kill(self) -> None:
        assert self.proc is not None
        os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait()

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def __enter__(self) -> Server:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _bindir() -> str:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=lambda p: int(p.split("/")[4]))
    if not found:
        raise RuntimeError("PostgreSQL's server is not installed: `apt-get install -y postgresql` (make test does)")
    return os.path.dirname(found[-1])


@contextmanager
def postgres_server() -> Iterator[str]:
    """Yields a URL prefix ``postgresql://mentalist@127.0.0.1:PORT/`` of a fresh cluster; stops it after."""
    bindir, port = _bindir(), free_port()
    data = tempfile.mkdtemp(prefix="mentalist-pg-")
    as_user: list[str] = []
    if os.geteuid() == 0:
        user = pwd.getpwnam("postgres")
        os.chown(data, user.pw_uid, user.pw_gid)
        as_user = ["runuser", "-u", "postgres", "--"]

    def run(*cmd: str) -> None:
        subprocess.run([*as_user, *cmd], check=True, capture_output=True, timeout=120)

    try:
        run(f"{bindir}/initdb", "-D", f"{data}/db", "-U", "mentalist", "-A", "trust", "-E", "UTF8", "--no-sync")
        opts = f"-p {port} -k {data} -c listen_addresses=127.0.0.1 -c max_connections=200"
        run(f"{bindir}/pg_ctl", "-D", f"{data}/db", "-o", opts, "-l", f"{data}/log", "-w", "-t", "60", "start")
        yield f"postgresql://mentalist@127.0.0.1:{port}/"
    finally:
        subprocess.run(
            [*as_user, f"{bindir}/pg_ctl", "-D", f"{data}/db", "-m", "immediate", "-w", "stop"],
            capture_output=True,
            timeout=60,
        )
        shutil.rmtree(data, ignore_errors=True)


def new_database(prefix: str) -> str:
    """A fresh, empty database on the server at ``prefix``; returns its URL."""
    import psycopg

    name = "t_" + uuid.uuid4().hex[:12]
    with psycopg.connect(prefix + "postgres", autocommit=True) as conn:
        conn.execute(f"CREATE DATABASE {name}")
    return prefix + name
