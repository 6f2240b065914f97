"""A real PostgreSQL server for the tests, started from Debian's binaries on a temp dir and a free port.

PostgreSQL refuses to run as root (CI runs the tests as root): then the server runs as the
``postgres`` system user that Debian's package creates. Nothing is mocked and nothing skips:
without the binaries the fixture fails and says how to install them.
"""

from __future__ import annotations

import glob
import os
import pwd
import shutil
import subprocess
import tempfile
import uuid
from collections.abc import Iterator
from contextlib import contextmanager

import psycopg

from .server import free_port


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
    name = "t_" + uuid.uuid4().hex[:12]
    with psycopg.connect(prefix + "postgres", autocommit=True) as conn:
        conn.execute(f"CREATE DATABASE {name}")
    return prefix + name
