"""A raw pseudo-terminal pair for device emulators: the slave is the "serial port" a backend opens."""

from __future__ import annotations

import contextlib
import os
import tty
from pathlib import Path


class PtyPort:
    """Open a raw pty pair; ``port`` is the slave's path, or ``link`` (a symlink to it) if given."""

    def __init__(self, link: str | Path | None = None) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.pts = os.ttyname(self.slave)
        self.link = Path(link) if link is not None else None
        if self.link is not None:
            with contextlib.suppress(FileNotFoundError):
                self.link.unlink()
            self.link.symlink_to(self.pts)
        self.port = str(self.link) if self.link is not None else self.pts

    def close(self) -> None:
        """Close both ends and remove the link: the device has vanished for its user."""
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)
        if self.link is not None:
            with contextlib.suppress(FileNotFoundError):
                self.link.unlink()
