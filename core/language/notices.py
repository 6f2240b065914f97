"""Notices for the session: what went wrong with a model (and when it recovered), once per change."""

from __future__ import annotations

import threading


class Notices:
    """Human-readable notices for the session, thread-safe, one per change of state.

    A failing server would otherwise say "server down" on every call: a
    failure is reported once per key until a success on that key, which is
    reported too ("answering again").
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._items: list[str] = []
        self._failing: set[str] = set()

    def add(self, message: str) -> None:
        """Queue a notice."""
        with self._lock:
            self._items.append(message)

    def failure(self, key: str, message: str) -> None:
        """Queue ``message`` unless ``key`` is already failing."""
        with self._lock:
            if key not in self._failing:
                self._failing.add(key)
                self._items.append(message)

    def success(self, key: str, message: str) -> None:
        """Queue ``message`` if ``key`` was failing (it recovered)."""
        with self._lock:
            if key in self._failing:
                self._failing.discard(key)
                self._items.append(message)

    def pop(self) -> list[str]:
        """The notices since the last call, oldest first."""
        with self._lock:
            items, self._items = self._items, []
        return items
