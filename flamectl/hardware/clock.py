"""Clocks: wall time for real hardware (the simulator has its own, see ``sim``)."""

from __future__ import annotations

import time


class WallClock:
    """Real time: ``time.monotonic`` and ``time.sleep``."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)
