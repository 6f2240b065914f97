"""report.md: the report as a document a researcher reads (the same figures as report.json)."""

from __future__ import annotations

from typing import Any


def _f(x: Any, digits: int = 2) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def _p(x: Any) -> str:
    if x is None:
        return "–"
    return "< .001" if x < 0.001 else f"{x:.3f}"


def _ci(c: dict[str, Any]) -> str:
    return f"[{_f(c['ci_low'])}, {_f(c['ci_high'])}]"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return [*out, ""]


def _cells(cells: list[dict[str, Any]], first: str | None = None) -> list[str]:
    header = ([first] if first else []) + ["condition", "view", "n", "mean", "sd", "95% CI"]
    rows = [
        ([c["measure"]] if first else [])
        + [c["condition"], c["view"], str(c["n"]), _f(c["mean"]), _f(c["sd"]), _ci(c)]
        for c in cells
    ]  # fmt: skip
    return _table(header, rows)


def _model(m: dict[str, Any]) -> list[str]:
    if m.get("error"):
        return [f"Not fitted: {m['error']}.", ""]
    level = f"{1 - m['alpha']:.0%}"
    out = [
        f"`{m['formula']}` ({m['kind']}; statsmodels: `{m['statsmodels_formula']}`), "
        f"{m['n_ratings']} ratings of {m['n_participants']} participants over {m['n_tasks']} tasks. "
        f"Reference condition: **{m['reference']['condition']}**; view {m['reference']['view']}.",
        "",
    ]
    v = m["variances"]
    if m["kind"] == "mixedlm":
        crossed = ", ".join(f"{k} {_f(x)}" for k, x in v.items() if k != "residual")
        out += [
            f"Crossed random intercepts `{m['random_effects']}` (REML; one group spanning all ratings, a "
            f"variance component per grouping): variances {crossed}, residual {_f(v['residual'])}; "
            f"converged: {'yes' if m['converged'] else 'no'}"
            + ("; singular (a variance estimated at 0)." if m["singular"] else "."),
            "",
        ]
    out += _table(
        ["term", "estimate", "SE", f"{level} CI", "p"],
        [[t["term"], _f(t["estimate"]), _f(t["se"]), f"[{_f(t['ci_low'])}, {_f(t['ci_high'])}]", _p(t["p"])]
         for t in m["terms"]],
    )  # fmt: skip
    if m["effect_sizes"]:
        sd = m["effect_sizes"][0]["sd_total"]
        out += [
            f"Standardised frame effects: d = estimate / {_f(sd)}, the SD of one rating (the square root of "
            f"the sum of the variances above); its {level} CI is the estimate's over the same SD.",
            "",
        ]
        out += _table(
            ["term", "d", f"{level} CI"],
            [[e["term"], _f(e["d"]), f"[{_f(e['ci_low'])}, {_f(e['ci_high'])}]"] for e in m["effect_sizes"]],
        )
    eq = m["equivalence"]
    if eq["tests"]:
        out += [
            f"Equivalence (TOST) against {eq['low']:+g} .. {eq['high']:+g} points, alpha {eq['alpha']:g}: a frame "
            f"effect is equivalent to none when both one-sided tests reject, i.e. its {eq['ci_level']:.0%} CI "
            "lies inside the bounds.",
            "",
        ]
        out += _table(
            ["term", "estimate", f"{eq['ci_level']:.0%} CI", "p (> low)", "p (< high)", "TOST p", "equivalent"],
            [[e["term"], _f(e["estimate"]), f"[{_f(e['ci_low'])}, {_f(e['ci_high'])}]", _p(e["p_lower"]),
              _p(e["p_upper"]), _p(e["p"]), "yes" if e["equivalent"] else "no"] for e in eq["tests"]],
        )  # fmt: skip
    if m.get("warnings"):
        out += ["Fitting warnings: " + "; ".join(m["warnings"]), ""]
    return out


def _one_line(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def render_markdown(r: dict[str, Any]) -> str:
    """The whole report as Markdown."""
    c = r["counts"]
    out = [
        "# Study report",
        "",
        f"Database `{r['database']}`, generated {r['generated_utc']} UTC.",
        "Slider (InStance-Test style): 0 = mechanistic, 100 = mentalistic. "
        "Analysed: completed participants who passed the attention checks, items whose video played.",
        "",
        "## Participants",
        "",
        f"{c['participants']} participants ("
        + ", ".join(f"{k}: {v}" for k, v in c["by_mode"].items())
        + "); status: "
        + (", ".join(f"{k} {v}" for k, v in c["by_status"].items()) or "none")
        + f". Excluded: {c['exclusions']['attention_failed']} failed more than "
        f"{c['exclusions']['settings']['max_attention_failures']} attention check(s), "
        f"{c['exclusions']['videos_failed']} items with a video that did not play"
        + (" (left out)" if c["exclusions"]["settings"]["failed_videos"] else " (kept)")
        + ("" if c["exclusions"]["settings"]["completed_only"] else "; unfinished participants kept")
        + ". "
        f"Analysed: {c['analysed']['participants']} participants, {c['analysed']['ratings']} ratings.",
        "",
    ]
    statuses = sorted({s for v in c["per_list"].values() for s in v})
    out += _table(["list", *statuses], [[k, *(str(v.get(s, 0)) for s in statuses)] for k, v in c["per_list"].items()])
    out += _table(
        ["condition", "participants", "ratings"],
        [[k, str(v["participants"]), str(v["ratings"])] for k, v in c["per_condition"].items()],
    )
    if len(c.get("per_language", {})) > 1:  # a language factor: each participant's is their list's
        out += _table(
            ["language", "participants", "completed", "analysed", "ratings"],
            [[k, str(v["participants"]), str(v["by_status"].get("completed", 0)), str(v["analysed"]),
              str(v["ratings"])] for k, v in c["per_language"].items()],
        )  # fmt: skip
    out += ["### Balance", ""]
    for name, label in (("lists", "Completed sessions per list"), ("lab_frames", "Lab participants per frame")):
        b = r["balance"].get(name)
        if b:
            counts = ", ".join(f"{k} {v}" for k, v in b["counts"].items())
            verdict = "balanced" if b["balanced"] else f"unbalanced (spread {b['spread']})"
            out += [f"{label}: {counts}: {verdict}; chi-square against equal fill p = {_p(b['p'])}.", ""]
    out += ["Analysed ratings per cell: " + ", ".join(f"{k} {v}" for k, v in r["balance"]["cells"].items()), ""]
    out += ["## The slider per cell", "", *_cells(r["cells"])]
    out += ["CIs are per rating (t-based) and ignore clustering within participants; the model below does not.", ""]
    a = r["analysis"]
    out += [
        "## The mixed model of the slider",
        "",
        f"Analysis settings `{a['file']}`: alpha {a['tests']['alpha']:g}, equivalence bounds "
        f"{a['equivalence']['low']:+g} .. {a['equivalence']['high']:+g} points.",
        "",
        *_model(r["model"]),
    ]
    for mode, m in r["models"].items():
        if len(r["models"]) > 1:
            out += [f"### {mode} data alone", "", *_model(m)]
    for lang, m in r.get("models_by_language", {}).items():
        # the pooled model above has no language term; each language's frame effect is its own model's
        out += [f"### The frame effect in {lang}", "", f"The same model on the {lang} participants alone.", ""]
        out += _model(m)
    g = r["godspeed"]
    out += ["## Godspeed subscales", "", "Cronbach's alpha per subscale:", ""]
    out += _table(
        ["subscale", "items", "answers", "alpha"],
        [[k, str(v["items"]), str(v["n"]), _f(v["alpha"])] for k, v in g["alpha"].items()],
    )
    out += _cells(g["cells"], first="subscale")
    out += ["## Plots", ""] + [f"![{p}]({p})" for p in r.get("plots", [])] + [""]
    out += [
        "## Free text: why did the robot do that?",
        "",
        "Counts of the frames' lexicons (`prompts/frames.toml`): mental (the intentional stance), "
        "purpose (the design stance), operational (the physical stance). For coding; verbatim texts in report.json.",
        "",
    ]
    for cond, ft in r["free_text"].items():
        totals = ", ".join(f"{k} {v} (in {ft['answers_with'][k]} answers)" for k, v in ft["counts"].items())
        out += [f"### {cond} ({ft['n']} answers): {totals}", ""]
        out += [
            f"- {a['participant'][:8]} {a['task']} / {a['view']}: {_one_line(a['text'])} "
            f"*(mental {a['counts']['mental']}, purpose {a['counts']['purpose']}, "
            f"operational {a['counts']['operational']})*"
            for a in ft["answers"]
        ] + [""]
    if "provenance" in r:  # where the data came from: the set's sha256, a frozen design's hashes
        from core.study.provenance import markdown as provenance_markdown

        out += provenance_markdown(r["provenance"])
    return "\n".join(out)
