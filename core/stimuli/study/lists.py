"""Counterbalanced lists: which participant list sees which task, in which condition and view, when.

A *cell* is a (condition, view) pair. With ``design = "between"`` a participant sees one frame
only: the lists come in one group per frame, and a group's cells are (bare | that frame) x
view. With ``within`` there is one group whose cells are (bare + every frame) x view.

A group has ``L = R x C`` lists, one for each pair of a row ``r`` of a Williams square over the
tasks (``R`` rows: ``n`` for an even number of tasks, ``2n`` for an odd one) and a shift ``s``
of the ``C`` cells: list ``j`` shows the tasks in the order of row ``r = j mod R`` and puts task
``t`` in cell ``(t + s) mod C`` with ``s = j div R`` (a Latin square over the cells). So each
list holds every task once, and over the group each task falls in every cell equally often,
each task is at each position equally often, each task directly follows each other task
equally often, and each cell is at each position equally often: no condition or view is tied
to a place in the order. (Fewer lists cannot give the last balance when ``C`` is even, as it
is for every between design: with ``lcm(C, R)`` lists the shift moves with the row.) The
square's symbols are assigned to the tasks by a random permutation seeded with the study seed.

A study of several languages (a between-participants factor) gets the whole design once per
language, in the order of its ``languages``: the same lists, numbered on, whose rows name the
language's items (``<task>/<language>/<condition>``) and the language; their groups are
``<language>/<group>``.
"""

from __future__ import annotations

import random
from collections.abc import Sequence

from core.formats.stimulus_set import BARE, LIST_COLUMNS, ListRow, item_name, lists_csv

COLUMNS = LIST_COLUMNS


def williams(n: int) -> list[list[int]]:
    """A Williams (balanced Latin) square for ``n`` symbols: n rows when n is even, 2n when odd.

    Row i is the first row ``0, 1, n-1, 2, n-2, ...`` shifted by i (mod n); an odd n adds every
    row reversed, since one square alone cannot balance first-order carry-over then.
    """
    if n < 1:
        raise ValueError(f"a Williams square needs at least one symbol, got {n}")
    first, lo, hi = [0], 1, n - 1
    while len(first) < n:
        first.append(lo)
        lo += 1
        if len(first) < n:
            first.append(hi)
            hi -= 1
    rows = [[(s + i) % n for s in first] for i in range(n)]
    if n % 2:
        rows += [row[::-1] for row in rows]
    return rows


def seeded_williams(n: int, seed: int) -> list[list[int]]:
    """A Williams square whose symbols are relabelled by a permutation drawn from ``seed``."""
    labels = list(range(n))
    random.Random(f"williams-{seed}-{n}").shuffle(labels)
    return [[labels[s] for s in row] for row in williams(n)]


def cells(frames: Sequence[str], views: Sequence[str], design: str) -> dict[str, list[tuple[str, str]]]:
    """The groups of lists and each group's cells, (condition, view), in a fixed order."""
    groups: dict[str, tuple[str, ...]]
    if design == "within":
        groups = {"within": (BARE, *frames)}
    elif design == "between":
        groups = {f: (BARE, f) for f in frames}
    else:
        raise ValueError(f"unknown design {design!r}: between or within")
    # Interleaved so that neighbouring cells differ in condition: a list with fewer tasks than
    # cells then still mixes bare and explained items (k -> (k mod n, (k div n + k mod n) mod V)
    # is one-to-one: within one condition the view index runs through every view).
    n, v = len(next(iter(groups.values()))), len(views)
    return {g: [(conds[k % n], views[(k // n + k % n) % v]) for k in range(n * v)] for g, conds in groups.items()}


def language_groups(
    frames: Sequence[str], views: Sequence[str], design: str, languages: Sequence[str] = ("en",)
) -> dict[str, tuple[str, list[tuple[str, str]]]]:
    """Every group of lists with its language and cells: :func:`cells` once per language
    (a group ``<language>/<group>`` where there are several)."""
    groups = cells(frames, views, design)
    if len(languages) == 1:
        return {g: (languages[0], c) for g, c in groups.items()}
    return {f"{lang}/{g}": (lang, c) for lang in languages for g, c in groups.items()}


def make_lists(
    tasks: Sequence[str],
    frames: Sequence[str],
    views: Sequence[str],
    design: str,
    seed: int,
    languages: Sequence[str] = ("en",),
) -> list[ListRow]:
    """Every list's rows (see the module doc), lists numbered from 1 across the groups (and languages)."""
    if not tasks:
        raise ValueError("no tasks to put in lists")
    if not languages:
        raise ValueError("no languages to make lists in")
    order = seeded_williams(len(tasks), seed)
    rows: list[ListRow] = []
    list_id = 0
    several = len(languages) > 1
    for group, (language, group_cells) in language_groups(frames, views, design, languages).items():
        n_cells = len(group_cells)
        n_rows = len(order)
        for j in range(n_rows * n_cells):
            list_id += 1
            shift = j // n_rows
            for pos, t in enumerate(order[j % n_rows], 1):
                condition, view = group_cells[(t + shift) % n_cells]
                task = tasks[t]
                rows.append(
                    ListRow(
                        list_id=list_id,
                        position=pos,
                        task=task,
                        condition=condition,
                        view=view,
                        item=item_name(task, condition, language if several else None),
                        language=language,
                        group=group,
                    )
                )
    return rows


__all__ = [
    "COLUMNS", "ListRow", "cells", "language_groups", "lists_csv", "make_lists", "seeded_williams", "williams",
]  # fmt: skip
