"""The ``flamectl-tcu/1`` protocol: a torch control unit whose gas stays open only while refreshed.

The unit (a small microcontroller board driving the normally-closed gas solenoid and the igniter
relay, optionally reading a thermocouple or UV flame sensor) talks to the host over a serial line
(USB CDC or UART, 8N1; 115200 baud recommended, any rate works). Its **dead-man timer** is the point:
the gas stays open only while the host refreshes it, so a crashed, frozen or SIGKILLed host — or an
unplugged cable — closes the gas by itself within the unit timeout.

Framing
    One ASCII line per message: ``BODY*CK\\n`` where ``BODY`` is printable ASCII without ``*`` (at
    most :data:`MAX_LINE` bytes in all) and ``CK`` is the XOR of the ``BODY`` bytes as two uppercase
    hex digits (NMEA style). A ``\\r`` before the ``\\n`` is ignored. Example: ``HB 42*5A\\n``.

Host → unit, and the unit's answers (every command gets exactly one answer line)::

    HELLO             OK HELLO flamectl-tcu/1 timeout_ms=300 sensor=none|thermocouple|uv
    TIMEOUT <ms>      OK TIMEOUT <ms>       set the dead-man timeout, 100..1000 ms; only while closed
    OPEN              OK OPEN               open the gas valve; starts the dead-man timer
    HB <seq>          OK HB <seq> gas=0|1 ign=0|1 flame=0|1|-     refresh the timer (seq 0..65535)
    IGN 1 | IGN 0     OK IGN 1|0            igniter on / off
    CLOSE             OK CLOSE              close the gas (and the igniter off)
    STATUS            OK STATUS gas=0|1 ign=0|1 flame=0|1|- age_ms=<since last refresh> trip=<why>
    (anything bad)    ERR CHECKSUM|SYNTAX|UNKNOWN|RANGE|BUSY <text>

Unit rules (what the emulator implements and the firmware must):

1. Power-up, reset and every trip: gas closed, igniter off. Only ``OPEN`` opens the gas.
2. ``OPEN`` and ``HB`` refresh the dead-man timer. When ``timeout_ms`` passes without a refresh
   while the gas is open, the unit closes the gas, switches the igniter off and records
   ``trip=timeout``. It stays closed until the next ``OPEN`` (a late ``HB`` does not reopen it; its
   answer says ``gas=0`` so the host learns of the trip).
3. Fail safe on garbage: a line with a bad checksum or syntax, an unknown command or bad
   arguments, or a line longer than :data:`MAX_LINE` closes the gas if it is open
   (``trip=bad_frame``) and is answered ``ERR``.
4. ``TIMEOUT`` is refused (``ERR BUSY``) while the gas is open.
5. The igniter may be switched on only while the gas is open or just before ``OPEN``; it goes off
   with the gas.

Host side (:mod:`flamectl.hardware.real.tcu`): ``HELLO`` (check the protocol, the timeout, the
sensor), ``TIMEOUT`` if the config asks for another one, ``CLOSE``; then the controller's watchdog
thread sends ``HB`` every ``heartbeat_period_s`` (default 100 ms; unit timeout 300 ms) while the
controller loop is alive and the gas is open.

:class:`TcuUnit` is the unit's logic, pure (time passed in), shared by the emulator and the tests.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

PROTOCOL = "flamectl-tcu/1"
MAX_LINE = 64
MIN_TIMEOUT_MS = 100
MAX_TIMEOUT_MS = 1000
DEFAULT_TIMEOUT_MS = 300
SENSORS = ("none", "thermocouple", "uv")


class ProtocolError(ValueError):
    """A line that is not a valid flamectl-tcu frame."""


def checksum(body: bytes) -> int:
    c = 0
    for b in body:
        c ^= b
    return c


def encode(body: str) -> bytes:
    """One frame: ``BODY*CK\\n``."""
    raw = body.encode("ascii")
    if b"*" in raw or b"\n" in raw or len(raw) + 4 > MAX_LINE:
        msg = f"cannot frame {body!r}"
        raise ProtocolError(msg)
    return raw + b"*" + f"{checksum(raw):02X}".encode("ascii") + b"\n"


def decode(line: bytes) -> str:
    """The body of one frame (with or without its ``\\n``); ProtocolError if malformed."""
    line = line.rstrip(b"\n").rstrip(b"\r")
    if len(line) + 1 > MAX_LINE:
        msg = "line too long"
        raise ProtocolError(msg)
    body, star, ck = line.rpartition(b"*")
    if not star or len(ck) != 2:
        msg = "no checksum"
        raise ProtocolError(msg)
    try:
        want = int(ck, 16)
    except ValueError as err:
        msg = "bad checksum digits"
        raise ProtocolError(msg) from err
    if checksum(body) != want:
        msg = "checksum mismatch"
        raise ProtocolError(msg)
    if not all(32 <= b < 127 for b in body) or b"*" in body:
        msg = "non-printable bytes"
        raise ProtocolError(msg)
    return body.decode("ascii")


def parse_fields(words: list[str]) -> dict[str, str]:
    """``["gas=1", "ign=0"]`` → ``{"gas": "1", "ign": "0"}`` (words without ``=`` are skipped)."""
    return dict(w.split("=", 1) for w in words if "=" in w)


@dataclass
class UnitEvent:
    """Something the unit did: ``gas_open`` / ``gas_closed`` (with ``reason``) / ``igniter``."""

    t: float
    event: str
    reason: str = ""


@dataclass
class TcuUnit:
    """The unit's logic. ``feed(data, now)`` returns the answer bytes; ``poll(now)`` runs the timer.

    ``sensor`` is the fitted flame sensor (``none`` / ``thermocouple`` / ``uv``); ``flame`` is a
    callable giving its reading (the emulator's "physics").
    """

    timeout_ms: int = DEFAULT_TIMEOUT_MS
    sensor: str = "none"
    flame: Callable[[], bool] = lambda: False
    on_event: Callable[[UnitEvent], None] | None = None
    gas: bool = False
    igniter: bool = False
    last_refresh: float = 0.0
    trip: str = "none"
    events: list[UnitEvent] = field(default_factory=list)
    _buf: bytearray = field(default_factory=bytearray)

    def _emit(self, now: float, event: str, reason: str = "") -> None:
        ev = UnitEvent(now, event, reason)
        self.events.append(ev)
        if self.on_event is not None:
            self.on_event(ev)

    def _close(self, now: float, reason: str) -> None:
        was = self.gas
        self.gas = False
        self.igniter = False
        if was:
            self.trip = reason if reason not in ("host", "CLOSE") else self.trip
            self._emit(now, "gas_closed", reason)

    def deadline(self) -> float | None:
        """When the timer fires if nothing arrives (None while closed)."""
        return self.last_refresh + self.timeout_ms / 1000.0 if self.gas else None

    def poll(self, now: float) -> None:
        """Run the dead-man timer."""
        d = self.deadline()
        if d is not None and now >= d:
            self._close(now, "timeout")

    def feed(self, data: bytes, now: float) -> bytes:
        """Process received bytes (any chunking); returns the answers to send."""
        self.poll(now)
        out = bytearray()
        self._buf.extend(data)
        while True:
            i = self._buf.find(b"\n")
            if i < 0:
                if len(self._buf) > MAX_LINE:
                    self._buf.clear()
                    self._close(now, "bad_frame")
                    out += encode("ERR SYNTAX line too long")
                break
            line = bytes(self._buf[: i + 1])
            del self._buf[: i + 1]
            if line.strip() == b"":
                continue
            out += self._handle(line, now)
        return bytes(out)

    def _flame_str(self) -> str:
        return "-" if self.sensor == "none" else ("1" if self.flame() else "0")

    def _handle(self, line: bytes, now: float) -> bytes:
        try:
            body = decode(line)
        except ProtocolError as err:
            self._close(now, "bad_frame")
            code = "CHECKSUM" if "checksum" in str(err) else "SYNTAX"
            return encode(f"ERR {code} {err}")
        words = body.split()
        if not words:
            self._close(now, "bad_frame")
            return encode("ERR SYNTAX empty")
        cmd, args = words[0].upper(), words[1:]
        if cmd == "HELLO" and not args:
            return encode(f"OK HELLO {PROTOCOL} timeout_ms={self.timeout_ms} sensor={self.sensor}")
        if cmd == "TIMEOUT" and len(args) == 1:
            if self.gas:
                return encode("ERR BUSY gas is open")
            try:
                ms = int(args[0])
            except ValueError:
                return encode("ERR SYNTAX TIMEOUT <ms>")
            if not MIN_TIMEOUT_MS <= ms <= MAX_TIMEOUT_MS:
                return encode(f"ERR RANGE timeout {MIN_TIMEOUT_MS}..{MAX_TIMEOUT_MS} ms")
            self.timeout_ms = ms
            return encode(f"OK TIMEOUT {ms}")
        if cmd == "OPEN" and not args:
            self.last_refresh = now
            if not self.gas:
                self.gas = True
                self.trip = "none"
                self._emit(now, "gas_open", "host")
            return encode("OK OPEN")
        if cmd == "HB" and len(args) == 1 and args[0].isdigit() and int(args[0]) <= 0xFFFF:
            if self.gas:
                self.last_refresh = now
            return encode(
                f"OK HB {args[0]} gas={int(self.gas)} ign={int(self.igniter)} flame={self._flame_str()}"
            )
        if cmd == "IGN" and args in (["0"], ["1"]):
            on = args[0] == "1"
            if on != self.igniter:
                self.igniter = on
                self._emit(now, "igniter", "on" if on else "off")
            return encode(f"OK IGN {args[0]}")
        if cmd == "CLOSE" and not args:
            self._close(now, "host")
            return encode("OK CLOSE")
        if cmd == "STATUS" and not args:
            age = round((now - self.last_refresh) * 1000) if self.gas else -1
            return encode(
                f"OK STATUS gas={int(self.gas)} ign={int(self.igniter)} flame={self._flame_str()} "
                f"age_ms={age} trip={self.trip}"
            )
        self._close(now, "bad_frame")
        if cmd in ("HELLO", "TIMEOUT", "OPEN", "HB", "IGN", "CLOSE", "STATUS"):
            return encode(f"ERR SYNTAX bad arguments for {cmd}")
        return encode(f"ERR UNKNOWN {cmd[:20]}")
