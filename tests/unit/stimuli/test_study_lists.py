"""Counterbalancing: Latin-square cells and Williams-square orders, balanced as the design says."""

from __future__ import annotations

from collections import Counter
from itertools import pairwise

from hypothesis import given, settings
from hypothesis import strategies as st

from core.stimuli.study.lists import COLUMNS, cells, lists_csv, make_lists, seeded_williams, williams

FRAMES = ("intentional", "teleological", "mechanistic")


def _groups(rows):
    by_list: dict[int, list] = {}
    for r in rows:
        by_list.setdefault(r.list_id, []).append(r)
    groups: dict[str, list[list]] = {}
    for lst in by_list.values():
        groups.setdefault(lst[0].group, []).append(sorted(lst, key=lambda r: r.position))
    return groups


@given(st.integers(1, 9), st.integers(0, 2**31 - 1))
def test_williams_square_balances_positions_and_carry_over(n: int, seed: int) -> None:
    rows = seeded_williams(n, seed)
    assert len(rows) == (n if n % 2 == 0 else 2 * n)
    assert all(sorted(row) == list(range(n)) for row in rows)  # each a permutation
    per_position = Counter((p, s) for row in rows for p, s in enumerate(row))
    assert len(per_position) == n * n and len(set(per_position.values())) == 1
    follows = Counter(pair for row in rows for pair in pairwise(row))
    if n > 1:  # every ordered pair of different tasks is adjacent, equally often
        assert len(follows) == n * (n - 1) and len(set(follows.values())) == 1


def test_williams_square_of_four_is_the_textbook_one_and_seeds_relabel_it() -> None:
    assert williams(4) == [[0, 1, 3, 2], [1, 2, 0, 3], [2, 3, 1, 0], [3, 0, 2, 1]]
    assert seeded_williams(4, 1) == seeded_williams(4, 1)
    assert len({tuple(map(tuple, seeded_williams(6, s))) for s in range(8)}) > 1


@settings(max_examples=150, deadline=None)
@given(
    st.integers(1, 7),
    st.lists(st.sampled_from(FRAMES), min_size=1, max_size=3, unique=True),
    st.sampled_from([("plan",), ("front",), ("plan", "front")]),
    st.sampled_from(["between", "within"]),
    st.integers(0, 1000),
)
def test_lists_are_balanced(n_tasks: int, frames: list[str], views: tuple, design: str, seed: int) -> None:
    tasks = [f"t{i}" for i in range(n_tasks)]
    rows = make_lists(tasks, frames, views, design, seed)
    groups = _groups(rows)
    group_cells = cells(frames, views, design)
    assert set(groups) == ({"within"} if design == "within" else set(frames))
    for group, lists in groups.items():
        my_cells = group_cells[group]
        if design == "between":  # one frame per list group: bare or that frame, nothing else
            assert {c for c, _ in my_cells} == {"bare", group}
        else:
            assert {c for c, _ in my_cells} == {"bare", *frames}
        for lst in lists:
            assert sorted(r.task for r in lst) == sorted(tasks)  # each task exactly once
            assert [r.position for r in lst] == list(range(1, n_tasks + 1))
            assert all((r.condition, r.view) in my_cells and r.item == f"{r.task}/{r.condition}" for r in lst)
        cell_counts = Counter((r.task, r.condition, r.view) for lst in lists for r in lst)
        assert len(cell_counts) == n_tasks * len(my_cells)  # every task in every cell...
        assert len(set(cell_counts.values())) == 1  # ...equally often
        at = Counter((r.task, r.position) for lst in lists for r in lst)
        assert len(at) == n_tasks * n_tasks and len(set(at.values())) == 1
        # no condition or view tied to a place in the order: each cell at each position equally often
        placed = Counter((r.condition, r.view, r.position) for lst in lists for r in lst)
        assert len(placed) == len(my_cells) * n_tasks and len(set(placed.values())) == 1
        follows = Counter((a.task, b.task) for lst in lists for a, b in pairwise(lst))
        if n_tasks > 1:
            assert len(follows) == n_tasks * (n_tasks - 1) and len(set(follows.values())) == 1
    assert sorted({r.list_id for r in rows}) == list(range(1, len({r.list_id for r in rows}) + 1))


def test_paper_design_between_gives_sixteen_lists_per_frame_each_with_all_four_cells() -> None:
    rows = make_lists(["a", "b", "c", "d"], FRAMES, ("plan", "front"), "between", 0)
    groups = _groups(rows)
    assert {g: len(v) for g, v in groups.items()} == dict.fromkeys(FRAMES, 16)  # 4 task orders x 4 cell shifts
    for frame, lists in groups.items():
        for lst in lists:  # with as many tasks as cells, a list holds one of each
            assert sorted((r.condition, r.view) for r in lst) == sorted(
                cells(FRAMES, ("plan", "front"), "between")[frame]
            )
    assert make_lists(["a", "b", "c", "d"], FRAMES, ("plan", "front"), "between", 0) == rows  # seeded
    assert make_lists(["a", "b", "c", "d"], FRAMES, ("plan", "front"), "between", 1) != rows


def test_fewer_tasks_than_cells_still_mix_bare_and_explained() -> None:
    rows = make_lists(["a", "b"], ["intentional"], ("plan", "front"), "between", 0)
    for lst in _groups(rows)["intentional"]:
        assert {r.condition for r in lst} == {"bare", "intentional"}


def test_csv_has_the_columns_and_one_line_per_row() -> None:
    rows = make_lists(["a", "b", "c"], ["mechanistic"], ("plan",), "within", 5)
    text = lists_csv(rows).splitlines()
    assert text[0] == ",".join(COLUMNS) == "list_id,position,task,condition,view,item,language"
    assert len(text) == len(rows) + 1
    assert text[1].split(",")[:2] == ["1", "1"]
