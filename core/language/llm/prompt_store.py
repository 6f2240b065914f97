"""Evaluated prompt prefixes kept on disk between runs, so that a session's first lines are the model's.

The folder is :func:`core.paths.prompt_cache_dir`. A state is ~15 MB per prompt (one
per frame, one per world's command prompt) and is keyed by the model file's sha256,
the llama.cpp version, the context size and the prompt's tokens, so an edited prompt
or another model never finds a stale one. The least recently used states go when the
folder outgrows :func:`prompt_cache_limit`. Delete the folder at any time.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import BinaryIO

from core.settings import CACHE_MAX_MB as CACHE_MAX_MB  # the default size, kept importable here
from core.settings import settings

STALE_TMP_S = 3600.0  # a half-written state this old was left by a process that died


def prompt_cache_limit() -> int:
    """The prompt cache's size limit in bytes: ``$MENTALIST_CACHE_MAX_MB``, else CACHE_MAX_MB
    (as does a value that is not a number of megabytes, 0 or more)."""
    return int(settings().cache_max_mb * 2**20)  # a bad value is the default already (core.settings)


def prune_prompt_cache(folder: Path, limit: int, keep: Path | None = None) -> list[Path]:
    """Remove the least recently used states of ``folder`` until the rest fit in ``limit`` bytes
    (a state loaded or saved is marked used), and half-written ones left by a dead process.
    ``keep`` (the state just saved) stays whatever its size. Returns what was removed."""
    removed = []
    now = time.time()
    states = []
    with contextlib.suppress(OSError):
        for path in folder.iterdir():
            with contextlib.suppress(OSError):
                st = path.stat()
                if path.suffix == ".kv":
                    states.append((st.st_mtime, st.st_size, path))
                elif path.suffix.startswith(".tmp") and now - st.st_mtime > STALE_TMP_S:
                    path.unlink()
                    removed.append(path)
    total = sum(size for _, size, _ in states)
    for _, size, path in sorted(states, key=lambda s: (s[0], s[2].name)):  # oldest first
        if total <= limit:
            break
        if path == keep:
            continue
        with contextlib.suppress(OSError):
            path.unlink()
            removed.append(path)
            total -= size
    return removed


class PromptStore:
    """The prompt states of one model in one folder: a file per prompt, written whole or not at all.

    ``identity()`` names what a state depends on besides the prompt's tokens (the model file's
    sha256, the llama.cpp version, the context size); it is asked at each use, so that it
    costs nothing until a state is saved or looked for.
    """

    MAGIC = b"MENTALIST-KV1\n"

    def __init__(self, folder: Path, identity: Callable[[], str]) -> None:
        self.folder = folder
        self.identity = identity

    def path(self, tokens: Sequence[int]) -> Path:
        """The file of the state that holds exactly ``tokens``."""
        h = hashlib.sha256()
        h.update(self.identity().encode())
        h.update(json.dumps(list(map(int, tokens))).encode())
        return self.folder / f"{h.hexdigest()[:40]}.kv"

    def save(self, tokens: Sequence[int], state: Callable[[], bytes | bytearray | BinaryIO]) -> bool:
        """Keep ``state()`` (which holds exactly ``tokens``: its bytes, or a file of them from its position
        on, which is closed here) unless it is kept already; True when written.
        A failure only costs time: the next run evaluates the prompt again."""
        path = self.path(tokens)
        if path.exists():
            return False
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            ids = json.dumps(list(map(int, tokens))).encode()
            tmp = path.with_suffix(f".tmp{os.getpid()}")
            with open(tmp, "wb") as f:
                f.write(self.MAGIC + len(ids).to_bytes(4, "little") + ids)
                data = state()
                if isinstance(data, bytes | bytearray):
                    f.write(data)  # apart from the header: no second copy of a state of ~15 MB
                else:
                    with data:
                        shutil.copyfileobj(data, f, 1 << 20)  # through the page cache, 1 MB at a time
            os.replace(tmp, path)
        except OSError:
            with contextlib.suppress(OSError, UnboundLocalError):
                tmp.unlink()
            return False
        prune_prompt_cache(path.parent, prompt_cache_limit(), keep=path)
        return True

    def load(self, tokens: Sequence[int], restore: Callable[[BinaryIO, list[int]], bool]) -> bool:
        """Give the kept state of ``tokens`` to ``restore(file, ids)`` (the open file, at the state's start:
        read as it is needed, not whole into memory); a damaged file is removed.
        True when a state was restored."""
        path = self.path(tokens)
        if not path.is_file():
            return False
        try:
            with open(path, "rb") as f:
                if f.read(len(self.MAGIC)) != self.MAGIC:
                    raise ValueError("not a prompt state")
                n = int.from_bytes(f.read(4), "little")
                ids = json.loads(f.read(n))
                if ids != list(map(int, tokens)):
                    raise ValueError("another prompt")
                if not restore(f, ids):
                    raise ValueError("a state this context cannot take")
        except (OSError, ValueError):
            with contextlib.suppress(OSError):
                path.unlink()
            return False
        with contextlib.suppress(OSError):
            os.utime(path)  # used: the last to go when the cache outgrows its limit
        return True
