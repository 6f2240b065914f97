"""The small test study, built once per test process (tests that share it run in one xdist group)."""

from __future__ import annotations

import atexit
import functools
import hashlib
import shutil
import tempfile
from pathlib import Path

STUDY = Path(__file__).parent / "data" / "small_study.toml"
BUILD_DIR = ".build"
# Short segments: every test video (25 to 40 s at 4 fps) is cut into several, and joined.
SEGMENT = 24


@functools.cache
def reference() -> tuple[Path, dict]:
    """The test study built with 2 local workers, its videos in SEGMENT-frame segments: (its folder, the summary)."""
    from core.stimuli.study.build import build
    from core.stimuli.study.design import load_study

    root = Path(tempfile.mkdtemp(prefix="mentalist-test-study-"))
    atexit.register(shutil.rmtree, root, ignore_errors=True)
    out = root / "ref"
    return out, build(load_study(STUDY), out, workers=2, segment_frames=SEGMENT)


def item_files(out: Path) -> dict[str, str]:
    """Every file of a built set but the build's own state, with its sha256."""
    return {
        p.relative_to(out).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(out.rglob("*"))
        if p.is_file() and p.relative_to(out).parts[0] != BUILD_DIR
    }
