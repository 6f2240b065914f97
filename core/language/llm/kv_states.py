"""The KV cache of an in-process model: one state kept per fixed prompt prefix, and partial evaluation.

llama.cpp reuses the longest common token prefix with what it evaluated last;
alternating prompts (the narrator's three frames, the command prompt) would
re-evaluate the whole prefix at every switch, seconds on two cores.
:class:`PrefixStates` puts the current state aside before a switch (~14 MB for
600 tokens) and restores the new prefix's state if one was kept: the switch
costs a copy. Only the model's worker thread calls it.

With a folder (the engine's prompt cache), a state put aside is written by llama.cpp
into a session file of its own there, unlinked at once (it goes when the process does),
and read back from it, a tensor at a time: it lives in the page cache, not in the process
(4-6 states were 60-90 MB of the process's RSS), and a switch costs about the same.
Without one, states are kept in memory as before.
"""

from __future__ import annotations

import contextlib
import ctypes
import mmap
import shutil
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np


def _fd_path(f: BinaryIO) -> bytes:
    return f"/proc/self/fd/{f.fileno()}".encode()


class PrefixStates:
    """The states of one ``Llama``'s context, by prefix key (see ``generation.prefix_key``).

    ``folder``: where states put aside are written (unlinked files); None keeps them in memory.
    """

    MAX_STATES = 6  # a world or two of commands and three frames of narration

    def __init__(self, llama: Any, folder: Path | None = None) -> None:
        self.llama = llama
        self.folder = folder
        self._states: dict[str, tuple[bytearray | BinaryIO, list[int]]] = {}
        self.key: str | None = None  # the prefix the context holds now
        self.switches = 0

    def holds(self, key: str) -> bool:
        """Whether the prefix ``key`` is in the context or kept aside."""
        return key == self.key or key in self._states

    def switch(self, key: str) -> None:
        """Make the context the one of prefix ``key``: the current state is kept, ``key``'s restored."""
        if key == self.key:
            return
        llama = self.llama
        if self.key is not None and llama.n_tokens > 0:
            self._drop(self.key)
            self._states[self.key] = (self._put_aside(), llama.input_ids[: llama.n_tokens].tolist())
            while len(self._states) > self.MAX_STATES:
                self._drop(next(iter(self._states)))
        self.key = key
        saved = self._states.get(key)
        if saved is not None and self._restore(*saved):
            self.switches += 1

    def close(self) -> None:
        """Let go of the states put aside (their files, if any)."""
        for key in list(self._states):
            self._drop(key)

    def _drop(self, key: str) -> None:
        state = self._states.pop(key, None)
        if state is not None and not isinstance(state[0], bytearray):
            state[0].close()

    def _put_aside(self) -> bytearray | BinaryIO:
        """The context's state, in a file of the folder (or in memory without one, or where that fails).

        The file is llama.cpp's own session file (``llama_state_save_file``), which it writes and reads
        a tensor at a time: a switch never holds a whole state in this process's memory, not even
        mapped, where a state in one buffer (``llama_state_get_data``) is a peak of 15-22 MB at each."""
        if self.folder is not None:
            with contextlib.suppress(OSError):
                return self._session_file()
        return self.get_state()

    def _session_file(self, folder: Path | None = None) -> BinaryIO:
        import llama_cpp

        llama = self.llama
        folder = folder or self.folder
        assert folder is not None
        folder.mkdir(parents=True, exist_ok=True)
        # Unlinked at once: nothing to clean up, whatever ends the process; open while the state is kept,
        # and named for llama.cpp by its descriptor (Linux's /proc/self/fd reopens an unlinked file).
        f = tempfile.TemporaryFile(dir=folder)  # noqa: SIM115
        ids = (llama_cpp.llama_token * llama.n_tokens)(*llama.input_ids[: llama.n_tokens].tolist())
        if not llama_cpp.llama_state_save_file(llama._ctx.ctx, _fd_path(f), ids, llama.n_tokens):
            f.close()
            raise OSError("llama_state_save_file failed")
        return f

    def _load_session_file(self, f: BinaryIO, ids: Sequence[int]) -> bool:
        import llama_cpp

        llama = self.llama
        read = (llama_cpp.llama_token * llama.n_ctx())()
        n = ctypes.c_size_t(0)
        loaded = (
            len(ids) <= llama.n_ctx()
            and llama_cpp.llama_state_load_file(llama._ctx.ctx, _fd_path(f), read, llama.n_ctx(), ctypes.byref(n))
            and list(read[: n.value]) == list(ids)
        )
        return self._restored(ids, bool(loaded))

    def _restored(self, ids: Sequence[int], loaded: bool) -> bool:
        """After a state load: the KV cache holds ``ids`` (``loaded``), or is emptied to evaluate from scratch."""
        llama = self.llama
        if not loaded:
            llama.reset()  # a state that does not fit: evaluate from scratch
            llama._ctx.kv_cache_seq_rm(-1, 0, -1)
            return False
        llama.input_ids[: len(ids)] = ids
        llama.n_tokens = len(ids)
        llama._requires_eval = True  # the logits are not part of the saved state
        return True

    def state_file(self, folder: Path) -> BinaryIO:
        """The context's state (the bytes :meth:`get_state` returns) in a new unlinked file of ``folder``,
        read from the state's start; the caller closes it. Written as a session file by llama.cpp, a tensor
        at a time (see :meth:`_put_aside`): the state is never whole in this process's memory."""
        f = self._session_file(folder)
        f.seek(12 + 4 * self.llama.n_tokens)  # past the session file's header: magic, version, count, tokens
        return f

    def load_state_file(self, f: BinaryIO, ids: Sequence[int]) -> bool:
        """Restore the state (:meth:`get_state`'s bytes) that ``f`` holds from its position on and that holds
        ``ids``, through a session file made of it (no whole state in this process's memory); False (and
        an empty cache) if it does not fit."""
        import llama_cpp

        assert self.folder is not None
        with tempfile.TemporaryFile(dir=self.folder) as session:
            head = [llama_cpp.LLAMA_SESSION_MAGIC, llama_cpp.LLAMA_SESSION_VERSION, len(ids), *map(int, ids)]
            session.write(np.asarray(head, dtype="<u4").tobytes())
            shutil.copyfileobj(f, session, 1 << 20)
            session.flush()
            return self._load_session_file(session, ids)

    def _restore(self, state: bytearray | BinaryIO, ids: Sequence[int]) -> bool:
        if isinstance(state, bytearray):
            return self.set_state(state, ids)
        return self._load_session_file(state, ids)

    def get_state(self) -> bytearray:
        """The context's state (the KV cache of what it evaluated), written by llama.cpp straight
        into the buffer returned (a copy into bytes, then a slice, held three states at once)."""
        import llama_cpp

        ctx = self.llama._ctx.ctx
        size = int(llama_cpp.llama_state_get_size(ctx))
        buf = bytearray(size)
        n = int(llama_cpp.llama_state_get_data(ctx, (ctypes.c_uint8 * size).from_buffer(buf), size))
        del buf[n:]  # no copy when the state fills its size (the ctypes view is gone by now)
        return buf

    def set_state(self, data: bytes | bytearray | mmap.mmap | memoryview, ids: Sequence[int], offset: int = 0) -> bool:
        """Restore a state from :meth:`get_state` that holds ``ids`` (``data`` from ``offset`` on); False
        (and an empty cache) if it does not fit."""
        import llama_cpp

        llama = self.llama
        size = len(data) - offset
        # The data's own buffer, not a copy of it: llama.cpp only reads it.
        view: Any = None
        if isinstance(data, bytes):
            src: Any = ctypes.cast(ctypes.c_char_p(data[offset:] if offset else data), ctypes.POINTER(ctypes.c_uint8))
        else:
            src = view = (ctypes.c_uint8 * size).from_buffer(data, offset) if size > 0 else None
        try:
            fits = size > 0 and len(ids) <= llama.n_ctx()
            fits = fits and llama_cpp.llama_state_set_data(llama._ctx.ctx, src, size) == size
        finally:
            del src, view  # a map closes only once no ctypes view of it is left
        return self._restored(ids, fits)

    def common_prefix(self, tokens: Sequence[int]) -> int:
        """How many leading ``tokens`` the KV cache holds already."""
        llama = self.llama
        n = min(llama.n_tokens, len(tokens))
        if n == 0:
            return 0
        differ = np.flatnonzero(llama.input_ids[:n] != np.asarray(tokens[:n]))
        return int(differ[0]) if differ.size else n

    def extend(self, tokens: list[int], stop: Callable[[], bool], chunk: int) -> int:
        """Evaluate what the KV cache lacks of ``tokens``, ``chunk`` tokens at a time, until ``stop()``.
        Returns how many tokens were evaluated."""
        llama = self.llama
        common = self.common_prefix(tokens)
        if common < llama.n_tokens:
            llama._ctx.kv_cache_seq_rm(-1, common, -1)
            llama.n_tokens = common
        done = 0
        for i in range(common, len(tokens), chunk):
            if stop():
                break
            piece = tokens[i : i + chunk]
            llama.eval(piece)
            done += len(piece)
        return done

    def logits_after(self, tokens: list[int]) -> Any:
        """The next-token logits after ``tokens``, evaluating only what the KV cache lacks."""
        llama = self.llama
        n = llama.n_tokens
        common = self.common_prefix(tokens)
        if common == len(tokens):
            common -= 1  # the logits of the last token are not kept: evaluate it again
        if common < n:
            llama._ctx.kv_cache_seq_rm(-1, common, -1)
            llama.n_tokens = common
        llama.eval(tokens[common:])
        return np.ctypeslib.as_array(llama._ctx.get_logits(), shape=(llama.n_vocab(),)).copy()
