"""Live belief, desire and intention tables."""

from __future__ import annotations

from textual.app import ComposeResult
from textual.containers import Vertical
from textual.widgets import DataTable, Label

from core.agent.bdi import Belief, Desire, Intention


class BDITables(Vertical):
    """Three tables: B (category, content, confidence, source), D, I."""

    DEFAULT_CSS = """
    BDITables { height: 1fr; border: round $secondary; }
    BDITables > Label { color: $secondary; text-style: bold; }
    BDITables DataTable { height: auto; max-height: 12; }
    BDITables #beliefs { max-height: 16; }
    """

    def compose(self) -> ComposeResult:
        yield Label("Beliefs")
        yield DataTable(id="beliefs", show_cursor=False, zebra_stripes=True)
        yield Label("Desires")
        yield DataTable(id="desires", show_cursor=False)
        yield Label("Intentions")
        yield DataTable(id="intentions", show_cursor=False)

    def on_mount(self) -> None:
        self.border_title = "BDI"
        self.query_one("#beliefs", DataTable).add_columns("category", "content", "conf.", "source")
        self.query_one("#desires", DataTable).add_columns("name", "desired state", "priority", "origin")
        self.query_one("#intentions", DataTable).add_columns("action", "parameters", "status")
        self._last: tuple = ()

    def show(self, beliefs: tuple[Belief, ...], desires: tuple[Desire, ...], intention: Intention | None) -> None:
        """Replace the rows, once per call (a batch: DataTable re-renders on every change)."""
        rows_b = [
            (b.category, _short(b.describe(), 60), f"{b.confidence:.2f}", b.source)
            for b in beliefs
            if b.category != "locations"
        ]
        n_locations = sum(1 for b in beliefs if b.category == "locations")
        if n_locations:
            rows_b.append(("locations", f"{n_locations} known places", "1.00", "configuration"))
        rows_d = [(d.name, d.desired_state, str(d.priority), d.origin) for d in desires]
        rows_i = (
            [
                (
                    intention.action,
                    _short(", ".join(f"{k}={_v(v)}" for k, v in intention.parameters.items()), 50),
                    intention.status,
                )
            ]
            if intention
            else []
        )
        key = (tuple(rows_b), tuple(rows_d), tuple(rows_i))
        if key == self._last:
            return
        self._last = key
        for table_id, rows in (("#beliefs", rows_b), ("#desires", rows_d), ("#intentions", rows_i)):
            table = self.query_one(table_id, DataTable)
            table.clear()
            table.add_rows(rows)

    def show_recorded(self, beliefs: list[dict], desires: list[dict], intention: dict | None) -> None:
        """The same tables from a recording's dictionaries."""
        self.show(
            tuple(Belief(**b) for b in beliefs),
            tuple(Desire(**d) for d in desires),
            Intention(**intention) if intention else None,
        )

    def table_rows(self, table_id: str) -> list[tuple[str, ...]]:
        table = self.query_one(f"#{table_id}", DataTable)
        return [tuple(str(c) for c in table.get_row_at(i)) for i in range(table.row_count)]


def _v(v: object) -> str:
    return f"{v:.2f}" if isinstance(v, float) else str(v)


def _short(s: str, n: int) -> str:
    return s if len(s) <= n else s[: n - 1] + "…"
