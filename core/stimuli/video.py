"""Video encoding for the export: H.264 (libx264, yuv420p) MP4 files written one RGB frame at a time with PyAV.

The encoder is pinned to one thread and, on CPUs with AVX-512, to x264's code up to AVX2
(:func:`x264_asm`), so that an export of the same recording gives the same files.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from fractions import Fraction
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np


def yuv_size(size: Sequence[int]) -> tuple[int, int]:
    """``size`` checked for yuv420p (both sides even, at least 16 px)."""
    w, h = int(size[0]), int(size[1])
    if w < 16 or h < 16 or w % 2 or h % 2:
        raise ValueError(f"video size must be even and at least 16x16 (yuv420p), got {w}x{h}")
    return w, h


# x264's instruction sets up to AVX2, as x264 names them, after the /proc/cpuinfo flag of each.
_X264_UP_TO_AVX2 = (
    ("sse", "MMX2"),
    ("sse", "SSE"),
    ("sse2", "SSE2"),
    ("ssse3", "SSSE3"),
    ("sse4_1", "SSE4"),
    ("sse4_2", "SSE4.2"),
    ("abm", "LZCNT"),
    ("avx", "AVX"),
    ("fma", "FMA3"),
    ("bmi1", "BMI1"),
    ("bmi2", "BMI2"),
    ("avx2", "AVX2"),
)


def x264_asm(cpuinfo: str | None = None) -> str | None:
    """The ``asm`` x264 parameter that keeps its output deterministic on this CPU, or None for
    x264's own choice.

    On a CPU with AVX-512, x264 (the build PyAV ships) uses AVX-512 code whose output varies
    from one encode to the next: on the development machine (a Xeon with AVX-512 under a
    hypervisor) the same frames encoded 20 to 25 times in one process gave 2 to 4 different
    files, and 4 of 5 test exports had a video that a second export of the same recording did
    not reproduce (2 of them in decoded frames, not only bytes). Capped at AVX2, 100 encodes
    gave one file, the one the AVX-512 code gives most of the time, and 5 of 5 exports matched.
    Elsewhere x264 chooses.
    """
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            return None
    line = next((ln for ln in cpuinfo.splitlines() if ln.split(":")[0].strip() == "flags"), "")
    flags = set(line.partition(":")[2].split())
    if "avx512f" not in flags:
        return None
    return ",".join([name for flag, name in _X264_UP_TO_AVX2 if flag in flags] + ["Cache64"])


_x264_asm = cache(x264_asm)  # this machine's, read once

# x264's superfast preset with veryfast's macroblock tree and 10-frame look-ahead put back: on the
# front view of the 56 s task (640x480, crf 20, one thread) 3.8 ms a frame against veryfast's 7.3,
# 2.32 MB against 2.05 and 43.2 dB against 43.5 (PSNR of the decoded frames); plain superfast (no
# macroblock tree) is as fast but 2.4 times the file. The plan view: 1.1 against 1.4 ms a frame.
PRESET = "superfast"
X264_PARAMS = "mbtree=1:rc-lookahead=10"


class VideoWriter:
    """An H.264 (libx264, yuv420p) MP4 written one RGB frame at a time.

    Frames of another size than the video's are scaled by swscale (bilinear). ``preset`` is
    :data:`PRESET` (with :data:`X264_PARAMS`) unless told otherwise. ``threads=1``
    keeps the encoder on one core (the other renders the other view) and, with
    :func:`x264_asm`, its output deterministic.
    """

    def __init__(
        self,
        path: str | Path,
        fps: int,
        size: Sequence[int],
        *,
        crf: int = 20,
        preset: str = PRESET,
        threads: int = 1,
    ) -> None:
        import av

        self.path = Path(path)
        self.fps = int(fps)
        self.width, self.height = yuv_size(size)
        # faststart puts the index first: online studies stream the stimuli.
        self._container = av.open(str(self.path), mode="w", options={"movflags": "+faststart"})
        options = {"crf": str(crf), "preset": preset, "threads": str(threads)}
        params = [X264_PARAMS] if preset == PRESET else []
        asm = _x264_asm()
        if asm:
            params.append(f"asm={asm}")
        if params:
            options["x264-params"] = ":".join(params)
        stream = self._container.add_stream("libx264", rate=self.fps, options=options)
        stream.width, stream.height = self.width, self.height
        stream.pix_fmt = "yuv420p"
        stream.codec_context.time_base = Fraction(1, self.fps)
        self._stream = stream
        self.frames = 0
        self.encode_s = 0.0

    def write(self, rgb: np.ndarray) -> None:
        """Append one frame (H x W x 3 uint8)."""
        import av

        t0 = time.perf_counter()
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        frame = frame.reformat(width=self.width, height=self.height, format="yuv420p", interpolation="BILINEAR")
        frame.pts = self.frames
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1
        self.encode_s += time.perf_counter() - t0

    def close(self) -> int:
        """Flush the encoder and close the file; returns the number of frames written."""
        if self._container is not None:
            for packet in self._stream.encode(None):
                self._container.mux(packet)
            self._container.close()
            self._container = None
        return self.frames

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def concat_mp4(parts: Sequence[bytes], path: str | Path) -> int:
    """Join MP4 segments written by :class:`VideoWriter` (same size and fps) into one MP4 at ``path``.

    The packets are copied, not re-encoded: each segment starts with a key frame and every
    segment's encoder had the same settings, so the joined stream decodes as the frames of the
    segments one after another. The timestamps of each segment are shifted by the length of
    those before it (its decoding delay is the same as theirs, so decoding times stay in order).
    Returns the number of frames.
    """
    import io

    import av

    out = av.open(str(path), mode="w", format="mp4", options={"movflags": "+faststart"})
    stream: Any = None
    frames = 0
    try:
        for k, data in enumerate(parts):
            with av.open(io.BytesIO(data), mode="r") as src:
                video = src.streams.video[0]
                rate = video.average_rate or video.guessed_rate
                if rate is None or video.time_base is None:
                    raise ValueError(f"segment {k}: no frame rate in the MP4")
                per_frame = 1 / (Fraction(rate) * video.time_base)
                if per_frame.denominator != 1:
                    raise ValueError(f"segment {k}: a frame is not a whole number of time-base ticks")
                if stream is None:
                    stream = out.add_stream_from_template(video)
                shift = frames * int(per_frame)
                count = 0
                for packet in src.demux(video):
                    if packet.dts is None:  # the demuxer's empty flush packet
                        continue
                    packet.pts += shift
                    packet.dts += shift
                    packet.stream = stream
                    out.mux(packet)
                    count += 1
                frames += count
    finally:
        out.close()
    return frames


__all__ = ["VideoWriter", "concat_mp4", "x264_asm", "yuv_size"]
