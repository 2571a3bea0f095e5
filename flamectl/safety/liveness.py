"""The controller's liveness: the software watchdog, and the heartbeats that keep a dead-man
outside this process — a flamectl-tcu unit, or the torch supervisor process
(:mod:`flamectl.safety.torch_supervisor`) — from closing the gas while the controller loop is alive.

:class:`ControllerLiveness` is a mixin of :class:`flamectl.safety.controller.TorchController`.
The watchdog thread heartbeats the torch between ticks (a tick may block in a camera read for
longer than the heartbeat period) and stops as soon as the loop stalls; the ticks heartbeat too and
advance the flame-evidence counter the supervisor watches. So a frozen process — a native call
holding the GIL included — refreshes nothing, and the dead-man closes the gas.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from flamectl.config.schema import SafetyConfig
from flamectl.errors import HardwareError
from flamectl.io.events import EventLog
from flamectl.safety.checks import TripSignal
from flamectl.safety.interlocks import Trip
from flamectl.safety.watchdog import Watchdog

log = logging.getLogger(__name__)

SIM_WATCHDOG_TIMEOUT_S = 5.0
"""With a simulated clock the software watchdog only catches a hung loop (wall seconds)."""

NO_WATCHDOG_WARNING = (
    "the torch has no dead-man timer (no flamectl-tcu unit and no torch supervisor process): the "
    "software watchdog thread is the only guard, and a frozen, crashed or killed host process "
    "leaves the gas as it was"
)
SUPERVISED_WARNING = (
    "the torch is a plain relay board (or the simulated one) without a hardware dead-man: the torch "
    "supervisor process closes the gas within the unit timeout when the mission process freezes, "
    "crashes or is killed, but it relies on the host computer staying up (a hung kernel or a killed "
    "supervisor leaves the relay as it was; use a flamectl-tcu unit for a hardware dead-man)"
)


class ControllerLiveness:
    """Watchdog and heartbeats of :class:`~flamectl.safety.controller.TorchController` (a mixin)."""

    safety: SafetyConfig
    events: EventLog
    torch: Any
    watchdog: Watchdog
    watchdog_timeout_s: float
    heartbeat_period_s: float
    hardware_watchdog: bool
    supervised: bool
    _gas_open: bool
    _last_hb: float
    close_gas_now: Callable[[str], None]

    def _new_watchdog(self) -> Watchdog:
        return Watchdog(
            self.watchdog_timeout_s,
            min(self.safety.watchdog_period_s, self.safety.watchdog_timeout_s / 2),
            on_trip=self._watchdog_trip,
            on_beat=self._watchdog_beat if self.hardware_watchdog or self.supervised else None,
            on_emergency=lambda: self.close_gas_now("signal"),
        )

    def _ensure_watchdog(self) -> None:
        if self.watchdog.stopped:
            self.watchdog = self._new_watchdog()
        self.watchdog.start()

    def _attach_event_log(self, path: Path | None) -> None:
        """Tell a torch supervisor where to record the gas it closes by itself."""
        attach = getattr(self.torch, "attach_event_log", None)
        if attach is None:
            return
        try:
            attach(path)
        except Exception as err:
            log.warning("torch supervisor: cannot hand over the event log: %s", err)

    def _kick(self) -> None:
        """The loop is alive: kick the software watchdog and refresh the torch's dead-man timer."""
        self.watchdog.kick()
        try:
            self.torch.heartbeat()
        except HardwareError as err:
            raise TripSignal(Trip("torch_unreachable", str(err))) from err
        self._last_hb = time.monotonic()

    def _note_evidence(self) -> None:
        """Supervision passed this tick: tell a dead-man that also watches the evidence stream
        (the torch supervisor), which closes the gas when it goes stale."""
        note = getattr(self.torch, "note_evidence", None)
        if note is not None:
            note()

    def _watchdog_beat(self) -> None:
        # the loop is alive (checked by the watchdog); keep the unit refreshed between ticks
        since = time.monotonic() - self._last_hb
        if not self._gas_open or since + self.watchdog.period_s <= self.heartbeat_period_s:
            return  # the next check still comes in time
        # a torch may offer a thread-safe refresh of its dead-man alone (the supervised sim torch:
        # the simulator world is the main thread's)
        beat = getattr(self.torch, "keepalive", None) or self.torch.heartbeat
        try:
            beat()
            self._last_hb = time.monotonic()
        except Exception as err:
            self.close_gas_now(f"heartbeat failed: {err}")

    def _watchdog_trip(self, age: float) -> None:
        try:
            self.torch.close_gas()
        finally:
            self.events.emit("watchdog_trip", age_s=round(age, 3))
            self.close_gas_now("watchdog")
