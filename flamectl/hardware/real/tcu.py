"""The flamectl-tcu torch control unit backend (``torch.backend: tcu``); protocol in
:mod:`flamectl.safety.tcu`.

The unit closes the gas by itself when the heartbeat stops (``hardware_watchdog`` is True), so a
crashed or killed host cannot leave the gas open. All methods are thread-safe (one lock around each
command/answer exchange): the controller's watchdog thread heartbeats while the main loop ticks.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from typing import Any

from flamectl.errors import HardwareError
from flamectl.hardware.real.serialport import SERIAL_ERRORS, open_serial_port, vanished
from flamectl.safety.tcu import PROTOCOL, ProtocolError, decode, encode, parse_fields

log = logging.getLogger(__name__)

DEVICE = "flamectl-tcu torch control unit"
ANSWER_TIMEOUT_S = 0.2


class TcuTorch:
    """A :class:`flamectl.hardware.interfaces.Torch` on a flamectl-tcu unit."""

    def __init__(self, port: str, serial_port: Any, unit_timeout_s: float | None = None) -> None:
        self.port = port
        self._ser = serial_port
        self._lock = threading.Lock()
        self._seq = 0
        self._open = False
        self._flame: bool | None = None
        self.sensor = "none"
        hello = self._command("HELLO")
        words = hello.split()
        if len(words) < 2 or words[1] != PROTOCOL:
            msg = f"{DEVICE} on {port}: expected {PROTOCOL}, got {hello!r}"
            raise HardwareError(msg)
        fields = parse_fields(words)
        self.sensor = fields.get("sensor", "none")
        self.unit_timeout_ms = int(fields.get("timeout_ms", "0") or 0)
        self.close_gas()
        if unit_timeout_s is not None and round(unit_timeout_s * 1000) != self.unit_timeout_ms:
            want = round(unit_timeout_s * 1000)
            self._command(f"TIMEOUT {want}")
            self.unit_timeout_ms = want

    # -- transport ---------------------------------------------------------------------------
    def _command(self, body: str) -> str:
        """Send one command, return the answer's body after ``OK``; HardwareError otherwise."""
        frame = encode(body)
        with self._lock:
            try:
                self._ser.reset_input_buffer()
                self._ser.write(frame)
                self._ser.flush()
                deadline = time.monotonic() + ANSWER_TIMEOUT_S
                line = b""
                while not line.endswith(b"\n"):
                    chunk = self._ser.readline()
                    line += chunk
                    if not chunk and time.monotonic() > deadline:
                        break
            except SERIAL_ERRORS as err:
                raise vanished(self.port, DEVICE, err) from err
        if not line:
            msg = f"{DEVICE} on {self.port} did not answer {body.split()[0]} within {ANSWER_TIMEOUT_S:g} s"
            raise HardwareError(msg)
        try:
            answer = decode(line)
        except ProtocolError as err:
            msg = f"{DEVICE} on {self.port}: garbled answer to {body.split()[0]} ({err})"
            raise HardwareError(msg) from err
        if answer.startswith("ERR"):
            msg = f"{DEVICE} on {self.port} refused {body!r}: {answer}"
            raise HardwareError(msg)
        cmd = body.split()[0]
        if not answer.startswith(f"OK {cmd}"):
            msg = f"{DEVICE} on {self.port}: unexpected answer {answer!r} to {cmd}"
            raise HardwareError(msg)
        return answer[3:]

    # -- the Torch protocol ------------------------------------------------------------------
    @property
    def hardware_watchdog(self) -> bool:
        return True

    def open_gas(self) -> None:
        self._command("OPEN")
        self._open = True

    def close_gas(self) -> None:
        self._open = False
        self._command("CLOSE")

    def set_igniter(self, on: bool) -> None:
        self._command(f"IGN {1 if on else 0}")

    def gas_is_open(self) -> bool:
        fields = parse_fields(self._command("STATUS").split())
        return fields.get("gas") == "1"

    def heartbeat(self) -> None:
        """Refresh the unit's dead-man timer; HardwareError if the unit closed the gas by itself."""
        if not self._open:
            return
        self._seq = (self._seq + 1) & 0xFFFF
        fields = parse_fields(self._command(f"HB {self._seq}").split())
        flame = fields.get("flame", "-")
        self._flame = None if flame == "-" else flame == "1"
        if self._open and fields.get("gas") != "1":
            self._open = False
            trip = parse_fields(self._command("STATUS").split()).get("trip", "?")
            msg = f"{DEVICE} on {self.port} closed the gas by itself (trip={trip})"
            raise HardwareError(msg)

    def flame_sensor(self) -> bool | None:
        if self.sensor == "none":
            return None
        if not self._open or self._flame is None:
            fields = parse_fields(self._command("STATUS").split())
            flame = fields.get("flame", "-")
            return None if flame == "-" else flame == "1"
        return self._flame

    def close(self) -> None:
        try:
            self.close_gas()
        except HardwareError:
            log.warning("closing the gas on %s failed (the unit's timer closes it)", self.port)
        finally:
            with contextlib.suppress(SERIAL_ERRORS):
                self._ser.close()


class SimCoupledTcuTorch(TcuTorch):
    """A real (or emulated) unit driving the *simulated* torch: hardware in the loop.

    When the rest of the robot is simulated, the valve and igniter commands the unit acknowledged
    are mirrored onto the simulator world's relay channels, so the simulated flame lights and goes
    out with them. (If the unit closes the gas by itself, the host learns it at the next heartbeat
    and the controller closes — and mirrors — too.)"""

    def __init__(
        self,
        port: str,
        serial_port: Any,
        world: Any,
        gas_channel: int,
        igniter_channel: int,
        **kw: Any,
    ) -> None:
        self._world = world
        self._gas_ch = gas_channel
        self._ign_ch = igniter_channel
        super().__init__(port, serial_port, **kw)

    def _mirror(self, channel: int, on: bool) -> None:
        try:
            self._world.set_channel(channel, on)
        except Exception:
            log.debug("mirroring channel %d to the simulator failed", channel, exc_info=True)

    def open_gas(self) -> None:
        super().open_gas()
        self._mirror(self._gas_ch, True)

    def close_gas(self) -> None:
        try:
            super().close_gas()
        finally:
            self._mirror(self._gas_ch, False)

    def set_igniter(self, on: bool) -> None:
        super().set_igniter(on)
        self._mirror(self._ign_ch, on)

    def heartbeat(self) -> None:
        try:
            super().heartbeat()
        except HardwareError:
            self._mirror(self._gas_ch, False)
            raise


def open_torch(section: Any, ctx: Any) -> TcuTorch:
    """Factory for ``torch.backend: tcu`` (``section``: :class:`TorchConfig`). With the rest of the
    robot simulated (``ctx.world`` set) the unit drives the simulated torch (:class:`SimCoupledTcuTorch`)."""
    port = str(section.port)
    ser = open_serial_port(port, int(section.baud), timeout_s=ANSWER_TIMEOUT_S, device=DEVICE)
    world = getattr(ctx, "world", None)
    try:
        if world is not None and hasattr(world, "set_channel"):
            return SimCoupledTcuTorch(
                port,
                ser,
                world,
                int(section.gas_channel),
                int(section.igniter_channel),
                unit_timeout_s=float(section.unit_timeout_s),
            )
        return TcuTorch(port, ser, unit_timeout_s=float(section.unit_timeout_s))
    except BaseException:
        ser.close()
        raise
