"""The set's description: each item's ``item.json``, ``lists.csv``, ``index.html`` and ``manifest.json``.

Written after every node is built and every line audited, each only when its bytes change.
Nothing here holds a wall-clock time, so the same study gives the same files however it was
built (1 or N workers, a local pool or Ray). The files' shapes are :mod:`core.formats.stimulus_set`.
"""

from __future__ import annotations

import platform
from pathlib import Path
from typing import Any

from core.formats.freeze import FREEZE
from core.formats.stimulus_set import (
    BARE,
    FORMAT,
    ITEM_FILE,
    LISTS,
    MANIFEST,
    PREVIEW,
    SUBTITLES,
    TRANSCRIPT,
    VIEW_FILES,
    ItemEntry,
    ItemFile,
    ItemView,
    LanguageInfo,
    ListsInfo,
    MatchTable,
    NarrationInfo,
    SetManifest,
    StudyInfo,
    TaskEntry,
    dumps,
    lists_csv,
)
from core.language.locale import language_sha256
from core.paths import sha256_file
from core.stimuli.study import jobs
from core.stimuli.study.design import Study
from core.stimuli.study.items import BUILD_DIR, LIBRARIES, ModelIdentity, code_version, version, write_atomic
from core.stimuli.study.lists import language_groups, make_lists


def item_entry(study: Study, task: str, condition: str, duration: float, language: str | None = None) -> ItemEntry:
    """One item (a task in one condition, in ``language``: the study's first by default) with its
    paths relative to the build folder; its videos are the task's, whatever the language."""
    language = language or study.language
    name = study.item(task, condition, language)
    views = {}
    for view in study.views:
        video = f"{task}/{VIEW_FILES[view]}"
        if condition == BARE:
            views[view] = ItemView(video=video)
        else:
            views[view] = ItemView(
                video=video,
                subtitles_vtt=f"{name}/{SUBTITLES['vtt']}",
                subtitles_srt=f"{name}/{SUBTITLES['srt']}",
                # the same video with the subtitles drawn in
                video_burned_in=f"{name}/{VIEW_FILES[view]}" if study.burn_in else None,
            )
    transcript = f"{name}/{TRANSCRIPT}" if condition != BARE else None
    return ItemEntry(
        item=name, task=task, condition=condition, views=views, transcript=transcript, duration=duration,
        language=language, language_files=language_sha256(language),
    )  # fmt: skip


def _files(out: Path) -> dict[str, str]:
    """Every file of the set but the manifest, the build's own state and a freeze record, with its sha256."""
    return {
        p.relative_to(out).as_posix(): sha256_file(p)
        for p in sorted(out.rglob("*"))
        if p.is_file()
        and p.name != MANIFEST
        and p.relative_to(out).as_posix() != FREEZE  # study freeze's record is about the set, not of it
        and p.relative_to(out).parts[0] != BUILD_DIR
        and not p.name.startswith(".")
    }


def assemble(
    out: Path,
    study: Study,
    model: ModelIdentity,
    sim_info: dict[str, dict[str, Any]],
    narrate_info: dict[tuple[str, str, str], dict[str, Any]],
    ends: dict[str, float],
    renderer: Any = None,
    matching: MatchTable | None = None,
) -> dict[str, Any]:
    """Write the items' descriptions, the lists, the preview and the manifest; returns a summary.

    ``renderer`` is the one that drew the front views (a core.sim.renderer.RendererChoice; None without them).
    """
    from core.stimuli.study.preview import index_html

    task_ids = [t.id for t in study.tasks]
    durations = {t: len(jobs.frame_times(ends[t], study.fps)) / study.fps for t in task_ids}
    items = [
        item_entry(study, t, c, durations[t], lang)
        for t in task_ids
        for lang in study.languages
        for c in study.conditions
    ]
    for entry in items:
        write_atomic(out / entry.item / ITEM_FILE, dumps(ItemFile.of(entry), indent=1))
    rows = make_lists(task_ids, study.frames, study.views, study.design, study.seed, study.languages)
    write_atomic(out / LISTS, lists_csv(rows).encode())
    groups: dict[str, list[int]] = {}
    by_language: dict[str, list[int]] = {}
    for row in rows:
        if row.list_id not in groups.setdefault(row.group, []):
            groups[row.group].append(row.list_id)
            by_language.setdefault(row.language, []).append(row.list_id)
    language_files = {rel: sha for lang in study.languages for rel, sha in language_sha256(lang).items()}
    write_atomic(out / PREVIEW, index_html(study, items, rows, matching).encode())
    manifest = SetManifest(
        study=StudyInfo(
            name=study.name,
            file=study.path.name,
            sha256=study.sha256,
            seed=study.seed,
            design=study.design,
            frames=list(study.frames),
            views=list(study.views),
            fps=study.fps,
            size=list(study.size),
            llm=study.llm,
            burn_in=study.burn_in,
            completion=study.completion,
            description=study.description,
            authors=list(study.authors),
            license=study.license,
            language=study.language,
            language_files=language_files,
            languages=list(study.languages),
        ),
        renderer=renderer.name if renderer else None,
        renderer_version=renderer.version if renderer else None,
        renderer_notice=renderer.notice if renderer else None,
        language=LanguageInfo(**model.to_dict()),
        versions={
            "python": platform.python_version(),
            **{lib: version(lib) for lib in LIBRARIES},
            "code": code_version(),
        },
        tasks=[
            TaskEntry(
                id=t.id,
                world=t.scenario.world,
                seed=t.seed,
                source=t.source,
                duration=durations[t.id],
                **sim_info[t.id],
                # by frame; in a set of several languages by <language>/<frame>, as the items' names say
                narration={
                    (f"{lang}/{f}" if len(study.languages) > 1 else f): NarrationInfo(**narrate_info[(t.id, f, lang)])
                    for lang in study.languages
                    for f in study.frames
                },
                ist=t.ist,
                ist_by_language=t.ist_by_language or None,
            )
            for t in study.tasks
        ],
        items=items,
        lists=ListsInfo(
            count=len({i for ids in groups.values() for i in ids}),
            groups=groups,
            cells={
                g: [list(c) for c in cs]
                for g, (_, cs) in language_groups(study.frames, study.views, study.design, study.languages).items()
            },
            languages=by_language,
        ),
        matching=matching,
        files=_files(out),
    )
    write_atomic(out / MANIFEST, manifest.to_bytes())
    return {"tasks": len(task_ids), "items": len(items), "lists": manifest.lists.count, "files": len(manifest.files)}


__all__ = ["FORMAT", "assemble", "item_entry"]
