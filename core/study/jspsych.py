"""A built stimulus set as a standalone jsPsych 8 experiment, and as a JATOS study archive.

:func:`write_experiment` takes the set (through :func:`core.study.stimulus_set.load_stimulus_set`),
the instruments and two folders — the experiment's template (``web/jspsych``: the page, the
timeline, the item plugin) and the jsPsych runtime installed at set-up time (``make jspsych``:
``.venv/jspsych/node_modules``) — and writes a folder any static host serves: nothing in it
loads from another host. What the study server decides per participant is decided here ahead of
time: each list's items in order, and ``layouts`` seeds, each with its attention positions and
every position's layout as :meth:`Instruments.layout` draws it, so the importer
(:mod:`core.study.jspsych_import`) rebuilds from the seed exactly what was shown. The media are
copied under opaque names (their sha256), so no URL names a frame, a view or a condition.

The experiment speaks each list's language: the page's own words (buttons, labels, what a screen
reader says) are the caller's catalogues (``web/locales/<code>.toml``'s ``[ui]``, passed in: the
core reads no web file), the texts and measures the instruments of that language
(:func:`core.study.instruments.load_for_language`); ``study.js`` holds them per language and the
scripts hold no words of their own.
"""

from __future__ import annotations

import hashlib
import json
import secrets
import shutil
import uuid
import zipfile
from pathlib import Path
from typing import Any

from core.errors import MentalistError
from core.study.instruments import Instruments, load_for_language
from core.study.stimulus_set import StimulusSet

FORMAT = "mentalist-jspsych/2"  # 2: texts, measures and layouts per language
STUDY_JS = "study.js"  # window.MENTALIST_STUDY: what experiment.js runs
TEMPLATE_FILES = ("index.html", "experiment.js", "plugin-mentalist-item.js", "style.css")
PAGE_STYLE = "../static/study.css"  # the study server's page style (web/static/), beside the template: one look
# The runtime's files, from node_modules, and where the experiment keeps them.
RUNTIME_FILES = {
    "jspsych/dist/index.browser.min.js": "lib/jspsych.js",
    "jspsych/css/jspsych.css": "lib/jspsych.css",
    "@jspsych/plugin-html-button-response/dist/index.browser.min.js": "lib/plugin-html-button-response.js",
}
CSP = (
    '<meta http-equiv="Content-Security-Policy" content="default-src \'self\'; '
    "style-src 'self' 'unsafe-inline'; img-src 'self' data:\">"
)
JATOS_SCRIPT = '<script src="jatos.js"></script>'


class JsPsychError(MentalistError):
    """The experiment cannot be written: the runtime or the template is missing, or the set does not fit."""


def _strip_source_map(text: str) -> str:
    # The browser bundles name their source map on unpkg: a devtools fetch from another host. Drop it.
    return "\n".join(line for line in text.splitlines() if not line.startswith("//# sourceMappingURL="))


def runtime_versions(runtime: Path) -> dict[str, str]:
    """The installed jsPsych packages' versions (what the experiment ships)."""
    names = {rel.split("/dist/")[0].split("/css/")[0] for rel in RUNTIME_FILES}
    out: dict[str, str] = {}
    for name in sorted(names):
        meta = runtime / name / "package.json"
        if not meta.is_file():
            raise JsPsychError(f"{meta}: missing; install jsPsych with `make jspsych` (npm, pinned in the Makefile)")
        out[name] = json.loads(meta.read_text(encoding="utf-8"))["version"]
    return out


def layouts(ins: Instruments, n_items: int, count: int) -> list[dict[str, Any]]:
    """``count`` seeds for a list of ``n_items``, each with its attention positions and each position's layout."""
    out = []
    for _ in range(count):
        seed = secrets.randbits(52)  # a JavaScript number holds it exactly
        attention = ins.attention_positions(seed, n_items)
        shown = [ins.layout(seed, index, attention) for index in range(n_items)]
        items = [{"side": lay["side"], "rows": lay["rows"]} for lay in shown]
        out.append({"seed": seed, "attention": attention, "items": items})
    return out


def list_languages(sset: StimulusSet) -> dict[str, str]:
    """Each list's language (its items', lists.csv's ``language``): a set of several languages has lists of each."""
    return {list_id: sset.list_language(list_id) for list_id in sset.list_ids}


def set_instruments(sset: StimulusSet, ins: Instruments) -> dict[str, Instruments]:
    """The instruments of each language of the set's lists (``ins``, or its file of that language beside it)."""
    return {lang: load_for_language(ins, lang) for lang in sset.languages if lang in list_languages(sset).values()}


def _language(ins: Instruments, ui: dict[str, str], lengths: list[int], count: int) -> dict[str, Any]:
    """One language's part of ``study.js``: the page's words, the texts and measures, the layouts."""
    return {
        "ui": ui,
        "instruments_sha256": hashlib.sha256(ins.source.read_bytes()).hexdigest(),
        "pages": ins.pages,
        "ist": {k: ins.ist[k] for k in ("prompt", "min", "max", "start")},
        "godspeed": {"prompt": ins.godspeed_prompt, "points": ins.points},
        "why": {"prompt": ins.why_prompt, "max_chars": ins.why_max_chars},
        "layouts": {str(n): layouts(ins, n, count) for n in lengths},
    }


def experiment_study(
    sset: StimulusSet, ins: Instruments, ui: dict[str, dict[str, str]], media: dict[str, str], count: int
) -> dict[str, Any]:
    """What ``study.js`` holds: per language its words (``ui``: the catalogue of each language, as
    ``web/locales`` has it), texts, measures and layouts; the lists (media by their opaque names)."""
    languages = list_languages(sset)
    by_language = set_instruments(sset, ins)
    missing = sorted(set(by_language) - set(ui))
    if missing:
        raise JsPsychError(f"no page texts given for {', '.join(missing)}: the set's lists are in that language")
    lists: dict[str, list[dict[str, Any]]] = {}
    for list_id, items in sset.lists.items():
        rows = []
        lang_ins = by_language[languages[list_id]]
        for index, it in enumerate(items):
            own = sset.ist_sentences(it.task, languages[list_id])
            ment, mech = (
                (own.mentalistic, own.mechanistic)
                if own
                else (lang_ins.ist["mentalistic"], lang_ins.ist["mechanistic"])
            )
            rows.append(
                it.to_dict()
                | {
                    "index": index,
                    "video": media[it.video],
                    "subtitles": media[it.subtitles] if it.subtitles else None,
                    "ist_mentalistic": ment,
                    "ist_mechanistic": mech,
                }
            )
        lists[list_id] = rows
    done = sset.manifest.study.completion
    out_languages = {}
    for lang, lang_ins in by_language.items():
        lengths = sorted({len(sset.lists[lid]) for lid, ll in languages.items() if ll == lang})
        out_languages[lang] = _language(lang_ins, ui[lang], lengths, count)
    return {
        "format": FORMAT,
        "set_sha256": sset.set_sha256,
        "language": sset.languages[0],  # the page's before a list is assigned (the set's first, as the server)
        "languages": out_languages,
        "list_languages": languages,
        "completion": done.model_dump(),
        "list_ids": sset.list_ids,
        "lists": lists,
    }


def _copy_media(sset: StimulusSet, out: Path) -> dict[str, str]:
    """Each video and subtitle file the lists name, copied to ``media/<sha256>.<ext>``: {set path: new path}."""
    names: dict[str, str] = {}
    (out / "media").mkdir(parents=True, exist_ok=True)
    for items in sset.lists.values():
        for it in items:
            for rel in (it.video, it.subtitles):
                if rel and rel not in names:
                    name = f"media/{sset.files[rel][:20]}{Path(rel).suffix}"
                    shutil.copyfile(sset.path(rel), out / name)
                    names[rel] = name
    return names


def _page(template: Path, lang: str, title: str, jatos: bool) -> str:
    html = (template / "index.html").read_text(encoding="utf-8")
    esc = title.replace("&", "&amp;").replace("<", "&lt;")
    return (
        html.replace("{{LANG}}", lang)
        .replace("{{TITLE}}", esc)
        .replace("{{CSP}}", "" if jatos else CSP)  # JATOS serves the page with its own headers and channels
        .replace("{{JATOS}}", JATOS_SCRIPT if jatos else "")
    )


def write_experiment(
    sset: StimulusSet,
    ins: Instruments,
    out: Path,
    *,
    ui: dict[str, dict[str, str]],
    template: Path,
    runtime: Path,
    count: int = 64,
    jatos: bool = False,
) -> dict[str, Any]:
    """Write the experiment into ``out`` (and ``out/<study>.jzip`` with ``jatos``); returns a summary.

    ``ui``: the page's words of each language of the set (``{code: catalogue}``); ``ins``: the
    instruments, whose file of each list's language (beside it) gives that list's texts and measures."""
    versions = runtime_versions(runtime)
    for name in (*TEMPLATE_FILES, PAGE_STYLE):
        if not (template / name).is_file():
            raise JsPsychError(f"{template / name}: missing; the experiment's template is web/jspsych/")
    if out.exists() and any(out.iterdir()) and not (out / STUDY_JS).is_file():
        raise JsPsychError(f"{out}: a folder that holds something else; give an empty or new folder")
    out.mkdir(parents=True, exist_ok=True)
    media = _copy_media(sset, out)
    (out / "lib").mkdir(exist_ok=True)
    for src, dst in RUNTIME_FILES.items():
        text = (runtime / src).read_text(encoding="utf-8")
        (out / dst).write_text(_strip_source_map(text), encoding="utf-8")
    for name in TEMPLATE_FILES[1:]:
        shutil.copyfile(template / name, out / name)
    shutil.copyfile(template / PAGE_STYLE, out / "study.css")
    study = experiment_study(sset, ins, ui, media, count)
    study_js = "window.MENTALIST_STUDY = " + json.dumps(study, ensure_ascii=False, separators=(",", ":")) + ";\n"
    (out / STUDY_JS).write_text(study_js, encoding="utf-8")
    lang = study["language"] if study["language"] in study["languages"] else next(iter(study["languages"]))
    title = study["languages"][lang]["pages"]["title"]
    (out / "index.html").write_text(_page(template, lang, title, jatos=False), encoding="utf-8")
    summary: dict[str, Any] = {
        "out": str(out),
        "lists": len(sset.lists),
        "media": len(media),
        "layouts": count,
        "jspsych": versions,
        "set_sha256": sset.set_sha256,
        "languages": sorted(study["languages"]),
    }
    if jatos:
        summary["jatos"] = str(write_jatos(out, sset, _page(template, lang, title, jatos=True)))
    return summary


def write_jatos(out: Path, sset: StimulusSet, page: str) -> Path:
    """A JATOS study archive beside the experiment: a zip of the study's ``.jas`` (JSON) and its assets folder.

    The assets are the experiment's files under ``<dirName>/``, the page loading ``jatos.js`` (which
    JATOS serves beside it); one component, ``index.html``, and one default batch.
    """
    dir_name = f"mentalist_{sset.name}_{sset.set_sha256[:8]}"
    # The same set gives the same study UUID: re-importing it into JATOS updates the study.
    study_uuid = str(uuid.uuid5(uuid.NAMESPACE_URL, f"mentalist:{sset.set_sha256}"))
    jas = {
        "version": "3",
        "data": {
            "uuid": study_uuid,
            "title": f"{sset.name} (mentalist)",
            "description": "Rating study of a mentalist stimulus set (mentalist stimuli jspsych --jatos)",
            "groupStudy": False,
            "linearStudy": False,
            "allowPreview": False,
            "dirName": dir_name,
            "comments": f"stimulus set manifest sha256 {sset.set_sha256}",
            "jsonData": None,
            "endRedirectUrl": "",
            "componentList": [
                {
                    "uuid": str(uuid.uuid5(uuid.NAMESPACE_URL, f"mentalist:{sset.set_sha256}:index")),
                    "title": "study",
                    "htmlFilePath": "index.html",
                    "reloadable": False,
                    "active": True,
                    "comments": "",
                    "jsonData": None,
                }
            ],
            "batchList": [
                {
                    "uuid": str(uuid.uuid5(uuid.NAMESPACE_URL, f"mentalist:{sset.set_sha256}:batch")),
                    "title": "Default",
                    "active": True,
                    "maxActiveMembers": None,
                    "maxTotalMembers": None,
                    "maxTotalWorkers": None,
                    "allowedWorkerTypes": [
                        "Jatos",
                        "PersonalSingle",
                        "PersonalMultiple",
                        "GeneralSingle",
                        "GeneralMultiple",
                    ],
                    "comments": None,
                    "jsonData": None,
                }
            ],
        },
    }
    archive = out / f"{dir_name}.jzip"
    files = sorted(p for p in out.rglob("*") if p.is_file() and p.suffix != ".jzip")
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr(f"{dir_name}.jas", json.dumps(jas, indent=2))
        for path in files:
            rel = path.relative_to(out).as_posix()
            if rel == "index.html":
                z.writestr(f"{dir_name}/index.html", page)
            else:
                z.write(path, f"{dir_name}/{rel}")
    return archive


__all__ = [
    "JsPsychError",
    "experiment_study",
    "layouts",
    "list_languages",
    "runtime_versions",
    "set_instruments",
    "write_experiment",
]
