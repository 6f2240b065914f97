"""``index.html``: the whole set on one page, for the researcher (not for participants).

Every item's videos as ``<video>``, each framed item with its frame's subtitles as a
``<track>``, the bare item beside them, and the lists as tables. Nothing is loaded from
another host: the page's style is inline and every path is relative to the build folder, so
the page works from any static server (a browser refuses ``<track>`` files over ``file://``).
"""

from __future__ import annotations

from collections.abc import Sequence
from html import escape

from core.formats.stimulus_set import LIST_COLUMNS, LISTS, MANIFEST, TRAJECTORY, ItemEntry, ListRow, MatchTable
from core.stimuli.study.design import Study

STYLE = """
body { font: 14px/1.4 system-ui, sans-serif; margin: 1.5em; color: #222; }
h2 { margin-top: 2em; border-bottom: 1px solid #ccc; }
.row { display: flex; flex-wrap: wrap; gap: 1em; margin: 0.5em 0 1.5em; }
figure { margin: 0; } figcaption { font-size: 12px; color: #555; }
video { width: 320px; background: #000; }
table { border-collapse: collapse; margin: 0.5em 1.5em 1.5em 0; display: inline-table; vertical-align: top; }
td, th { border: 1px solid #ccc; padding: 2px 6px; font-size: 12px; }
"""


def _condition(item: ItemEntry) -> str:
    """The item's condition, with its language in a set of several (its name is then <task>/<language>/<condition>)."""
    return f"{item.condition} ({item.language})" if item.item.count("/") == 2 else item.condition


def _video(item: ItemEntry, view: str) -> str:
    entry = item.views[view]
    track = ""
    if entry.subtitles_vtt is not None:
        label, src = escape(_condition(item)), escape(entry.subtitles_vtt)
        lang = escape(item.language)  # the words' language; the page around them is the researcher's (en)
        track = f'\n    <track kind="subtitles" srclang="{lang}" label="{label}" src="{src}" default>'
    return (
        f'<figure><video controls muted preload="metadata" data-item="{escape(item.item)}" '
        f'data-view="{escape(view)}" src="{escape(entry.video)}">{track}\n  </video>'
        f"<figcaption>{escape(_condition(item))} · {escape(view)} view · {item.duration:.1f} s</figcaption>"
        "</figure>"
    )


def _match_table(m: MatchTable) -> list[str]:
    """The frames side by side, per item and for the set: words, characters, numbers, facts per robot
    line, and its reading time against its time on screen; then where they are not matched."""
    cols = ("lines", "words", "chars", "numbers", "facts", "reading_s", "shown_s")
    head = "<tr><th>item</th><th>frame</th>" + "".join(f"<th>{c}</th>" for c in cols) + "</tr>"
    out = [
        "<h2>Matching</h2>",
        f"<p>means per robot line; reading time at {m.reading_wpm:.0f} words per minute; "
        f"matching = {escape(m.mode)}</p>",
        f'<table class="matching">{head}',
    ]
    for name, it in [*m.items.items(), ("the set", m.overall)]:
        for frame, f in it.frames.items():
            cells = "".join(f"<td>{'–' if getattr(f, c) is None else getattr(f, c)}</td>" for c in cols)
            out.append(f"<tr><td>{escape(name)}</td><td>{escape(frame)}</td>{cells}</tr>")
        out.append(
            f'<tr><td colspan="{len(cols) + 2}">{escape(name)}: length ratio {it.ratio:.2f}, target named alike '
            f"in {100 * it.target_agreement:.0f}% of {it.aligned} aligned lines</td></tr>"
        )
    out.append("</table>")
    if m.problems:
        out.append("<ul>" + "".join(f"<li>{escape(p)}</li>" for p in m.problems) + "</ul>")
    return out


def index_html(
    study: Study, items: Sequence[ItemEntry], rows: Sequence[ListRow], matching: MatchTable | None = None
) -> str:
    """The preview page of a build (see the module doc); with ``matching``, the frames' match table."""
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{escape(study.name)}: stimuli</title><style>{STYLE}</style></head><body>",
        f"<h1>{escape(study.name)}</h1>",
        f"<p>{len(study.tasks)} tasks · frames: {escape(', '.join(study.frames))} · views: "
        f"{escape(', '.join(study.views))} · design: {escape(study.design)} · narrator: {escape(study.llm)} · "
        f'{study.fps} fps, {study.size[0]}x{study.size[1]} · <a href="{LISTS}">{LISTS}</a> · '
        f'<a href="{MANIFEST}">{MANIFEST}</a></p>',
    ]
    for task in study.tasks:
        tid = escape(task.id)
        out.append(f'<h2 id="task-{tid}">{tid} <small>({escape(task.scenario.world)})</small></h2>')
        mine = [i for i in items if i.task == task.id]
        for view in study.views:
            out.append('<div class="row">')
            out.extend(_video(item, view) for item in mine)
            out.append("</div>")
        out.append(f'<p><img src="{tid}/{TRAJECTORY}" alt="trajectory of {tid}" width="320"></p>')
    if matching is not None:
        out.extend(_match_table(matching))
    out.append("<h2>Lists</h2>")
    by_list: dict[int, list[ListRow]] = {}
    for row in rows:
        by_list.setdefault(row.list_id, []).append(row)
    for list_id, mine in by_list.items():
        caption = f"list {list_id} ({escape(mine[0].group)})"
        out.append(f'<table class="list" data-list="{list_id}"><caption>{caption}</caption>')
        out.append("<tr>" + "".join(f"<th>{c}</th>" for c in LIST_COLUMNS) + "</tr>")
        for r in mine:
            cols = [getattr(r, c) for c in LIST_COLUMNS]
            out.append("<tr>" + "".join(f"<td>{escape(str(c))}</td>" for c in cols) + "</tr>")
        out.append("</table>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"


__all__ = ["index_html"]
