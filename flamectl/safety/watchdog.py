"""The software watchdog: a thread that closes the gas if the controller loop stops ticking.

The controller calls :meth:`Watchdog.kick` on every tick and :meth:`Watchdog.watch` while the gas may
be open. Every ``period_s`` (wall time) the thread checks the age of the last kick:

- older than ``timeout_s`` → it calls ``on_trip(age_s)`` once (which closes the gas) and stops
  beating until the next :meth:`watch`;
- otherwise it calls ``on_beat()``, which refreshes a hardware dead-man timer (the flamectl-tcu
  heartbeat). So the unit is refreshed at its own rate while the loop is alive, even if one tick
  blocks in a camera read for longer than the heartbeat period — and never once the loop is stuck.

:meth:`emergency` wakes the thread, which calls ``on_emergency()`` at once. It is safe in a signal
handler, even re-entered by a second signal: it stores a flag and writes one byte to a non-blocking
self-pipe the thread waits on with ``select`` — no lock, no ``threading.Event`` (whose ``set()`` takes a
lock a nested handler would wait on forever: issue 19).

This thread lives in the mission process, so it cannot help if that process freezes (a native call
holding the GIL) or dies; the torch supervisor process (:mod:`flamectl.safety.torch_supervisor`)
or a flamectl-tcu unit closes the gas then, when the heartbeats it refreshes stop.
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import threading
import time
from collections.abc import Callable

log = logging.getLogger(__name__)


class Watchdog:
    """See the module docstring. Start with :meth:`start` (or as a context manager)."""

    def __init__(
        self,
        timeout_s: float,
        period_s: float,
        on_trip: Callable[[float], None],
        on_beat: Callable[[], None] | None = None,
        on_emergency: Callable[[], None] | None = None,
        name: str = "torch-watchdog",
    ) -> None:
        if not 0 < period_s < timeout_s:
            msg = f"watchdog period ({period_s} s) must be positive and shorter than its timeout ({timeout_s} s)"
            raise ValueError(msg)
        self.timeout_s = float(timeout_s)
        self.period_s = float(period_s)
        self._on_trip = on_trip
        self._on_beat = on_beat
        self._on_emergency = on_emergency
        self._last_kick = time.monotonic()
        self._watching = False
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._fds_closed = False
        self._emergency = False
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.trips = 0

    def start(self) -> Watchdog:
        """Start the thread (idempotent). A stopped watchdog cannot be restarted."""
        if self._stop.is_set():
            msg = "a stopped watchdog cannot be restarted"
            raise RuntimeError(msg)
        if not self._thread.is_alive():
            self._thread.start()
        return self

    @property
    def stopped(self) -> bool:
        return self._stop.is_set()

    def stop(self) -> None:
        self._stop.set()
        self._poke()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)
        if not self._thread.is_alive() and not self._fds_closed:
            self._fds_closed = True  # (signal handlers are restored before the controller stops)
            for fd in (self._wake_r, self._wake_w):
                with contextlib.suppress(OSError):
                    os.close(fd)

    def _poke(self) -> None:
        # async-signal-safe: one write(2) on a non-blocking pipe; a full pipe is awake already
        if not self._fds_closed:
            with contextlib.suppress(OSError):
                os.write(self._wake_w, b"!")

    def kick(self) -> None:
        """The loop is alive."""
        self._last_kick = time.monotonic()

    def watch(self, on: bool) -> None:
        """Start (``True``, also kicks) or stop watching; watching = the gas may be open."""
        with self._lock:
            if on:
                self._last_kick = time.monotonic()
            self._watching = on

    @property
    def watching(self) -> bool:
        return self._watching

    def age(self) -> float:
        return time.monotonic() - self._last_kick

    def emergency(self) -> None:
        """Ask the thread to run ``on_emergency`` now (async-signal-safe, re-entrant: no lock)."""
        self._emergency = True
        self._poke()

    def _wait(self) -> None:
        try:
            ready, _, _ = select.select([self._wake_r], [], [], self.period_s)
            if ready:
                while os.read(self._wake_r, 512):
                    pass
        except (BlockingIOError, InterruptedError):
            pass
        except (OSError, ValueError):
            time.sleep(self.period_s)  # the pipe is closed: stopping

    def _run(self) -> None:
        while not self._stop.is_set():
            self._wait()
            if self._emergency:
                self._emergency = False
                self._call(self._on_emergency)
            if self._stop.is_set():
                break
            with self._lock:
                watching = self._watching
                age = time.monotonic() - self._last_kick
                if watching and age > self.timeout_s:
                    self._watching = False
            if not watching:
                continue
            if age > self.timeout_s:
                self.trips += 1
                self._call(lambda a=age: self._on_trip(a))
            else:
                self._call(self._on_beat)

    @staticmethod
    def _call(fn: Callable[[], None] | None) -> None:
        if fn is None:
            return
        try:
            fn()
        except Exception:
            log.exception("torch watchdog callback failed")

    def __enter__(self) -> Watchdog:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
