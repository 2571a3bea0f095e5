"""The simulator's clock: simulated seconds that pass only when someone sleeps.

``sleep(dt)`` advances the whole world by ``dt`` (physics, arm and base motion, camera frame timing),
so a run is deterministic and much faster than real time. With ``realtime=True`` it also really
sleeps (for watching a run). It is one timeline: any thread's ``sleep`` advances it (a lock keeps the
world consistent), so drive the simulator from one control loop.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable


class SimClock:
    def __init__(
        self, advance: Callable[[float], None], now: Callable[[], float], *, realtime: bool = False
    ) -> None:
        self._advance = advance
        self._now = now
        self._lock = threading.RLock()
        self.realtime = realtime

    def now(self) -> float:
        return self._now()

    def sleep(self, seconds: float) -> None:
        if not seconds > 0:
            return
        with self._lock:
            self._advance(float(seconds))
        if self.realtime:
            time.sleep(seconds)
