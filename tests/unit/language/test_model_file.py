"""The model file's sha256 kept on disk between runs (core.language.llm.model_file.file_sha256)."""

from __future__ import annotations

import hashlib
import json
import os

from core.language.llm import model_file


def test_sha256_is_kept_on_disk_and_renewed_when_the_file_changes(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setattr(model_file, "_HASHES", {})
    path = tmp_path / "model.gguf"
    path.write_bytes(b"GGUF" + bytes(range(256)) * 64)
    digest = model_file.file_sha256(path)
    assert digest == hashlib.sha256(path.read_bytes()).hexdigest()
    kept = json.loads(model_file.hash_cache_file().read_text(encoding="utf-8"))
    assert list(kept.values()) == [digest]

    # A new process (no hashes in memory) reads the kept one: the file is not read again.
    monkeypatch.setattr(model_file, "_HASHES", {})
    reads = []
    monkeypatch.setattr(model_file, "sha256_file", lambda p: reads.append(p) or "")
    assert model_file.file_sha256(path) == digest and reads == []
    monkeypatch.undo()

    # Written again with the same size and modification time: the change time differs, so it is hashed anew.
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    st = path.stat()
    path.write_bytes(b"GGUF" + bytes(reversed(range(256))) * 64)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert model_file.file_sha256(path) == hashlib.sha256(path.read_bytes()).hexdigest() != digest


def test_a_damaged_cache_only_costs_a_hash(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    (cache / "mentalist").mkdir(parents=True)
    (cache / "mentalist" / "file-hashes.json").write_text("{not json", encoding="utf-8")
    monkeypatch.setenv("XDG_CACHE_HOME", str(cache))
    monkeypatch.setattr(model_file, "_HASHES", {})
    path = tmp_path / "m.gguf"
    path.write_bytes(b"GGUF0123")
    assert model_file.file_sha256(path) == hashlib.sha256(b"GGUF0123").hexdigest()
    assert json.loads(model_file.hash_cache_file().read_text(encoding="utf-8"))  # written anew, whole
