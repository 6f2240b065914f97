"""Front-view frames for the export, in frame order: rendered by worker processes ahead of the
encoder (``python -m core.stimuli.render``, see :func:`core.stimuli.render.serve_front`), or in
this process.
"""

from __future__ import annotations

import os
import queue
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from typing import Any

import numpy as np

from core.world import World

FRONT_BLOCK = 10  # frames a render worker does in one go (blocks alternate between workers)
QUEUE_FRAMES = 60  # front frames a worker may render ahead of the encoder (bounds the memory)


class FrontFrames:
    """Front-view images in frame order, rendered by worker processes (or here, with ``workers=0``).

    The frames of all tasks are cut into blocks of FRONT_BLOCK that alternate between the
    workers (``python -m core.stimuli.render``, see :func:`core.stimuli.render.serve_front`). A thread per worker
    reads its images into a bounded queue, so a worker renders at most QUEUE_FRAMES ahead of the
    encoder. A worker that fails leaves its blocks to this process.
    """

    def __init__(
        self, world: World, world_ref: str, render_size: tuple[int, int], workers: int, poses: list[np.ndarray]
    ) -> None:
        self.world = world
        self.render_size = render_size
        self.failed: str | None = None
        self._local: Any = None
        self._procs: list[Any] = []
        self._queues: list[queue.Queue[np.ndarray | None]] = []
        self._tmp = tempfile.TemporaryDirectory(prefix="mentalist-front-")
        blocks = [p[lo : lo + FRONT_BLOCK] for p in poses for lo in range(0, len(p), FRONT_BLOCK)]
        self.workers = min(max(0, int(workers)), len(blocks))
        self._owner = [b % self.workers for b in range(len(blocks))] if self.workers else []
        self._block = 0
        w, h = render_size
        nbytes = w * h * 3
        # The worker must import this very `core` package, wherever the caller's cwd is.
        root = str(Path(__file__).resolve().parents[2])
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)}
        for k in range(self.workers):
            mine = [blk for b, blk in enumerate(blocks) if b % self.workers == k]
            path = Path(self._tmp.name) / f"poses_{k}.npy"
            np.save(path, np.concatenate(mine) if mine else np.empty((0, 3)))
            errors = open(Path(self._tmp.name) / f"stderr_{k}.txt", "wb")  # noqa: SIM115 - closed with the dir
            proc = subprocess.Popen(
                _worker_command(world_ref, w, h, path),
                stdout=subprocess.PIPE,
                stderr=errors,
                stdin=subprocess.DEVNULL,
                env=env,
            )
            q: queue.Queue[np.ndarray | None] = queue.Queue(maxsize=QUEUE_FRAMES)
            threading.Thread(target=_pump, args=(proc.stdout, nbytes, (h, w, 3), q), daemon=True).start()
            self._procs.append((proc, errors))
            self._queues.append(q)

    def frames(self, poses: np.ndarray) -> Any:
        """The images for the next task's poses (tasks in the order they were given), in order."""
        from core.stimuli.render import FrontCamera

        for lo in range(0, len(poses), FRONT_BLOCK):
            block = poses[lo : lo + FRONT_BLOCK]
            owner = self._owner[self._block] if self.workers else None
            self._block += 1
            for pose in block:
                image = None
                if owner is not None and self.failed is None:
                    image = self._queues[owner].get()
                    if image is None:
                        self.failed = self._why(owner)
                        self._stop()  # the other workers' frames would now come out of order
                if image is None:
                    if self._local is None:
                        self._local = FrontCamera(self.world, *self.render_size)
                    image = self._local.render(*map(float, pose))
                yield image

    def _why(self, k: int) -> str:
        proc, errors = self._procs[k]
        code = proc.wait()
        errors.flush()
        tail = Path(errors.name).read_text(errors="replace").strip().splitlines()[-1:] if errors.name else []
        return f"front-view worker {k} stopped early (exit code {code}{': ' + tail[0] if tail else ''})"

    def _stop(self) -> None:
        for proc, _ in self._procs:
            if proc.poll() is None:
                proc.terminate()
        for q in self._queues:  # unblock the pump threads, so that they see the end and exit
            while True:
                try:
                    q.get_nowait()
                except queue.Empty:
                    break

    def close(self) -> None:
        """Stop the workers and remove their files."""
        self._stop()
        for proc, errors in self._procs:
            proc.wait()
            errors.close()
        self._tmp.cleanup()
        if self._local is not None:
            self._local.close()


def _worker_command(world_ref: str, width: int, height: int, poses: Path) -> list[str]:
    """The command line of one front-view render worker (see core.stimuli.render.serve_front)."""
    return [sys.executable, "-m", "core.stimuli.render", world_ref, str(width), str(height), str(poses)]


def _pump(stream: Any, nbytes: int, shape: tuple[int, int, int], q: queue.Queue[np.ndarray | None]) -> None:
    """Read fixed-size images from a worker's stdout into ``q``; None marks its end."""
    try:
        while len(data := stream.read(nbytes)) == nbytes:
            q.put(np.frombuffer(data, dtype=np.uint8).reshape(shape))
    except (OSError, ValueError):
        pass
    finally:
        q.put(None)


__all__ = ["FRONT_BLOCK", "QUEUE_FRAMES", "FrontFrames"]
