"""The flamectl-tcu torch control unit emulated on a pseudo-terminal (see :mod:`flamectl.io.tcu_protocol`).

:class:`TcuEmulator` opens a pty pair (holding the slave open itself, in raw mode, so a host that
dies is invisible on the line — as with a real serial cable); :attr:`TcuEmulator.port` is the
slave's path (or a symlink you name) that the ``tcu`` backend opens with pyserial. A thread runs
:class:`~flamectl.io.tcu_protocol.TcuUnit` on the master side and its dead-man timer in **wall time**
(``select`` wakes exactly at the timer's deadline), recording every received and sent chunk and
every gas transition with its reason (``host``, ``timeout``, ``bad_frame``), each stamped with
``wall`` (``time.time()``) and ``mono`` (``time.monotonic()``, system-wide on Linux).

Run it as a separate process (so a test can SIGKILL the host that talks to it)::

    python -m flamectl.hardware.emulators.tcu --link /tmp/ttyTCU --record /tmp/tcu.jsonl

It prints the port path as its first stdout line, then one line per gas transition; it runs until
SIGTERM/SIGINT. The record file is JSONL, one object per line, flushed at once::

    {"wall": 1765700000.123, "mono": 5123.4, "event": "rx", "hex": "48422031..."}
    {"wall": ..., "event": "tx", "hex": "..."}
    {"wall": ..., "event": "gas_open", "reason": "host"}
    {"wall": ..., "event": "gas_closed", "reason": "timeout", "since_refresh_s": 0.3001}
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import sys
import threading
import time
from pathlib import Path
from typing import IO, Any

from flamectl.hardware.emulators.pty import PtyPort
from flamectl.io.tcu_protocol import DEFAULT_TIMEOUT_MS, SENSORS, TcuUnit, UnitEvent


class TcuEmulator:
    """See the module docstring. ``flame`` (settable) is what the flame sensor reads."""

    def __init__(
        self,
        *,
        link: str | Path | None = None,
        timeout_ms: int = DEFAULT_TIMEOUT_MS,
        sensor: str = "none",
        record: str | Path | None = None,
        echo: IO[str] | None = None,
    ) -> None:
        if sensor not in SENSORS:
            msg = f"sensor must be one of {SENSORS}"
            raise ValueError(msg)
        self.flame = False
        self.records: list[dict[str, Any]] = []
        self._echo = echo
        self._lock = threading.Lock()
        self._rec_fh = open(record, "a", encoding="utf-8") if record else None  # noqa: SIM115
        self.unit = TcuUnit(
            timeout_ms=timeout_ms,
            sensor=sensor,
            flame=lambda: self.flame,
            on_event=self._unit_event,
        )
        self._pty = PtyPort(link)
        self._master, self._slave = self._pty.master, self._pty.slave
        self.pts, self.link, self.port = self._pty.pts, self._pty.link, self._pty.port
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="tcu-emulator", daemon=True)
        self._thread.start()

    # -- records -----------------------------------------------------------------------------
    def _record(self, event: str, **fields: Any) -> None:
        rec = {
            "wall": round(time.time(), 6),
            "mono": round(time.monotonic(), 6),
            "event": event,
            **fields,
        }
        with self._lock:
            self.records.append(rec)
            if self._rec_fh is not None:
                self._rec_fh.write(json.dumps(rec) + "\n")
                self._rec_fh.flush()
        if self._echo is not None and event not in ("rx", "tx"):
            print(json.dumps(rec), file=self._echo, flush=True)

    def _unit_event(self, ev: UnitEvent) -> None:
        fields: dict[str, Any] = {"reason": ev.reason}
        if ev.event == "gas_closed":
            fields["since_refresh_s"] = round(ev.t - self.unit.last_refresh, 6)
        self._record(ev.event, **fields)

    def of(self, event: str) -> list[dict[str, Any]]:
        with self._lock:
            return [r for r in self.records if r["event"] == event]

    @property
    def gas(self) -> bool:
        return self.unit.gas

    @property
    def rx(self) -> bytes:
        """Every byte received, in order."""
        with self._lock:
            return b"".join(bytes.fromhex(r["hex"]) for r in self.records if r["event"] == "rx")

    def wait_for(self, event: str, timeout_s: float = 5.0, count: int = 1) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            got = self.of(event)
            if len(got) >= count:
                return got[count - 1]
            time.sleep(0.005)
        msg = f"emulator: no {event!r} (#{count}) within {timeout_s} s"
        raise TimeoutError(msg)

    # -- I/O ---------------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            deadline = self.unit.deadline()
            wait = 0.05 if deadline is None else max(0.0, min(0.05, deadline - now))
            try:
                ready, _, _ = select.select([self._master], [], [], wait)
            except (OSError, ValueError):
                return
            now = time.monotonic()
            if not ready:
                self.unit.poll(now)
                continue
            try:
                data = os.read(self._master, 4096)
            except OSError:
                time.sleep(0.005)
                self.unit.poll(time.monotonic())
                continue
            if not data:
                continue
            self._record("rx", hex=data.hex())
            reply = self.unit.feed(data, now)
            if reply:
                self._record("tx", hex=reply.hex())
                with contextlib.suppress(OSError):
                    os.write(self._master, reply)

    def close(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._pty.close()
        if self._rec_fh is not None:
            self._rec_fh.close()

    def __enter__(self) -> TcuEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def main(argv: list[str] | None = None) -> None:
    import argparse

    parser = argparse.ArgumentParser(
        description="Emulate a flamectl-tcu torch control unit on a pty."
    )
    parser.add_argument("--link", help="also expose the port at this path (a symlink)")
    parser.add_argument("--timeout-ms", type=int, default=DEFAULT_TIMEOUT_MS)
    parser.add_argument("--sensor", choices=SENSORS, default="none")
    parser.add_argument(
        "--record", help="append the JSONL record (every byte, every transition) here"
    )
    args = parser.parse_args(argv)
    stop = threading.Event()

    def _stop(signum: int, frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    emu = TcuEmulator(
        link=args.link,
        timeout_ms=args.timeout_ms,
        sensor=args.sensor,
        record=args.record,
        echo=sys.stdout,
    )
    print(emu.port, flush=True)
    try:
        while not stop.is_set():
            stop.wait(0.2)
    finally:
        emu.close()


if __name__ == "__main__":
    main()
