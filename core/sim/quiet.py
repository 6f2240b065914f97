"""Silence C libraries that write to the terminal (PyBullet, llama.cpp)."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

# A full-screen app turns this off once it draws: redirecting fd 1 then would
# swallow the app's own output (PyBullet prints only when it is imported).
enabled = True


@contextlib.contextmanager
def quiet_fds() -> Iterator[None]:
    """Silence C-level writes to fds 1 and 2 (PyBullet prints from C)."""
    if not enabled:
        yield
        return
    saved = []
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
    except OSError:
        yield
        return
    try:
        for fd in (1, 2):
            try:
                saved.append((fd, os.dup(fd)))
                os.dup2(devnull, fd)
            except OSError:
                pass
        yield
    finally:
        for fd, copy in saved:
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)
