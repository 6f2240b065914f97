"""The set's description: each item's ``item.json``, ``lists.csv``, ``index.html`` and ``manifest.json``.

Written after every node is built and every line audited, each only when its bytes change.
Nothing here holds a wall-clock time, so the same study gives the same files however it was
built (1 or N workers, a local pool or Ray).
"""

from __future__ import annotations

import json
import platform
from pathlib import Path
from typing import Any

from core.paths import sha256_file
from core.stimuli.study import jobs
from core.stimuli.study.design import Study
from core.stimuli.study.items import BUILD_DIR, LIBRARIES, ModelIdentity, code_version, version, write_atomic
from core.stimuli.study.lists import cells, lists_csv, make_lists

FORMAT = "mentalist-study/1"
VIDEO = {"plan": "plan_view.mp4", "front": "front_view.mp4"}


def item_entry(study: Study, task: str, condition: str, duration: float) -> dict[str, Any]:
    """One item (a task in one condition) with its paths relative to the build folder."""
    views = {}
    for view in study.views:
        entry: dict[str, Any] = {"video": f"{task}/{VIDEO[view]}"}
        if condition != "bare":
            entry["subtitles_vtt"] = f"{task}/{condition}/subtitles.vtt"
            entry["subtitles_srt"] = f"{task}/{condition}/subtitles.srt"
            if study.burn_in:  # the same video with the subtitles drawn in
                entry["video_burned_in"] = f"{task}/{condition}/{VIDEO[view]}"
        views[view] = entry
    return {
        "item": f"{task}/{condition}",
        "task": task,
        "condition": condition,
        "views": views,
        "transcript": f"{task}/{condition}/transcript.jsonl" if condition != "bare" else None,
        "duration": duration,
    }


def _relative(entry: dict[str, Any]) -> dict[str, Any]:
    """The item's description as its own ``item.json`` says it: paths relative to the item folder."""
    base = entry["item"] + "/"
    task = entry["task"] + "/"

    def rel(path: str | None) -> str | None:
        if path is None:
            return None
        return path.removeprefix(base) if path.startswith(base) else "../" + path.removeprefix(task)

    views = {v: {k: rel(p) for k, p in e.items()} for v, e in entry["views"].items()}
    return {**entry, "views": views, "transcript": rel(entry["transcript"])}


def _files(out: Path) -> dict[str, str]:
    """Every file of the set but the manifest and the build's own state, with its sha256."""
    return {
        p.relative_to(out).as_posix(): sha256_file(p)
        for p in sorted(out.rglob("*"))
        if p.is_file()
        and p.name != "manifest.json"
        and p.relative_to(out).parts[0] != BUILD_DIR
        and not p.name.startswith(".")
    }


def assemble(
    out: Path,
    study: Study,
    model: ModelIdentity,
    sim_info: dict[str, dict[str, Any]],
    narrate_info: dict[tuple[str, str], dict[str, Any]],
    ends: dict[str, float],
    renderer: str | None = None,
) -> dict[str, Any]:
    """Write the items' descriptions, the lists, the preview and the manifest; returns a summary.

    ``renderer`` is the one that drew the front views ("egl" or "tiny"; None without them).
    """
    from core.stimuli.study.preview import index_html

    task_ids = [t.id for t in study.tasks]
    durations = {t: len(jobs.frame_times(ends[t], study.fps)) / study.fps for t in task_ids}
    items = [item_entry(study, t, c, durations[t]) for t in task_ids for c in study.conditions]
    for entry in items:
        write_atomic(out / entry["item"] / "item.json", jobs.dumps(_relative(entry)))
    rows = make_lists(task_ids, study.frames, study.views, study.design, study.seed)
    write_atomic(out / "lists.csv", lists_csv(rows).encode())
    groups: dict[str, list[int]] = {}
    for row in rows:
        if row.list_id not in groups.setdefault(row.group, []):
            groups[row.group].append(row.list_id)
    write_atomic(out / "index.html", index_html(study, items, rows).encode())
    manifest = {
        "format": FORMAT,
        "study": {
            "name": study.name,
            "file": study.path.name,
            "sha256": study.sha256,
            "seed": study.seed,
            "design": study.design,
            "frames": list(study.frames),
            "views": list(study.views),
            "fps": study.fps,
            "size": list(study.size),
            "llm": study.llm,
            "burn_in": study.burn_in,
        },
        "renderer": renderer,
        "language": model.to_dict(),
        "versions": {
            "python": platform.python_version(),
            **{lib: version(lib) for lib in LIBRARIES},
            "code": code_version(),
        },
        "tasks": [
            {
                "id": t.id,
                "world": t.scenario.world,
                "seed": t.seed,
                "source": t.source,
                "duration": durations[t.id],
                **sim_info[t.id],
                "narration": {f: narrate_info[(t.id, f)] for f in study.frames},
            }
            for t in study.tasks
        ],
        "items": items,
        "lists": {
            "file": "lists.csv",
            "count": len(groups and {i for ids in groups.values() for i in ids}),
            "groups": groups,
            "cells": {g: [list(c) for c in cs] for g, cs in cells(study.frames, study.views, study.design).items()},
        },
        "files": _files(out),
    }
    write_atomic(out / "manifest.json", (json.dumps(manifest, ensure_ascii=False, indent=2) + "\n").encode())
    n_lists, n_files = manifest["lists"]["count"], len(manifest["files"])
    return {"tasks": len(task_ids), "items": len(items), "lists": n_lists, "files": n_files}


__all__ = ["FORMAT", "assemble", "item_entry"]
