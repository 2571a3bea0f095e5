"""Which simulated faults are active now (names in :data:`FAULTS`).

Only the record: the device models ask it (``has(...)``), :mod:`~.injection` adds and clears faults
and applies their one-off effects.
"""

from __future__ import annotations

FAULTS = (
    "thermal-dropout",
    "flame-out",
    "relay-disconnect",
    "arm-fault",
    "estop",
    "lease-loss",
    "gust",
    "person",
)
THERMAL_CAMERAS = ("cam0", "cam1")


class ActiveFaults:
    """The set of active fault names (``thermal-dropout:cam1`` names one camera)."""

    def __init__(self) -> None:
        self.names: set[str] = set()

    def has(self, base: str, target: str | None = None) -> bool:
        """``base`` is active for everything, or for ``target`` (e.g. one camera)."""
        if base in self.names:
            return True
        return target is not None and f"{base}:{target}" in self.names
