"""The export's manifests and per-task files: transcripts, subtitles, and the sha256 of every file.

Each task folder's ``manifest.json`` says what the task is, where it came from (the recording
and its sha256, the world, the seed, the language model) and which files make each item;
the top-level ``manifest.json`` lists the tasks.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from core.language.types import Frame
from core.paths import sha256_file
from core.stimuli.recorded import Recorded
from core.stimuli.subtitles import cues, srt, vtt
from core.stimuli.tasks import Task

FORMAT = "mentalist-stimuli/1"


def write_json(path: Path, data: Any) -> None:
    """Strict, indented JSON at ``path`` (its folder made first)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, ensure_ascii=False, indent=2, allow_nan=False) + "\n", encoding="utf-8")


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def clear_ours(folder: Path) -> None:
    """Remove what an earlier export wrote in ``folder`` (only our names), so the manifest lists no stale files."""
    names = ["plan_view.mp4", "front_view.mp4", "trajectory.png", "manifest.json"]
    names += [f"{f.value}/{n}" for f in Frame for n in ("transcript.json", "subtitles.srt", "subtitles.vtt")]
    for name in names:
        (folder / name).unlink(missing_ok=True)


def top_level(manifest: dict[str, Any]) -> dict[str, Any]:
    """The top-level manifest: session paths from the export's root, and each task in brief."""
    top = dict(manifest)
    top["session"] = {f: {**v, "file": v["file"].removeprefix("../")} for f, v in manifest["session"].items()}
    top["tasks"] = [
        {k: e[k] for k in ("index", "folder", "command", "target", "start", "end", "outcome", "duration")}
        for e in manifest["tasks"]
    ]
    return top


def manifest_header(source: Any, meta: dict[str, str]) -> dict[str, Any]:
    """What every manifest (the top level's and each task's) says about the recording."""
    return {
        "format": FORMAT,
        "source": source,
        "world": meta.get("world", ""),
        "seed": meta.get("seed", ""),
        "scenario": meta.get("scenario", ""),
        "recorded_frame": meta.get("frame", ""),
        "language": _language(meta),
    }


def _language(meta: dict[str, str]) -> dict[str, str]:
    return {
        "backend": meta.get("language_backend", ""),
        "model": meta.get("language_model", ""),
        "model_sha256": meta.get("language_model_sha256", ""),
    }


def write_task(
    folder: Path,
    task: Task,
    rec: Recorded,
    meta: dict[str, str],
    source: dict[str, str],
    want: list[Frame],
    chats: dict[str, list[dict[str, Any]]],
    narration: dict[str, dict[str, Any]],
    session_files: dict[str, dict[str, str]],
    fps: int,
    size: tuple[int, int],
    plan_frames: int,
    front_frames: int,
    render_size: tuple[int, int] | None,
    has_world: bool,
) -> dict[str, Any]:
    """Write one task's transcripts, subtitles and manifest; returns its entry for the index."""
    items: dict[str, Any] = {"bare": {"plan_view": "plan_view.mp4"}}
    if front_frames:
        items["bare"]["front_view"] = "front_view.mp4"
    for frame in want:
        lines = [
            {**line, "video_t": round(float(line.get("t", 0.0)) - task.start, 6)}
            for line in chats[frame.value][task.chat_start : task.chat_end]
            if float(line.get("t", 0.0)) <= task.video_end + 1e-6
        ]
        fdir = folder / frame.value
        write_json(
            fdir / "transcript.json",
            {
                "frame": frame.value,
                "task": task.index,
                "video_start": task.start,
                "narration": narration[frame.value],
                "session_transcript": session_files[frame.value]["file"].replace("../", "../../"),
                "lines": lines,
            },
        )
        cue_list = cues(lines, task.start)
        (fdir / "subtitles.srt").write_text(srt(cue_list), encoding="utf-8")
        (fdir / "subtitles.vtt").write_text(vtt(cue_list), encoding="utf-8")
        items[frame.value] = {
            **items["bare"],
            "transcript": f"{frame.value}/transcript.json",
            "subtitles_srt": f"{frame.value}/subtitles.srt",
            "subtitles_vtt": f"{frame.value}/subtitles.vtt",
            "utterances": sum(1 for line in lines if line.get("role") == "robot"),
        }
    duration = plan_frames / fps
    entry = {
        "index": task.index,
        "folder": task.folder,
        "command": task.command,
        "target": task.target,
        "start": task.start,
        "end": _finite(task.end),
        "outcome": task.outcome,
        "duration": duration,
    }
    manifest = {
        **manifest_header(source, meta),
        "task": {
            "index": task.index,
            "command": task.command,
            "target": task.target,
            "goal_ids": task.goal_ids,
            "start": task.start,
            "end": _finite(task.end),
            "outcome": task.outcome,
            "detail": task.detail,
            "task_duration": _finite(task.end - task.start),
        },
        "video": {
            "start": task.start,
            "end": task.start + duration,
            "duration": duration,
            "fps": fps,
            "size": list(size),
            "codec": "h264",
            "pix_fmt": "yuv420p",
            "plan_view": {"file": "plan_view.mp4", "frames": plan_frames, "map": "world" if has_world else "/map"},
            "front_view": (
                {"file": "front_view.mp4", "frames": front_frames, "render_size": list(render_size or size)}
                if front_frames
                else None
            ),
        },
        "frames": [f.value for f in want],
        "items": items,
        "session_transcripts": session_files,
        # The damage that cut this task short, if it did; the recording's state beside it.
        "truncated": rec.truncated if task.outcome == "truncated" else None,
        "recording_truncated": rec.truncated,
    }
    manifest["files"] = {
        p.relative_to(folder).as_posix(): sha256_file(p)
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != "manifest.json"
    }
    write_json(folder / "manifest.json", manifest)
    return entry


__all__ = ["FORMAT", "clear_ours", "manifest_header", "top_level", "write_json", "write_task"]
