"""The shared valve-state file of the torch supervisor: what the gas valve and igniter are doing.

With ``torch.backend: sim`` the torch supervisor process (:mod:`flamectl.safety.torch_supervisor`)
is the only writer and the simulator world (in the mission process) a reader: the world's physical
valve is this file's gas byte, so only the supervisor can open it, and the supervisor can close it
while the mission process is frozen or dead. A small ``mmap`` of a file in a private temporary
folder: one-byte stores are atomic, no lock is shared between the processes (a frozen reader can
block nothing).

Layout (:data:`SIZE` bytes): ``b"FVS1"`` magic, then byte 4 = gas (0/1), byte 5 = igniter (0/1).
"""

from __future__ import annotations

import mmap
import os
from pathlib import Path

MAGIC = b"FVS1"
SIZE = 16
_GAS, _IGN = 4, 5


def create_valve_file(path: Path) -> None:
    """A new, closed valve-state file (owner-only)."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        os.write(fd, MAGIC + bytes(SIZE - len(MAGIC)))
        os.fsync(fd)
    finally:
        os.close(fd)


class ValveFile:
    """A mapping of a valve-state file; ``writable`` only in the supervisor."""

    def __init__(self, path: Path, *, writable: bool = False) -> None:
        self.path = Path(path)
        fd = os.open(self.path, os.O_RDWR if writable else os.O_RDONLY)
        try:
            access = mmap.ACCESS_WRITE if writable else mmap.ACCESS_READ
            self._map = mmap.mmap(fd, SIZE, access=access)
        finally:
            os.close(fd)
        if self._map[: len(MAGIC)] != MAGIC:
            self._map.close()
            msg = f"{self.path}: not a flamectl valve-state file"
            raise ValueError(msg)

    @property
    def gas(self) -> bool:
        return self._map[_GAS] == 1

    @property
    def igniter(self) -> bool:
        return self._map[_IGN] == 1

    def set(self, *, gas: bool, igniter: bool) -> None:
        """Switch; the igniter is never on without the gas (gas first on, gas first off)."""
        if gas:
            self._map[_GAS] = 1
            self._map[_IGN] = int(igniter)
        else:
            self._map[_GAS] = 0
            self._map[_IGN] = 0

    def close(self) -> None:
        if not self._map.closed:
            self._map.close()
