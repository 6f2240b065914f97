"""The small test study, built once by the real builder and kept by content for every test process.

The set is built in a folder named by the sha256 of the study file, the code version and the
build's options, under a lock, so the xdist workers and later runs on this machine share one
build; a tests that changes a set copies it first.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
STUDY = ROOT / "evaluation" / "small_study.toml"
PAPER = Path(__file__).resolve().parents[2] / "studies" / "paper.toml"
# The small study in English and Italian, a between-participants factor (lists per language).
BILINGUAL = Path(__file__).resolve().parents[2] / "evaluation" / "small_study_bilingual.toml"
BUILD_DIR = ".build"
# Short segments: every test video (25 to 40 s at 4 fps) is cut into several, and joined.
SEGMENT = 24
CACHE = Path(tempfile.gettempdir()) / f"mentalist-test-sets-{os.getuid()}"


def built_set(study: Path = STUDY, **options: object) -> tuple[Path, dict]:
    """``study`` built by :func:`core.stimuli.study.build.build` with ``options``: (its folder, the
    summary of the build that made it). Built at most once per content, whoever asks first."""
    from core.stimuli.study.build import build
    from core.stimuli.study.design import load_study
    from core.stimuli.study.items import code_version

    env = os.environ.get("MENTALIST_RENDERER", "")  # "tiny" in the tests (tests/conftest.py)
    # the language files outside the code version (their sha256 are in the set's manifest) are in the key too
    data = b"".join(p.read_bytes() for d in ("instruments", "web/locales") for p in sorted((ROOT / d).glob("*.toml")))
    key = hashlib.sha256(
        study.read_bytes() + code_version().encode() + json.dumps([options, env]).encode() + data
    ).hexdigest()
    root = CACHE / f"{study.stem}-{key[:16]}"
    root.mkdir(parents=True, exist_ok=True)
    out, done = root / "set", root / "summary.json"
    with open(root / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.is_file():
            summary = build(load_study(study), out, **options)
            done.write_text(json.dumps(summary))
        return out, json.loads(done.read_text())


def reference() -> tuple[Path, dict]:
    """The test study built with 2 local workers, its videos in SEGMENT-frame segments: (its folder, the summary)."""
    return built_set(STUDY, workers=2, segment_frames=SEGMENT)


def bilingual() -> tuple[Path, dict]:
    """The bilingual test study, built as :func:`reference` builds the English one: (its folder, the summary)."""
    return built_set(BILINGUAL, workers=2, segment_frames=SEGMENT)


def item_files(out: Path) -> dict[str, str]:
    """Every file of a built set but the build's own state, with its sha256."""
    return {
        p.relative_to(out).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(out.rglob("*"))
        if p.is_file() and p.relative_to(out).parts[0] != BUILD_DIR
    }
