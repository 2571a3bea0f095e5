"""Opening serial ports with one-line errors (shared by the relay boards and the torch control unit).

Every failure is a :class:`HardwareError` naming the port and what to check: a missing device node,
missing permissions (the ``dialout`` group), a port another process holds, or a device that vanished
mid-session (USB unplugged: reads and writes fail with EIO and the node disappears).
"""

from __future__ import annotations

import errno
import os
import termios
from typing import Any

from flamectl.errors import HardwareError

#: What a vanished or broken serial device raises through pyserial (termios.error from tcdrain).
SERIAL_ERRORS: tuple[type[BaseException], ...] = (OSError, termios.error)


def open_serial_port(
    port: str, baud: int, *, timeout_s: float = 0.5, device: str = "serial device"
) -> Any:
    """Open ``port`` (8N1, exclusive lock) with read/write timeouts; HardwareError naming it.

    ``device`` names what is expected on the port, e.g. ``"LCUS relay board"``.
    """
    import serial  # pyserial: a core dependency, imported here to keep module import cheap

    if not os.path.exists(port):
        msg = f"serial port {port} not found (is the {device} plugged in? see docs/hardware.md)"
        raise HardwareError(msg)
    try:
        return serial.Serial(
            port,
            baudrate=baud,
            bytesize=serial.EIGHTBITS,
            parity=serial.PARITY_NONE,
            stopbits=serial.STOPBITS_ONE,
            timeout=timeout_s,
            write_timeout=timeout_s,
            exclusive=True,
        )
    except serial.SerialException as err:
        code = err.errno if isinstance(err.errno, int) else None
        if code in (errno.EACCES, errno.EPERM):
            msg = (
                f"serial port {port}: permission denied (add your user to the 'dialout' group "
                f"or install the udev rule, see docs/hardware.md)"
            )
        elif code == errno.ENOENT:
            msg = f"serial port {port} not found (is the {device} plugged in?)"
        elif "lock" in str(err).lower():
            msg = f"serial port {port} is in use by another process"
        else:
            msg = f"serial port {port} ({device}) could not be opened: {err}"
        raise HardwareError(msg) from err
    except (OSError, ValueError) as err:
        msg = f"serial port {port} ({device}) could not be opened: {err}"
        raise HardwareError(msg) from err


def vanished(port: str, device: str, err: BaseException | None = None) -> HardwareError:
    """The error for a device that stopped answering or disappeared mid-session."""
    gone = "" if os.path.exists(port) else " (device node gone: unplugged?)"
    detail = f": {err}" if err is not None else ""
    return HardwareError(f"{device} on {port} vanished{gone}{detail}")
