"""The ``flamectl-tcu/2`` wire protocol and the unit's logic (pure: time is passed in).

A torch control unit (a microcontroller board, or flamectl's own supervisor process) drives the
normally-closed gas solenoid and the igniter relay; its **dead-man timer** keeps the gas open only
while the host refreshes it. The full specification, with the reasons for each rule, is
``docs/tcu-protocol.md``; this module is its reference implementation, shared by the host backend
(:mod:`flamectl.hardware.real.tcu`), the pty emulator, the torch supervisor process and the tests.
It lives in the formats layer because both the hardware backends and the safety code speak it.

Framing: one ASCII line ``BODY*CCCC\\n``; ``CCCC`` is CRC-16/CCITT-FALSE of ``BODY``
(``binascii.crc_hqx(body, 0xFFFF)``) as four uppercase hex digits. ``BODY`` is printable ASCII
without ``*``; a whole line is at most :data:`MAX_LINE` bytes. Every host frame starts with a
sequence number ``0..65535``; every answer echoes it: ``<seq> OK <CMD> ...`` / ``<seq> ERR <CODE>
<text>`` (``-`` for the seq of a frame that could not be parsed).

Version 1 (XOR checksum, no sequence numbers) is recognised only to refuse it: a v1 frame gets a
v1-framed ``ERR VERSION`` answer a v1 host prints, and a v2 host that gets a v1 answer says so.
"""

from __future__ import annotations

import binascii
from collections.abc import Callable
from dataclasses import dataclass, field

PROTOCOL = "flamectl-tcu/2"
PROTOCOL_V1 = "flamectl-tcu/1"
MAX_LINE = 80
MIN_TIMEOUT_MS = 100
MAX_TIMEOUT_MS = 1000
DEFAULT_TIMEOUT_MS = 300
MAX_EVIDENCE_MS = 10_000
SEQ_MOD = 0x10000
SENSORS = ("none", "thermocouple", "uv")
COMMANDS = ("HELLO", "TIMEOUT", "EVIDENCE", "OPEN", "HB", "IGN", "CLOSE", "STATUS")


class ProtocolError(ValueError):
    """A line that is not a valid flamectl-tcu frame."""


def crc16(body: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF): catches every 1- and 2-bit error and every
    burst up to 16 bits in a frame, which the v1 XOR byte did not (two flips in one bit column)."""
    return binascii.crc_hqx(body, 0xFFFF)


def encode(body: str) -> bytes:
    """One v2 frame: ``BODY*CCCC\\n``."""
    raw = body.encode("ascii")
    if b"*" in raw or b"\n" in raw or len(raw) + 6 > MAX_LINE:
        msg = f"cannot frame {body!r}"
        raise ProtocolError(msg)
    return raw + b"*" + f"{crc16(raw):04X}".encode("ascii") + b"\n"


def _split(line: bytes, digits: int) -> tuple[bytes, int]:
    line = line.rstrip(b"\n").rstrip(b"\r")
    if len(line) + 1 > MAX_LINE:
        msg = "line too long"
        raise ProtocolError(msg)
    body, star, ck = line.rpartition(b"*")
    if not star or len(ck) != digits:
        msg = "no checksum"
        raise ProtocolError(msg)
    try:
        want = int(ck, 16)
    except ValueError as err:
        msg = "bad checksum digits"
        raise ProtocolError(msg) from err
    if not all(32 <= b < 127 for b in body) or b"*" in body:
        msg = "non-printable bytes"
        raise ProtocolError(msg)
    return body, want


def decode(line: bytes) -> str:
    """The body of one v2 frame (with or without its ``\\n``); ProtocolError if malformed."""
    body, want = _split(line, 4)
    if crc16(body) != want:
        msg = "checksum mismatch"
        raise ProtocolError(msg)
    return body.decode("ascii")


def xor8(body: bytes) -> int:
    c = 0
    for b in body:
        c ^= b
    return c


def encode_v1(body: str) -> bytes:
    """A v1 frame (``BODY*XX\\n``, XOR checksum): only to answer a v1 host that it is refused."""
    raw = body.encode("ascii")
    return raw + b"*" + f"{xor8(raw):02X}".encode("ascii") + b"\n"


def decode_v1(line: bytes) -> str:
    """The body of a valid v1 frame; ProtocolError otherwise (to recognise an old peer)."""
    body, want = _split(line, 2)
    if xor8(body) != want:
        msg = "checksum mismatch"
        raise ProtocolError(msg)
    return body.decode("ascii")


def parse_fields(words: list[str]) -> dict[str, str]:
    """``["gas=1", "ign=0"]`` → ``{"gas": "1", "ign": "0"}`` (words without ``=`` are skipped)."""
    return dict(w.split("=", 1) for w in words if "=" in w)


def seq_newer(seq: int, last: int) -> bool:
    """Whether ``seq`` comes after ``last`` in the 16-bit window (serial-number arithmetic)."""
    return 0 < (seq - last) % SEQ_MOD < SEQ_MOD // 2


@dataclass(frozen=True)
class UnitEvent:
    """Something the unit did: ``gas_open`` / ``gas_closed`` / ``igniter`` (``reason``; ``seq``
    of the frame that caused it, None for the timers)."""

    t: float
    event: str
    reason: str = ""
    seq: int | None = None


@dataclass
class TcuUnit:
    """The unit's logic. ``feed(data, now)`` returns the answer bytes; ``poll(now)`` runs the
    timers. ``flame`` gives the fitted flame sensor's reading (the emulator's "physics").

    Rules (``docs/tcu-protocol.md``): closed at power-up and after every trip; only a fresh,
    valid ``OPEN`` opens; ``OPEN``/``HB`` refresh the dead-man timer; with ``EVIDENCE <ms>`` set
    an ``HB ev=<n>`` whose ``n`` changed must come at least that often; a bad, stale or v1 frame
    closes the gas; the igniter may be on only while the gas is open.
    """

    timeout_ms: int = DEFAULT_TIMEOUT_MS
    sensor: str = "none"
    flame: Callable[[], bool] = lambda: False
    on_event: Callable[[UnitEvent], None] | None = None
    gas: bool = False
    igniter: bool = False
    last_refresh: float = 0.0
    evidence_ms: int = 0
    last_evidence: float = 0.0
    evidence_id: str | None = None
    last_seq: int = 0
    trip: str = "none"
    events: list[UnitEvent] = field(default_factory=list)
    _buf: bytearray = field(default_factory=bytearray)

    def _emit(self, now: float, event: str, reason: str = "", seq: int | None = None) -> None:
        ev = UnitEvent(now, event, reason, seq)
        self.events.append(ev)
        if self.on_event is not None:
            self.on_event(ev)

    def close(self, now: float, reason: str, seq: int | None = None) -> None:
        """Gas closed and igniter off (a trip unless ``reason`` is ``host``)."""
        was = self.gas
        self.gas = False
        if self.igniter:
            self.igniter = False
            self._emit(now, "igniter", "off", seq)
        if was:
            if reason != "host":
                self.trip = reason
            self._emit(now, "gas_closed", reason, seq)

    def deadline(self) -> float | None:
        """When a timer fires if nothing arrives (None while closed)."""
        if not self.gas:
            return None
        d = self.last_refresh + self.timeout_ms / 1000.0
        if self.evidence_ms:
            d = min(d, self.last_evidence + self.evidence_ms / 1000.0)
        return d

    def poll(self, now: float) -> None:
        """Run the dead-man timer (and the evidence timer)."""
        if not self.gas:
            return
        if now >= self.last_refresh + self.timeout_ms / 1000.0:
            self.close(now, "timeout")
        elif self.evidence_ms and now >= self.last_evidence + self.evidence_ms / 1000.0:
            self.close(now, "evidence_stale")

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
                    self.close(now, "bad_frame")
                    out += encode("- ERR SYNTAX line too long")
                break
            line = bytes(self._buf[: i + 1])
            del self._buf[: i + 1]
            if line.strip() == b"":
                continue
            out += self._handle(line, now)
        return bytes(out)

    def _flame_str(self) -> str:
        return "-" if self.sensor == "none" else ("1" if self.flame() else "0")

    def _state_str(self) -> str:
        return f"gas={int(self.gas)} ign={int(self.igniter)} flame={self._flame_str()}"

    def _handle(self, line: bytes, now: float) -> bytes:
        try:
            body = decode(line)
        except ProtocolError as err:
            try:
                decode_v1(line)
            except ProtocolError:
                pass
            else:
                self.close(now, "bad_frame")
                return encode_v1(f"ERR VERSION unit speaks {PROTOCOL}: update flamectl")
            self.close(now, "bad_frame")
            code = "CHECKSUM" if "checksum" in str(err) else "SYNTAX"
            return encode(f"- ERR {code} {err}")
        words = body.split()
        if len(words) < 2 or not words[0].isdigit() or int(words[0]) >= SEQ_MOD:
            self.close(now, "bad_frame")
            return encode("- ERR SYNTAX expected <seq> <command>")
        seq, cmd, args = int(words[0]), words[1].upper(), words[2:]
        if cmd == "HELLO":
            # accepted at any seq and does not move the window: a new host learns `next` here
            if args != [PROTOCOL]:
                self.close(now, "bad_frame", seq)
                return encode(f"{seq} ERR VERSION this unit speaks {PROTOCOL}")
            nxt = (self.last_seq + 1) % SEQ_MOD
            return encode(
                f"{seq} OK HELLO {PROTOCOL} timeout_ms={self.timeout_ms} sensor={self.sensor} "
                f"next={nxt}"
            )
        if not seq_newer(seq, self.last_seq):
            # a duplicated, replayed or reordered frame: a link fault (never reopens the gas)
            self.close(now, "stale", seq)
            return encode(f"{seq} ERR STALE last accepted {self.last_seq}")
        self.last_seq = seq
        return encode(f"{seq} {self._command(seq, cmd, args, now)}")

    def _command(self, seq: int, cmd: str, args: list[str], now: float) -> str:
        if cmd in ("TIMEOUT", "EVIDENCE") and len(args) == 1 and args[0].isdigit():
            if self.gas:
                return "ERR BUSY gas is open"
            ms = int(args[0])
            lo, hi = (MIN_TIMEOUT_MS, MAX_TIMEOUT_MS) if cmd == "TIMEOUT" else (0, MAX_EVIDENCE_MS)
            if not lo <= ms <= hi or (cmd == "EVIDENCE" and 0 < ms < MIN_TIMEOUT_MS):
                return f"ERR RANGE {cmd.lower()} {lo}..{hi} ms"
            if cmd == "TIMEOUT":
                self.timeout_ms = ms
            else:
                self.evidence_ms = ms
            return f"OK {cmd} {ms}"
        if cmd == "OPEN" and not args:
            self.last_refresh = now
            if not self.gas:
                self.gas = True
                self.trip = "none"
                self.last_evidence = now
                self.evidence_id = None
                self._emit(now, "gas_open", "host", seq)
            return "OK OPEN"
        if cmd == "HB" and len(args) <= 1 and all(a.startswith("ev=") for a in args):
            if self.gas:
                self.last_refresh = now
                ev = args[0][3:] if args else None
                if ev is not None and ev != self.evidence_id:
                    self.evidence_id = ev
                    self.last_evidence = now
            return f"OK HB {self._state_str()}"
        if cmd == "IGN" and args in (["0"], ["1"]):
            on = args[0] == "1"
            if on and not self.gas:
                return "ERR BUSY gas is closed (open the gas first)"
            if on != self.igniter:
                self.igniter = on
                self._emit(now, "igniter", "on" if on else "off", seq)
            return f"OK IGN {args[0]}"
        if cmd == "CLOSE" and not args:
            self.close(now, "host", seq)
            return "OK CLOSE"
        if cmd == "STATUS" and not args:
            age = round((now - self.last_refresh) * 1000) if self.gas else -1
            return f"OK STATUS {self._state_str()} age_ms={age} trip={self.trip}"
        self.close(now, "bad_frame", seq)
        if cmd in COMMANDS:
            return f"ERR SYNTAX bad arguments for {cmd}"
        return f"ERR UNKNOWN {cmd[:20]}"
