"""MP4 segments joined by packet copy: the joined video decodes as the segments one after another."""

from __future__ import annotations

import itertools
from pathlib import Path

import av
import numpy as np
import pytest

from core.stimuli.video import VideoWriter, concat_mp4


def _frames(n: int) -> list[np.ndarray]:
    """A bar moving across a grey picture, a counter in the corner: every frame differs."""
    out = []
    for i in range(n):
        img = np.full((96, 128, 3), 90, np.uint8)
        img[:, (3 * i) % 118 : (3 * i) % 118 + 10] = (230, 200, 40)
        img[8:24, 8:24] = (2 * i) % 256
        out.append(img)
    return out


def _encode(frames: list[np.ndarray], path: Path) -> bytes:
    with VideoWriter(path, 10, (128, 96)) as writer:
        for img in frames:
            writer.write(img)
    return path.read_bytes()


def _decode(path: Path) -> list[tuple[int, np.ndarray]]:
    with av.open(str(path)) as container:
        return [(f.pts, f.to_ndarray(format="rgb24")) for f in container.decode(video=0)]


def test_joined_segments_decode_to_the_segments_frames_in_order(tmp_path: Path) -> None:
    frames = _frames(130)
    cuts = [(0, 50), (50, 90), (90, 130)]
    parts = [_encode(frames[a:b], tmp_path / f"part{a}.mp4") for a, b in cuts]
    assert concat_mp4(parts, tmp_path / "joined.mp4") == 130
    joined = _decode(tmp_path / "joined.mp4")
    pieces = [img for a, _ in cuts for _, img in _decode(tmp_path / f"part{a}.mp4")]
    assert len(joined) == 130
    assert all(np.array_equal(img, piece) for (_, img), piece in zip(joined, pieces, strict=True))
    assert all(p < q for (p, _), (q, _) in itertools.pairwise(joined))  # presentation order kept
    with av.open(str(tmp_path / "joined.mp4")) as container:
        stream = container.streams.video[0]
        assert stream.frames == 130 and float(stream.duration * stream.time_base) == pytest.approx(13.0)
    # Close to the video encoded whole: the cut costs a key frame per segment, no visible change.
    _encode(frames, tmp_path / "whole.mp4")
    whole = _decode(tmp_path / "whole.mp4")
    diff = max(
        float(np.abs(a.astype(int) - b.astype(int)).mean()) for (_, a), (_, b) in zip(joined, whole, strict=True)
    )
    assert diff < 2.0


def test_the_join_is_deterministic(tmp_path: Path) -> None:
    frames = _frames(40)
    parts = [_encode(frames[a:b], tmp_path / f"p{a}.mp4") for a, b in ((0, 17), (17, 40))]
    concat_mp4(parts, tmp_path / "a.mp4")
    concat_mp4(parts, tmp_path / "b.mp4")
    assert (tmp_path / "a.mp4").read_bytes() == (tmp_path / "b.mp4").read_bytes()


def test_a_part_that_is_not_an_mp4_is_refused(tmp_path: Path) -> None:
    good = _encode(_frames(10), tmp_path / "p.mp4")
    with pytest.raises(ValueError):  # av's InvalidDataError: the build names the video and the cause
        concat_mp4([good, b"not a video"], tmp_path / "bad.mp4")
