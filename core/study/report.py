"""``mentalist study report``: from a study database (web and lab alike) to report.md, report.json and plots.

The report answers the paper's question: does the frame of the robot's explanation change how
mentalistic people find its behaviour, beyond the bare video? It gives who took part (per list,
per condition, completion and exclusions, a balance check), per-cell descriptives of the slider
and of each Godspeed subscale, Cronbach's alpha per subscale, the mixed model of the slider
(:mod:`core.study.analysis`), plots (:mod:`core.study.report_plots`) and the free-text answers
per condition with their mentalistic-vocabulary counts (:mod:`core.study.vocabulary`).

A set of several languages (a between-participants factor): the counts say the participants per
language (each participant's is their list's), and the model of the slider is fitted again within
each language (``models_by_language``), the frame effect per language beside the pooled one; the
pooled model has no language term.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pandas as pd
from sqlalchemy.engine import make_url
from sqlalchemy.exc import ArgumentError

from core.errors import MentalistError
from core.formats.analysis import AnalysisSettings, load_analysis
from core.study import analysis, dataset, report_plots, vocabulary
from core.study.db import Database, DatabaseError, normalise_url, utcnow
from core.study.provenance import frozen_settings, provenance


class ReportError(MentalistError):
    """The database or the output folder cannot be used: one line saying which and why."""


def open_database(url: str) -> Database:
    """The study database at ``url``; a SQLite file that does not exist is an error, not a new database."""
    try:
        parsed = make_url(normalise_url(url))
    except (ArgumentError, ValueError):  # what make_url raises for a string that is no URL, or a bad port
        raise ReportError(f"{url!r}: not a database URL (e.g. sqlite:///study.db)") from None
    if parsed.get_backend_name() == "sqlite":
        path = parsed.database or ""
        if path in ("", ":memory:") or not Path(path).is_file():
            raise ReportError(f"the database {url}: no such database file; give the URL the study wrote to")
    try:
        return Database(url)
    except DatabaseError as exc:
        raise ReportError(str(exc)) from None


def _add_languages(db: Database, data: dataset.StudyData) -> list[str]:
    """Each participant's and rated item's language (their list's, as the server assigned it) as a
    ``language`` column; returns the study's languages in the set's order (["en"] for an older set)."""
    meta = db.meta()
    lists = json.loads(meta.get("list_languages", "{}"))
    languages = list(dict.fromkeys([*json.loads(meta.get("languages", "{}")), *lists.values()])) or ["en"]
    for frame in (data.participants, data.items):
        frame["language"] = [lists.get(str(lid), languages[0]) for lid in frame["list_id"]]
    return languages


def _per_language(data: dataset.StudyData, languages: list[str]) -> dict[str, Any]:
    """Participants per language (by status), and those analysed with their ratings."""
    p, a = data.participants, data.analysed
    return {
        lang: {
            "participants": int((p["language"] == lang).sum()),
            "by_status": {str(k): int(v) for k, v in p.loc[p["language"] == lang, "status"].value_counts().items()},
            "analysed": int(a.loc[a["language"] == lang, "participant"].nunique()),
            "ratings": int((a["language"] == lang).sum()),
        }
        for lang in languages
    }


def _models_by_language(
    data: dataset.StudyData, settings: AnalysisSettings, languages: list[str], mode: str | None
) -> dict[str, Any]:
    """The model of the slider within each language (the frame effect per language), on ``mode``'s data."""
    if len(languages) < 2 or mode is None:
        return {}
    a = data.analysed
    return {lang: analysis.fit_model(a[(a["language"] == lang) & (a["mode"] == mode)], settings) for lang in languages}


def _counts(data: dataset.StudyData) -> dict[str, Any]:
    p, items = data.participants, data.items
    analysed = data.analysed
    per_list: dict[str, dict[str, int]] = {}
    for (list_id, status), n in p.groupby(["list_id", "status"]).size().items():
        per_list.setdefault(str(list_id), {})[str(status)] = int(n)
    per_condition = {
        c: {
            "participants": int(analysed.loc[analysed["condition"] == c, "participant"].nunique()),
            "ratings": int((analysed["condition"] == c).sum()),
        }
        for c in analysis.condition_order(items["condition"])
    }
    completed = p[p["status"] == "completed"]
    return {
        "participants": len(p),
        "by_mode": {str(k): int(v) for k, v in p["mode"].value_counts().sort_index().items()},
        "by_status": {str(k): int(v) for k, v in p["status"].value_counts().sort_index().items()},
        "per_list": dict(sorted(per_list.items())),
        "per_condition": per_condition,
        "exclusions": {
            # finished participants who failed more attention checks than the settings allow
            "attention_failed": int(
                (completed["attention_failures"].fillna(0) > data.exclusions.max_attention_failures).sum()
            ),
            "videos_failed": int(items["video_failed"].sum()) if len(items) else 0,
            "settings": data.exclusions.model_dump(),
        },
        "analysed": {"participants": int(analysed["participant"].nunique()), "ratings": len(analysed)},
    }


def _balance(data: dataset.StudyData) -> dict[str, Any]:
    p = data.participants
    done = p[p["status"] == "completed"]
    out: dict[str, Any] = {}
    web = done[done["mode"] == "web"]
    if len(p[p["mode"] == "web"]):
        lists = sorted(p.loc[p["mode"] == "web", "list_id"].unique())
        out["lists"] = analysis.balance({k: int((web["list_id"] == k).sum()) for k in lists})
    if len(p[p["mode"] == "lab"]):
        lab = done[done["mode"] == "lab"]
        frames = {f: int((lab["list_id"] == f"lab:{f}").sum()) for f in ("intentional", "teleological", "mechanistic")}
        out["lab_frames"] = analysis.balance(frames)
    a = data.analysed
    out["cells"] = {f"{c} / {v}": int(n) for (c, v), n in a.groupby(["condition", "view"]).size().items()}
    return out


def _godspeed(data: dataset.StudyData) -> dict[str, Any]:
    a = data.analysed
    cells, alpha = [], {}
    for scale, measures in data.godspeed_items.items():
        cells += [{"measure": scale, **c} for c in analysis.cells(a, f"gs_{scale}")]
        m = dataset.item_matrix(data, scale)
        alpha[scale] = {"alpha": analysis.cronbach_alpha(m), "items": len(measures), "n": len(m)}
    return {"cells": cells, "alpha": alpha}


def _free_text(data: dataset.StudyData) -> dict[str, Any]:
    a = data.analysed
    out: dict[str, Any] = {}
    for cond in analysis.condition_order(a["condition"]):
        rows = a[(a["condition"] == cond) & a["why"].notna() & (a["why"].astype(str).str.strip() != "")]
        answers = [
            {"participant": r.participant, "mode": r.mode, "task": r.task, "view": r.view, "text": r.why,
             "counts": vocabulary.count(str(r.why))}
            for r in rows.itertuples()
        ]  # fmt: skip
        totals = {g: sum(x["counts"][g] for x in answers) for g in vocabulary.GROUPS}
        with_any = {g: sum(1 for x in answers if x["counts"][g]) for g in vocabulary.GROUPS}
        out[cond] = {"n": len(answers), "counts": totals, "answers_with": with_any, "answers": answers}
    return out


def _models(data: dataset.StudyData, settings: AnalysisSettings) -> tuple[dict[str, Any], dict[str, Any]]:
    a = data.analysed
    modes = ("web", "lab")
    by_mode = {m: analysis.fit_model(a[a["mode"] == m], settings) for m in modes if (a["mode"] == m).any()}
    if not by_mode:
        return {"error": "no analysed ratings", "terms": []}, {}
    # the settings' data first (web unless they say lab), the other mode's when it has none
    first = next(m for m in (settings.model.data, *modes) if m in by_mode)
    return by_mode[first] | {"data": first}, by_mode


def _clean(x: Any) -> Any:
    """JSON-safe: NaN and infinities become null, numpy scalars plain numbers."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, str):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def build_report(db: Database, analysis_file: Path | None = None) -> tuple[dict[str, Any], dataset.StudyData]:
    """Everything the report says, as one JSON-able dict (and the data it was computed from);
    ``analysis_file``: the analysis settings (alpha, equivalence bounds, model); if None, those the
    database's frozen design froze (``study freeze``), else the shipped ones."""
    settings, source = load_analysis(analysis_file), str(analysis_file or "studies/analysis.toml")
    if analysis_file is None and (frozen := frozen_settings(db)) is not None:
        settings, source = frozen  # a frozen design is analysed as it was frozen unless --analysis says otherwise
    data = dataset.load(db, exclusions=settings.exclusions)
    languages = _add_languages(db, data)
    model, models = _models(data, settings)
    counts = _counts(data) | {"languages": languages, "per_language": _per_language(data, languages)}
    report = {
        "database": make_url(db.url).render_as_string(hide_password=True),
        "generated_utc": utcnow().isoformat(timespec="seconds"),
        "provenance": provenance(db, settings),  # the set's sha256, whether the design was frozen (study freeze)
        "counts": counts,
        "balance": _balance(data),
        "analysis": {"file": source, **settings.model_dump()},
        "cells": analysis.cells(data.analysed),
        "godspeed": _godspeed(data),
        "model": model,
        "models": models,
        # a set of several languages: the model within each language (its frame effect), on the model's data
        "models_by_language": _models_by_language(data, settings, languages, model.get("data")),
        "free_text": _free_text(data),
    }
    return _clean(report), data


def write_report(db: Database, out: Path, analysis_file: Path | None = None) -> dict[str, Any]:
    """Write ``out``/report.md, report.json and the PNG plots; returns the report."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ReportError(f"the report folder {out}: cannot write there ({exc.strerror or exc})") from None
    report, data = build_report(db, analysis_file)
    report["plots"] = report_plots.write_plots(data.analysed, report["cells"], out)
    (out / "report.json").write_text(json.dumps(report, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    from core.study.report_md import render_markdown

    (out / "report.md").write_text(render_markdown(report), encoding="utf-8")
    return report


def summary(report: dict[str, Any]) -> list[str]:
    """A few lines for the terminal: who took part and the frame terms of the model."""
    c = report["counts"]
    lines = [
        f"participants: {c['participants']} ({', '.join(f'{k} {v}' for k, v in c['by_status'].items()) or 'none'}); "
        f"analysed: {c['analysed']['participants']} participants, {c['analysed']['ratings']} ratings",
    ]
    if len(c.get("per_language", {})) > 1:
        lines.append(
            "languages: "
            + ", ".join(f"{k} {v['participants']} ({v['analysed']} analysed)" for k, v in c["per_language"].items())
        )
    if "provenance" in report:
        pv = report["provenance"]
        lines.append(f"design: {pv['status']}" + "".join(f"; freeze {f['sha256']}" for f in pv["freezes"]))
    m = report["model"]
    if m.get("error"):
        lines.append(f"model: {m['error']}")
    else:
        lines.append(f"model ({m['kind']}, {m['data']}): {m['formula']}, reference {m['reference']['condition']}")
        level = f"{1 - m['alpha']:.0%}"
        sizes = {e["term"]: e for e in m["effect_sizes"]}
        tost = {e["term"]: e for e in m["equivalence"]["tests"]}
        if m["kind"] == "mixedlm":
            lines.append("  variances: " + ", ".join(f"{k} {v:.1f}" for k, v in m["variances"].items()))
        for t in analysis.frame_terms(m["terms"]):
            d, eq = sizes.get(t["term"]), tost[t["term"]]
            lines.append(
                f"  {t['term']:<28} {t['estimate']:+7.2f}  {level} CI [{t['ci_low']:+.2f}, {t['ci_high']:+.2f}]  "
                f"p = {t['p']:.3g}"
                + (f"  d = {d['d']:+.2f} [{d['ci_low']:+.2f}, {d['ci_high']:+.2f}]" if d else "")
                + f"  TOST p = {eq['p']:.3g} ({'equivalent' if eq['equivalent'] else 'not shown equivalent'})"
            )
    for lang, lm in report.get("models_by_language", {}).items():  # the frame effect within each language
        if lm.get("error"):
            lines.append(f"model within {lang}: {lm['error']}")
        for t in analysis.frame_terms(lm.get("terms", [])):
            estimate = "–" if t["estimate"] is None else f"{t['estimate']:+7.2f}"
            p = "–" if t["p"] is None else f"{t['p']:.3g}"
            lines.append(f"  within {lang}: {t['term']:<24} {estimate}  p = {p}")
    return lines


def frame_of(items: pd.DataFrame) -> list[str]:
    """The conditions present, in report order (for the plots and the markdown)."""
    return analysis.condition_order(items["condition"]) if len(items) else []
