"""The flamectl-tcu torch control unit backend (``torch.backend: tcu``), protocol ``flamectl-tcu/2``
(:mod:`flamectl.io.tcu_protocol`, ``docs/tcu-protocol.md``).

The unit closes the gas by itself when the heartbeat stops (``hardware_watchdog`` is True), so a
crashed or killed host cannot leave the gas open. All methods are thread-safe (one lock around each
command/answer exchange, and every exchange ends within :data:`ANSWER_TIMEOUT_S`, whatever the line
carries — so ``close_gas`` from another thread waits at most that long): the controller's watchdog
thread heartbeats while the main loop ticks.

Every command carries the next sequence number and its answer must echo it: a stale, duplicated
or reordered answer is a link fault (HardwareError), never taken for the answer it is not.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from typing import Any

from flamectl.errors import HardwareError
from flamectl.hardware.real.serialport import SERIAL_ERRORS, open_serial_port, vanished
from flamectl.io.tcu_protocol import (
    MAX_LINE,
    PROTOCOL,
    PROTOCOL_V1,
    SEQ_MOD,
    ProtocolError,
    decode,
    decode_v1,
    encode,
    parse_fields,
)

log = logging.getLogger(__name__)

DEVICE = "flamectl-tcu torch control unit"
ANSWER_TIMEOUT_S = 0.2


class _OldPeer(Exception):
    """The peer answered in flamectl-tcu/1 framing."""

    def __init__(self, answer: str) -> None:
        super().__init__(answer)
        self.answer = answer


class TcuTorch:
    """A :class:`flamectl.hardware.interfaces.Torch` on a flamectl-tcu/2 unit.

    ``serial_port``: anything with pyserial's ``reset_input_buffer``/``write``/``flush``/
    ``readline``/``close`` (a pyserial port, or the torch supervisor's socket link).
    ``evidence_ms``: if set, the unit also closes the gas when the flame-evidence counter carried
    by the heartbeats (:meth:`note_evidence`) stops advancing for that long.
    """

    device = DEVICE

    def __init__(
        self,
        port: str,
        serial_port: Any,
        unit_timeout_s: float | None = None,
        evidence_ms: int = 0,
    ) -> None:
        self.port = port
        self._ser = serial_port
        self._lock = threading.RLock()
        self._seq = 0
        self._open = False
        self._flame: bool | None = None
        self._evidence = 0
        self.sensor = "none"
        fields = self._hello()
        self.sensor = fields.get("sensor", "none")
        self.unit_timeout_ms = int(fields.get("timeout_ms", "0") or 0)
        self.close_gas()
        if unit_timeout_s is not None and round(unit_timeout_s * 1000) != self.unit_timeout_ms:
            want = round(unit_timeout_s * 1000)
            self._command(f"TIMEOUT {want}")
            self.unit_timeout_ms = want
        if evidence_ms:
            self._command(f"EVIDENCE {int(evidence_ms)}")
        self.evidence_ms = int(evidence_ms)

    # -- transport ---------------------------------------------------------------------------
    def _hello(self) -> dict[str, str]:
        try:
            answer = self._exchange(0, f"HELLO {PROTOCOL}")
        except _OldPeer as err:
            msg = (
                f"{self.device} on {self.port} speaks {PROTOCOL_V1} ({err.answer!r}); this flamectl "
                f"needs {PROTOCOL}: update the unit's firmware (docs/tcu-protocol.md)"
            )
            raise HardwareError(msg) from err
        words = answer.split()
        if len(words) < 2 or words[1] != PROTOCOL:
            msg = f"{self.device} on {self.port}: expected {PROTOCOL}, got {answer!r}"
            raise HardwareError(msg)
        fields = parse_fields(words)
        try:
            self._seq = (int(fields["next"]) - 1) % SEQ_MOD
        except (KeyError, ValueError) as err:
            msg = f"{self.device} on {self.port}: HELLO answer without next=<seq>: {answer!r}"
            raise HardwareError(msg) from err
        return fields

    def _read_line(self) -> bytes:
        """One answer line; the deadline holds even for a stream of bytes without a newline."""
        deadline = time.monotonic() + ANSWER_TIMEOUT_S
        line = b""
        while True:
            line += bytes(self._ser.readline())
            if line.endswith(b"\n") or time.monotonic() > deadline or len(line) > 2 * MAX_LINE:
                return line

    def _exchange(self, seq: int, body: str) -> str:
        """Send ``<seq> <body>``, return the answer's text after ``<seq> OK``."""
        frame = encode(f"{seq} {body}")
        cmd = body.split()[0]
        with self._lock:
            try:
                self._ser.reset_input_buffer()
                self._ser.write(frame)
                self._ser.flush()
                line = self._read_line()
            except SERIAL_ERRORS as err:
                raise vanished(self.port, self.device, err) from err
        if not line.endswith(b"\n"):
            what = "did not answer" if not line else "sent an unterminated answer to"
            msg = f"{self.device} on {self.port} {what} {cmd} within {ANSWER_TIMEOUT_S:g} s"
            raise HardwareError(msg)
        try:
            answer = decode(line)
        except ProtocolError as err:
            try:
                old = decode_v1(line)
            except ProtocolError:
                msg = f"{self.device} on {self.port}: garbled answer to {cmd} ({err})"
                raise HardwareError(msg) from err
            raise _OldPeer(old) from err
        words = answer.split(maxsplit=2)
        if len(words) < 2 or words[0] != str(seq):
            msg = (
                f"{self.device} on {self.port}: answer {answer!r} does not echo seq {seq} of {cmd} "
                "(stale or reordered reply: link fault)"
            )
            raise HardwareError(msg)
        rest = answer.split(maxsplit=1)[1]
        if rest.startswith("ERR"):
            msg = f"{self.device} on {self.port} refused {body!r}: {rest}"
            raise HardwareError(msg)
        if not rest.startswith(f"OK {cmd}"):
            msg = f"{self.device} on {self.port}: unexpected answer {answer!r} to {cmd}"
            raise HardwareError(msg)
        return rest[3:]

    def _command(self, body: str) -> str:
        """Send one command with the next sequence number; the answer's body after ``OK``."""
        with self._lock:  # one seq per exchange, in order, whichever thread asks
            self._seq = (self._seq + 1) % SEQ_MOD
            return self._exchange(self._seq, body)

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
        hb = f"HB ev={self._evidence}" if self.evidence_ms else "HB"
        fields = parse_fields(self._command(hb).split())
        flame = fields.get("flame", "-")
        self._flame = None if flame == "-" else flame == "1"
        if self._open and fields.get("gas") != "1":
            self._open = False
            trip = parse_fields(self._command("STATUS").split()).get("trip", "?")
            msg = f"{self.device} on {self.port} closed the gas by itself (trip={trip})"
            raise HardwareError(msg)

    def note_evidence(self) -> None:
        """The controller's supervision passed one more tick (fresh frames, flame as required):
        the next heartbeat carries the advanced counter (with ``evidence_ms`` set)."""
        self._evidence = (self._evidence + 1) % 1_000_000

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
