"""Read-only tables straight from a model's safetensors file: one memory map, no copy.

A table read this way lives in the page cache, shared by every process that maps the file, and
only the pages a lookup touches are read in; :func:`release` hands the pages a one-off pass read
(copying a layer's matrices) back, so that they stop counting in this process's RSS.
"""

from __future__ import annotations

import contextlib
import json
import mmap
from pathlib import Path

import numpy as np

_DTYPES = {"F32": np.float32, "F16": np.float16, "I64": np.int64, "I32": np.int32}


def mapped_safetensors(path: Path) -> dict[str, np.ndarray]:
    """A safetensors file's tensors as read-only arrays over one memory map of the file (no copy).

    The format: an 8-byte little-endian header length, a JSON header naming each tensor's dtype,
    shape and byte range, then the data. The same values ``safetensors.numpy.load_file`` reads
    into fresh memory, without reading the whole file.
    """
    raw = np.memmap(path, dtype=np.uint8, mode="r")
    size = int.from_bytes(raw[:8].tobytes(), "little")
    header = json.loads(raw[8 : 8 + size].tobytes())
    start = 8 + size
    out = {}
    for name, info in header.items():
        if name == "__metadata__":
            continue
        dtype = np.dtype(_DTYPES[info["dtype"]]).newbyteorder("<")
        begin, end = info["data_offsets"]
        out[name] = raw[start + begin : start + end].view(dtype).reshape(info["shape"])
    return out


def read_tensors(path: Path, names: list[str]) -> dict[str, np.ndarray]:
    """Tensors of a safetensors file read into fresh arrays with plain file reads: the same values as
    the map's, without mapping the file's pages into this process (a one-off pass over a map leaves
    them in its RSS until :func:`release`, beside the copies made from them)."""
    with open(path, "rb") as f:
        size = int.from_bytes(f.read(8), "little")
        header = json.loads(f.read(size))
        out = {}
        for name in names:
            info = header[name]
            begin, end = info["data_offsets"]
            arr = np.empty(info["shape"], dtype=np.dtype(_DTYPES[info["dtype"]]).newbyteorder("<"))
            f.seek(8 + size + begin)
            if f.readinto(memoryview(arr).cast("B")) != end - begin:
                raise ValueError(f"{path}: tensor {name} is cut short")
            out[name] = arr
    return out


def release(tensors: dict[str, np.ndarray]) -> None:
    """Drop the resident pages of the memory map behind ``tensors`` from this process (MADV_DONTNEED
    on a read-only file map: the next read faults a page in again from the page cache)."""
    base = next(iter(tensors.values()), None)
    while base is not None and not isinstance(base, np.memmap):
        base = base.base
    if isinstance(base, np.memmap) and base._mmap is not None:  # numpy keeps the file's mmap.mmap there
        with contextlib.suppress(OSError, ValueError):
            base._mmap.madvise(mmap.MADV_DONTNEED)
