"""Serial relay boards (CH340 "LCUS" hex frames, Numato ASCII) and the relay-switched torch.

Protocols (selected by ``torch.protocol``):

``lcus``
    CH340 USB relay modules (LCUS-1/2/4), 9600 baud. Four-byte frames ``A0 <ch> <op> <sum>`` with
    ``ch`` 1-based, ``op`` 01 on / 00 off and ``sum = (0xA0 + ch + op) mod 256``: channel 1 on is
    ``A0 01 01 A2``, off ``A0 01 00 A1``. The board never answers, so :meth:`LcusRelay.get` is
    ``None`` (no read-back) and a board that is plugged in but dead cannot be told from a live one.
``numato``
    Numato Lab USB relay modules (CDC-ACM, baud ignored). ASCII commands ending in ``\\r``:
    ``relay on N``, ``relay off N``, ``relay read N``; the board echoes what it receives, answers
    (``on`` / ``off`` for a read) and ends with a ``>`` prompt. Relay indices are ``0``–``9`` then
    ``A``, ``B``, ... Read-back is supported.

Channels are **1-based on every board** (config ``gas_channel: 1`` is LCUS channel 1 and Numato
relay ``0``), so the same config numbers work whichever board is fitted.

A plain relay board has no dead-man timer: if this process dies with the gas relay energised the
valve stays open. :attr:`RelayTorch.hardware_watchdog` is therefore False and the software
watchdog of :mod:`flamectl.safety.controller` is the only guard (use a normally-closed valve).
"""

from __future__ import annotations

import logging
import os
import threading
import time
from typing import Any

from flamectl.errors import HardwareError
from flamectl.hardware.interfaces import Relay
from flamectl.hardware.real.serialport import SERIAL_ERRORS, open_serial_port, vanished

log = logging.getLogger(__name__)

LCUS_HEADER = 0xA0
NUMATO_PROMPT = b">"


def lcus_frame(channel: int, on: bool) -> bytes:
    """The LCUS frame switching ``channel`` (1-based, 1–255): ``A0 <ch> <op> <sum>``."""
    if not 1 <= channel <= 0xFF:
        msg = f"LCUS channel must be 1..255, got {channel}"
        raise ValueError(msg)
    op = 0x01 if on else 0x00
    return bytes([LCUS_HEADER, channel, op, (LCUS_HEADER + channel + op) & 0xFF])


def numato_index(channel: int) -> str:
    """Numato's relay index for a 1-based channel: 1 → ``0``, 10 → ``9``, 11 → ``A``, ..."""
    if not 1 <= channel <= 32:
        msg = f"Numato channel must be 1..32, got {channel}"
        raise ValueError(msg)
    i = channel - 1
    return str(i) if i < 10 else chr(ord("A") + i - 10)


def numato_command(op: str, channel: int) -> bytes:
    """``relay <op> <index>\\r`` for op in on/off/read."""
    if op not in ("on", "off", "read"):
        msg = f"Numato relay op must be on, off or read, got {op!r}"
        raise ValueError(msg)
    return f"relay {op} {numato_index(channel)}\r".encode("ascii")


def parse_numato_read(command: bytes, answer: bytes) -> bool:
    """The state in a Numato ``relay read`` answer (echo + ``on``/``off`` + prompt)."""
    text = answer.decode("ascii", errors="replace")
    echo = command.decode("ascii").strip()
    if echo in text:
        text = text.split(echo, 1)[1]
    words = text.replace(">", " ").split()
    if "on" in words:
        return True
    if "off" in words:
        return False
    msg = f"unexpected answer to {echo!r}: {answer!r}"
    raise ValueError(msg)


class SerialRelay:
    """Common part of the serial boards: the port, a lock, vanished-device detection."""

    protocol = "serial"
    device = "relay board"

    def __init__(self, ser: Any, port: str, channels: int) -> None:
        self._ser = ser
        self.port = port
        self.channels = int(channels)
        self._lock = threading.RLock()
        self._closed = False

    def _check_channel(self, channel: int) -> None:
        if not 1 <= channel <= self.channels:
            msg = f"{self.device} on {self.port}: channel {channel} out of range 1..{self.channels}"
            raise HardwareError(msg)

    def _write(self, data: bytes) -> None:
        if self._closed:
            msg = f"{self.device} on {self.port} is closed"
            raise HardwareError(msg)
        try:
            self._ser.write(data)
            self._ser.flush()
        except SERIAL_ERRORS as err:
            raise vanished(self.port, self.device, err) from err

    def _read_until_prompt(self, timeout_s: float) -> bytes:
        deadline = time.monotonic() + timeout_s
        buf = bytearray()
        try:
            while time.monotonic() < deadline:
                chunk = self._ser.read(self._ser.in_waiting or 1)
                if chunk:
                    buf += chunk
                    if buf.endswith(NUMATO_PROMPT):
                        return bytes(buf)
        except SERIAL_ERRORS as err:
            raise vanished(self.port, self.device, err) from err
        msg = f"{self.device} on {self.port} did not answer within {timeout_s:g} s (got {bytes(buf)!r})"
        raise HardwareError(msg)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._ser.close()
            except SERIAL_ERRORS:
                log.debug("closing %s failed", self.port, exc_info=True)


class LcusRelay(SerialRelay):
    """A CH340 "LCUS" board: write-only hex frames, no read-back."""

    protocol = "lcus"
    device = "LCUS relay board"

    def set(self, channel: int, on: bool) -> None:
        self._check_channel(channel)
        with self._lock:
            # The node disappears when the USB device is unplugged, but an fd opened before may
            # still accept writes into the void; check the path so a vanished board is reported.
            if not _port_present(self.port):
                raise vanished(self.port, self.device)
            self._write(lcus_frame(channel, on))

    def get(self, channel: int) -> bool | None:
        """LCUS boards do not report their state reliably: always None."""
        self._check_channel(channel)
        return None


class NumatoRelay(SerialRelay):
    """A Numato Lab USB relay module: ASCII commands, echoed, with read-back."""

    protocol = "numato"
    device = "Numato relay board"

    def __init__(self, ser: Any, port: str, channels: int, answer_timeout_s: float = 0.5) -> None:
        super().__init__(ser, port, channels)
        self.answer_timeout_s = answer_timeout_s

    def probe(self) -> str:
        """Ask for the firmware version (proves a Numato board is answering); returns it."""
        with self._lock:
            try:
                self._ser.reset_input_buffer()
            except SERIAL_ERRORS as err:
                raise vanished(self.port, self.device, err) from err
            self._write(b"ver\r")
            answer = self._read_until_prompt(self.answer_timeout_s)
        text = answer.decode("ascii", errors="replace").replace("ver", "", 1)
        return text.replace(">", "").strip()

    def set(self, channel: int, on: bool) -> None:
        self._check_channel(channel)
        with self._lock:
            self._write(numato_command("on" if on else "off", channel))
            self._read_until_prompt(self.answer_timeout_s)

    def get(self, channel: int) -> bool | None:
        self._check_channel(channel)
        cmd = numato_command("read", channel)
        with self._lock:
            self._write(cmd)
            answer = self._read_until_prompt(self.answer_timeout_s)
        try:
            return parse_numato_read(cmd, answer)
        except ValueError as err:
            msg = f"{self.device} on {self.port}: {err}"
            raise HardwareError(msg) from err


def _port_present(port: str) -> bool:
    return os.path.exists(port)


def open_relay(
    protocol: str, port: str, *, baud: int = 9600, channels: int = 2, timeout_s: float = 0.5
) -> SerialRelay:
    """Open a relay board. Numato boards are probed (``ver``) so a silent port fails here."""
    if protocol == "lcus":
        ser = open_serial_port(port, baud, timeout_s=timeout_s, device=LcusRelay.device)
        return LcusRelay(ser, port, channels)
    if protocol == "numato":
        ser = open_serial_port(port, baud, timeout_s=timeout_s, device=NumatoRelay.device)
        ser.timeout = min(timeout_s, 0.05)  # poll reads; the answer deadline is answer_timeout_s
        relay = NumatoRelay(ser, port, channels, answer_timeout_s=timeout_s)
        try:
            version = relay.probe()
        except HardwareError:
            relay.close()
            raise
        log.info("Numato relay board on %s, firmware %s", port, version)
        return relay
    msg = f"unknown relay protocol {protocol!r} (expected lcus or numato)"
    raise HardwareError(msg)


class RelayTorch:
    """The propane torch switched by two relays: gas valve and igniter.

    Thread-safe; :meth:`close_gas` is idempotent and may be called from any thread at any time.
    If switching the gas off fails, the gas is taken to be open (``gas_is_open`` → True) and
    HardwareError is raised: the caller must not assume it is closed.
    """

    hardware_watchdog = False  # a plain relay board has no dead-man timer

    def __init__(self, relay: Relay, gas_channel: int, igniter_channel: int) -> None:
        if gas_channel == igniter_channel:
            msg = "gas and igniter must be on different relay channels"
            raise HardwareError(msg)
        self.relay = relay
        self.gas_channel = gas_channel
        self.igniter_channel = igniter_channel
        self._lock = threading.RLock()
        self._gas: bool | None = None  # last commanded; None = unknown (treated as open)
        self._igniter: bool | None = None
        self._closed = False

    def open_gas(self) -> None:
        """Energise the gas valve. Only :mod:`flamectl.safety.controller` may call this."""
        with self._lock:
            if self._closed:
                msg = "torch is closed"
                raise HardwareError(msg)
            self._gas = None
            self.relay.set(self.gas_channel, True)
            self._gas = True

    def close_gas(self) -> None:
        with self._lock:
            try:
                self.relay.set(self.gas_channel, False)
            except Exception:
                self._gas = None
                raise
            self._gas = False

    def set_igniter(self, on: bool) -> None:
        with self._lock:
            self._igniter = None
            self.relay.set(self.igniter_channel, on)
            self._igniter = on

    def gas_is_open(self) -> bool:
        """Read-back where the board supports it, else the last commanded state (unknown → True)."""
        with self._lock:
            state = None if self._closed else self.relay.get(self.gas_channel)
            if state is not None:
                return state
            return self._gas is not False

    def heartbeat(self) -> None:
        """No-op: a plain relay has no dead-man timer (see :attr:`hardware_watchdog`)."""

    def flame_sensor(self) -> bool | None:
        return None

    def close(self) -> None:
        """Gas off, igniter off, release the port (errors after the gas is closed are logged)."""
        with self._lock:
            if self._closed:
                return
            try:
                self.close_gas()
                try:
                    self.set_igniter(False)
                except HardwareError:
                    log.warning("switching the igniter off failed", exc_info=True)
            finally:
                self._closed = True
                self.relay.close()


def open_torch(section: Any, ctx: Any) -> RelayTorch:
    """Registry factory for ``torch.backend: relay`` (section: :class:`TorchConfig`)."""
    relay = open_relay(
        section.protocol,
        section.port,
        baud=section.baud,
        channels=section.relay_channels,
        timeout_s=section.serial_timeout_s,
    )
    torch = RelayTorch(relay, section.gas_channel, section.igniter_channel)
    try:
        torch.close_gas()
        torch.set_igniter(False)
    except BaseException:
        relay.close()
        raise
    return torch
