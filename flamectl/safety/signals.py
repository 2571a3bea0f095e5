"""SIGINT/SIGTERM during a burn: the gas closed first, then the main thread unwinds.

A signal handler runs in the main thread *between two bytecodes of whatever it was doing* — also
inside another handler, or inside ``threading.Event.set()``. So the handler here does nothing that
can block or take a lock (issue 19: a second signal 1–2 ms after the first re-entered
``Event.set()`` on the lock the first call held; the main thread and then the watchdog thread hung
with the gas open). It only

1. calls :meth:`Watchdog.emergency` — a plain attribute store and one non-blocking ``os.write`` to
   the watchdog's wake-up pipe (both async-signal-safe); the watchdog *thread* then closes the gas
   at once, whatever the main thread is doing;
2. raises :class:`TerminatedBySignal` in the main thread — the first time only. Later signals are
   recorded and return, so they cannot interrupt the unwinding through ``with controller``, whose
   ``__exit__`` closes the gas again (idempotent).
"""

from __future__ import annotations

import logging
import signal
import threading
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from types import FrameType

log = logging.getLogger(__name__)


class _Emergency(Protocol):
    def emergency(self) -> None: ...


class _HasWatchdog(Protocol):
    @property
    def watchdog(self) -> _Emergency: ...


class TerminatedBySignal(KeyboardInterrupt):
    """Raised in the main thread by :func:`install_signal_handlers` (after the gas was closed)."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(f"terminated by {signal.Signals(signum).name}")


class SignalGuard:
    """Installed SIGINT/SIGTERM handlers of one controller; :meth:`restore` puts the old ones back.

    ``received`` lists every signal number that arrived (appending to a list takes no lock)."""

    def __init__(self, controller: _HasWatchdog, signals: tuple[int, ...]) -> None:
        self.controller = controller
        self.previous: dict[int, Any] = {}
        self.received: list[int] = []
        if threading.current_thread() is not threading.main_thread():
            log.warning("signal handlers not installed: not in the main thread")
            return
        for s in signals:
            self.previous[s] = signal.signal(s, self._handler)

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        # async-signal context: no locks, no blocking calls (see the module docstring)
        first = not self.received
        self.received.append(signum)
        self.controller.watchdog.emergency()
        if first:
            raise TerminatedBySignal(signum)

    def restore(self) -> None:
        for s, h in self.previous.items():
            signal.signal(s, h)
        self.previous.clear()

    def __enter__(self) -> SignalGuard:
        return self

    def __exit__(self, *exc: object) -> None:
        self.restore()


def install_signal_handlers(
    controller: _HasWatchdog, signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)
) -> SignalGuard:
    """SIGINT/SIGTERM → the gas closed first (by the watchdog thread, at once), then
    :class:`TerminatedBySignal` (a KeyboardInterrupt, with ``.signum``) raised in the main thread,
    which unwinds through ``with controller`` (closing the gas again; idempotent). Further signals
    during the unwinding are recorded, not raised.

    Installs at once; use the returned guard as a context manager (or call ``.restore()``) to put
    the previous handlers back. Outside the main thread it does nothing (with a warning).
    """
    return SignalGuard(controller, signals)
