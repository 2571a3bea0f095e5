"""SIGINT/SIGTERM during a burn: the gas closed first, then the main thread unwinds.

A signal handler runs in the main thread *between two bytecodes of whatever it was doing* — also
inside another handler, or inside ``threading.Event.set()``. So the handler here does nothing that
can block or take a lock (issue 19: a second signal 1–2 ms after the first re-entered
``Event.set()`` on the lock the first call held; the main thread and then the watchdog thread hung
with the gas open). It only

1. calls :meth:`Watchdog.emergency` — a plain attribute store and one non-blocking ``os.write`` to
   the watchdog's wake-up pipe (both async-signal-safe); the watchdog *thread* then closes the gas
   at once, whatever the main thread is doing;
2. raises :class:`TerminatedBySignal` in the main thread — once per process-wide unwinding
   (:func:`raise_once`, shared with the run's handlers,
   :class:`flamectl.mission.runner.RunSignals`). Later signals are recorded and return, so they
   cannot interrupt the unwinding through ``with controller``, whose ``__exit__`` closes the gas
   from the main thread — the watchdog thread may not have run yet, and a process that exits
   first leaves the gas open.

Two more rules keep that ``__exit__`` whole (issue 19, "race 96": a second signal landed in it
before its ``close_gas``, raised by the run's handler the guard had just put back, and the process
exited with the gas open):

- the handlers stay installed until the controller's ``__exit__`` has closed the gas: the guard of
  an entered controller hands its restore to the controller (:meth:`SignalGuard.__exit__`), since
  ``with controller as c, install_signal_handlers(c)`` exits the guard *first*;
- a signal that lands in closing code (:func:`defers_signals`: the controller's ``__exit__`` and
  everything it calls, the guards' exits, :func:`restore_handlers`) is recorded, not raised; the
  outermost closing call raises it when it returns, so the run still stops — after the close.
"""

from __future__ import annotations

import functools
import logging
import signal
import sys
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol, TypeVar, cast

if TYPE_CHECKING:
    from types import CodeType, FrameType

log = logging.getLogger(__name__)

F = TypeVar("F", bound=Callable[..., Any])


class TerminatedBySignal(KeyboardInterrupt):
    """Raised in the main thread by :func:`install_signal_handlers` (after the gas was closed)."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(f"terminated by {signal.Signals(signum).name}")


class _Unwinding:
    """Process-wide (signals are): the signal whose :class:`TerminatedBySignal` is unwinding the
    main thread, and the signals that landed in closing code, not raised yet. Plain attribute
    stores and list appends: safe in a handler."""

    def __init__(self) -> None:
        self.raised: int | None = None
        self.deferred: list[int] = []

    def reset(self) -> None:
        """A new guard is installed: a new scope (the previous unwinding was handled)."""
        self.raised = None
        self.deferred.clear()

    def release_deferred(self) -> None:
        """The outermost closing code returns: raise what landed in it (if nothing was raised)."""
        if not self.deferred:
            return
        signum = self.deferred[0]
        self.deferred.clear()
        if self.raised is None:
            self.raised = signum
            raise TerminatedBySignal(signum)


UNWINDING = _Unwinding()
_CLOSING_CODE: set[CodeType] = set()


def in_closing_code(frame: FrameType | None) -> bool:
    """Whether ``frame`` or a caller of it runs closing code (attribute reads: handler-safe)."""
    f = frame
    while f is not None:
        if f.f_code in _CLOSING_CODE:
            return True
        f = f.f_back
    return False


def defers_signals(fn: F) -> F:
    """Mark ``fn`` as closing code: a signal of :func:`raise_once` landing in it, or in anything it
    calls, is recorded, and raised when the outermost closing call returns."""

    @functools.wraps(fn)
    def closing(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        finally:
            if not in_closing_code(sys._getframe(1)):
                UNWINDING.release_deferred()

    _CLOSING_CODE.add(fn.__code__)
    _CLOSING_CODE.add(closing.__code__)  # its entry, before ``fn`` runs
    return cast("F", closing)


def raise_once(signum: int, frame: FrameType | None) -> None:
    """What a handler does after its async-signal-safe work: raise :class:`TerminatedBySignal`
    if nothing is unwinding yet — or defer it, in closing code."""
    if UNWINDING.raised is not None:
        return  # one unwinding; a second signal must not interrupt it
    if in_closing_code(frame):
        UNWINDING.deferred.append(signum)
        return
    UNWINDING.raised = signum
    raise TerminatedBySignal(signum)


@defers_signals
def restore_handlers(previous: dict[int, Any]) -> None:
    """Put every handler in ``previous`` back (and clear it). A handler already put back that is
    not ours may raise (KeyboardInterrupt) before the others are back: they are put back first."""
    pending: BaseException | None = None
    while previous:
        try:
            for s in list(previous):
                signal.signal(s, previous[s])
                del previous[s]
        except KeyboardInterrupt as err:
            pending = pending or err
    if pending is not None:
        raise pending


class _Emergency(Protocol):
    def emergency(self) -> None: ...


class _HasWatchdog(Protocol):
    @property
    def watchdog(self) -> _Emergency: ...

    def adopt_signal_guard(self, guard: SignalGuard) -> bool:
        """Keep ``guard`` installed until this controller has closed the gas on its exit, then
        call ``guard.release()``; False if the controller is not entered (nothing kept)."""
        ...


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
        UNWINDING.reset()
        for s in signals:
            self.previous[s] = signal.signal(s, self._handler)

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        # async-signal context: no locks, no blocking calls (see the module docstring)
        self.received.append(signum)
        self.controller.watchdog.emergency()
        raise_once(signum, frame)

    def restore(self) -> None:
        restore_handlers(self.previous)

    def release(self) -> None:
        """The gas is closed: put the old handlers back."""
        self.restore()

    def __enter__(self) -> SignalGuard:
        return self

    @defers_signals
    def __exit__(self, *exc: object) -> None:
        # an entered controller releases this guard once its exit has closed the gas
        if not self.controller.adopt_signal_guard(self):
            self.release()


def install_signal_handlers(
    controller: _HasWatchdog, signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)
) -> SignalGuard:
    """SIGINT/SIGTERM → the gas closed first (by the watchdog thread, at once), then
    :class:`TerminatedBySignal` (a KeyboardInterrupt, with ``.signum``) raised in the main thread,
    which unwinds through ``with controller`` (closing the gas again from the main thread). Further
    signals during the unwinding are recorded, not raised; a signal inside the controller's exit is
    raised when the exit has closed the gas.

    Installs at once; use the returned guard as a context manager (or call ``.restore()``) to put
    the previous handlers back — inside an entered controller's ``with``, the controller puts them
    back after its exit has closed the gas. Outside the main thread it does nothing (a warning).
    """
    return SignalGuard(controller, signals)
