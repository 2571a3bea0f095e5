"""The trial event log (``events.jsonl``): one fsync'd line per event, ``{"t": s, "event": name, ...}``.

``t`` is the robot clock's time (simulated seconds in the simulator); ``wall`` is wall-clock Unix
time, so the log can be lined up with outside records.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from flamectl.io.atomic import JsonlAppender, read_jsonl


class EventLog:
    """Thread-safe append-only event log. ``path=None`` keeps events in memory only."""

    def __init__(self, path: Path | None, now: Callable[[], float]) -> None:
        self.path = Path(path) if path is not None else None
        self._now = now
        self._lock = threading.Lock()
        self._out = JsonlAppender(self.path) if self.path is not None else None
        self.records: list[dict[str, Any]] = []
        self._listeners: list[Callable[[dict[str, Any]], None]] = []

    def emit(self, event: str, **fields: Any) -> dict[str, Any]:
        rec: dict[str, Any] = {
            "t": round(float(self._now()), 6),
            "event": event,
            "wall": round(time.time(), 3),
        }
        rec.update(fields)
        with self._lock:
            self.records.append(rec)
            if self._out is not None:
                self._out.append(rec)
        for fn in list(self._listeners):
            fn(rec)
        return rec

    def subscribe(self, fn: Callable[[dict[str, Any]], None]) -> None:
        """Call ``fn(record)`` after every emitted event (e.g. a live display)."""
        self._listeners.append(fn)

    def of(self, event: str) -> list[dict[str, Any]]:
        return [r for r in self.records if r["event"] == event]

    def close(self) -> None:
        with self._lock:
            if self._out is not None:
                self._out.close()

    def __enter__(self) -> EventLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_events(path: Path) -> list[dict[str, Any]]:
    """Read an events.jsonl file (a truncated last line is skipped)."""
    return read_jsonl(path)
