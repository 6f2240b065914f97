"""The status bar: world, sim time, real-time factor, navigation, language backend, recording."""

from __future__ import annotations

from rich.text import Text
from textual.widgets import Static

from core.nav.status import IDLE


class StatusBar(Static):
    DEFAULT_CSS = """
    StatusBar { height: 1; background: $panel; color: $text; padding: 0 1; }
    """

    def show(
        self,
        *,
        world: str,
        t: float,
        rtf: float,
        nav: str,
        distance: float,
        eta: float,
        backend: str,
        recording: str | None,
        mode: str = "live",
    ) -> None:
        rec = (
            Text(f" ● REC {recording} ", style="bold white on red")
            if recording
            else Text(" not recording ", style="dim")
        )
        nav_text = nav if nav == IDLE else f"{nav} {distance:.2f} m, ETA {eta:.0f} s"
        if "(" in backend and "/" in backend:  # "embedded (/long/path/model.gguf)": the file name is enough
            name, _, model = backend.partition(" (")
            backend = f"{name} ({model.rstrip(')').rsplit('/', 1)[-1]})"
        self.update(
            Text.assemble(
                (f"{mode} ", "bold"),
                (f"{world} ", "bold cyan"),
                f"t={t:7.1f} s  ",
                f"RTF {rtf:4.2f}  ",
                ("nav ", "dim"),
                nav_text,
                "  ",
                ("llm ", "dim"),
                backend,
                "  ",
                rec,
            )
        )
