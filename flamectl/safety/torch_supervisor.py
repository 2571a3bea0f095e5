"""The torch supervisor: a software flamectl-tcu unit in its own OS process, the only code that
switches the gas relay (``torch.backend: relay``) or the simulated valve (``torch.backend: sim``).

Why a process: everything in the mission process — the controller, its watchdog thread, the
signal handlers — stops when that process freezes (a vendor binding that holds the GIL while it
blocks, e.g. Unitree's ``unitree_arm_interface``; SIGSTOP; swap death) or dies (SIGKILL, a crash).
A plain relay board has no dead-man timer, so the gas stayed open. This process shares no GIL,
no lock and no memory the mission can hold with the mission; it runs
:class:`flamectl.io.tcu_protocol.TcuUnit` — the same logic as the hardware unit and its emulator —
in wall time and closes the gas

- when no heartbeat came for the unit timeout (``torch.unit_timeout_s``, default 300 ms): the
  mission's watchdog thread refreshes it only while the controller loop is alive, and a frozen
  process refreshes nothing;
- when the flame-evidence counter the heartbeats carry stops advancing for ``EVIDENCE`` ms (the
  controller advances it after every tick whose frames, flame and interlocks were all fine);
- at once when the mission process goes away (EOF on the link or the control pipe, or a new
  parent pid);
- on any bad, stale or old-version frame, and on SIGTERM/SIGINT (it runs in its own session, so a
  Ctrl-C at the terminal reaches the mission, which closes the gas itself).

Link: flamectl-tcu/2 frames on a socketpair inherited as ``--link-fd``; a control pipe on stdin
carries JSON lines from the host (``{"events": PATH}`` — the trial's ``events.jsonl``;
``{"t": SECONDS}`` — the robot clock at the last heartbeat). When this process closes the gas by
itself it appends ``{"t", "event": "gas_closed", "wall", "reason", "trip", "source":
"supervisor", ...}`` to that file as one ``O_APPEND`` write followed by ``fsync``, so the record
is whole and lands even if the mission process never runs again; ``t`` is the robot clock the
host last reported (a frozen simulator's clock does not advance).

Actuators: ``sim`` — the valve-state file (:mod:`flamectl.io.valve_state`) the simulator world
reads; ``relay`` — the relay board (:func:`flamectl.hardware.real.relay.open_relay`), whose port
only this process opens. The gas is switched before the answer is sent, so an ``OK OPEN`` means
the valve is open.

Started by :mod:`flamectl.safety.supervised_torch` (once per opened robot) as
``python .../torch_supervisor.py``: run as a script it imports only the standard library,
``flamectl.io`` and (for a relay board) the relay driver — a fast start, nothing of the mission.
It prints ``ready`` (or ``error: <one line>``) on stdout once its actuator is open.
"""

from __future__ import annotations

import sys

if __name__ == "__main__":  # run as a script: not this folder, but the package root on the path
    import os.path

    sys.path[0] = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import argparse
import contextlib
import json
import os
import select
import signal
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, cast

from flamectl.io.tcu_protocol import DEFAULT_TIMEOUT_MS, TcuUnit, UnitEvent
from flamectl.io.valve_state import ValveFile

if TYPE_CHECKING:
    from flamectl.hardware.interfaces import Relay

POLL_S = 0.05
"""Longest sleep of the loop (it wakes at the timers' deadlines in any case)."""


class Actuator(Protocol):
    def apply(self, gas: bool, igniter: bool) -> None: ...

    def close(self) -> None: ...


class SimValve:
    """The simulated valve: the valve-state file the simulator world reads."""

    def __init__(self, path: Path) -> None:
        self.valve = ValveFile(path, writable=True)
        self.valve.set(gas=False, igniter=False)

    def apply(self, gas: bool, igniter: bool) -> None:
        self.valve.set(gas=gas, igniter=igniter)

    def close(self) -> None:
        self.valve.set(gas=False, igniter=False)
        self.valve.close()


class RelayValve:
    """The gas and igniter relays of a plain relay board (this process owns its port)."""

    def __init__(self, args: argparse.Namespace) -> None:
        from flamectl.hardware.real.relay import open_relay

        # open_relay is typed as the SerialRelay base; every board it returns is a Relay
        self.relay = cast(
            "Relay",
            open_relay(
                args.protocol,
                args.port,
                baud=args.baud,
                channels=args.channels,
                timeout_s=args.serial_timeout,
            ),
        )
        self.gas_ch, self.ign_ch = args.gas_channel, args.igniter_channel
        self.state: tuple[bool, bool] | None = None
        self.apply(False, False)

    def apply(self, gas: bool, igniter: bool) -> None:
        if self.state == (gas, igniter):
            return
        if gas:
            self.relay.set(self.gas_ch, True)
            self.relay.set(self.ign_ch, igniter)
        else:
            self.state = None  # a failed close is retried at the next call
            try:
                self.relay.set(self.gas_ch, False)
            finally:
                self.relay.set(self.ign_ch, False)
        self.state = (gas, igniter)

    def close(self) -> None:
        try:
            self.apply(False, False)
        finally:
            self.relay.close()


class EventsFile:
    """Appends whole fsync'd lines to the trial's events.jsonl (``O_APPEND``: never interleaved
    inside a line with the mission's own appends)."""

    def __init__(self) -> None:
        self.path: str | None = None
        self.t = 0.0

    def emit(self, event: str, **fields: Any) -> None:
        if not self.path:
            return
        rec = {"t": round(self.t, 6), "event": event, "wall": round(time.time(), 3), **fields}
        line = (json.dumps(rec, separators=(", ", ": ")) + "\n").encode("utf-8")
        try:
            fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            try:
                os.write(fd, line)
                os.fsync(fd)
            finally:
                os.close(fd)
        except OSError as err:
            print(f"torch supervisor: cannot log to {self.path}: {err}", file=sys.stderr)


class Supervisor:
    """The loop: link frames → :class:`TcuUnit` → actuator, timers, host liveness."""

    def __init__(
        self, link_fd: int, actuator: Actuator, unit: TcuUnit, parent: int, stopping: list[int]
    ) -> None:
        self.link_fd = link_fd
        self.stopping = stopping
        self.actuator = actuator
        self.unit = unit
        self.parent = parent
        self.events = EventsFile()
        self.stop_reason: str | None = None
        self._control = b""
        self._pending: list[dict[str, Any]] = []
        unit.on_event = self._unit_event

    def _unit_event(self, ev: UnitEvent) -> None:
        if ev.event == "gas_closed" and ev.reason != "host":
            since = round(ev.t - self.unit.last_refresh, 6)
            self._pending.append({"reason": ev.reason, "since_refresh_s": since})

    def _apply(self) -> None:
        """Switch the actuator to the unit's state, then record the closes it made by itself."""
        try:
            self.actuator.apply(self.unit.gas, self.unit.igniter)
        except Exception as err:  # the relay failed: the unit's state follows the valve's
            self.unit.close(time.monotonic(), "actuator")
            print(f"torch supervisor: switching the valve failed: {err}", file=sys.stderr)
            with contextlib.suppress(Exception):
                self.actuator.apply(False, False)
        pending, self._pending = self._pending, []
        for rec in pending:
            self.events.emit(
                "gas_closed",
                reason=f"torch supervisor: {rec['reason']}",
                trip=f"supervisor_{rec['reason']}",
                source="supervisor",
                since_refresh_s=rec["since_refresh_s"],
                pid=os.getpid(),
            )

    def host_lost(self, why: str) -> None:
        self.stop_reason = why
        self.unit.close(time.monotonic(), why)
        self._apply()

    def _on_control(self, data: bytes) -> None:
        self._control += data
        *lines, self._control = self._control.split(b"\n")
        for line in lines:
            try:
                msg = json.loads(line)
            except ValueError:
                continue
            if not isinstance(msg, dict):
                continue
            if "events" in msg:
                self.events.path = msg["events"] if isinstance(msg["events"], str) else None
            if isinstance(msg.get("t"), int | float):
                self.events.t = float(msg["t"])

    def run(self) -> None:
        stdin = sys.stdin.fileno()
        while self.stop_reason is None:
            now = time.monotonic()
            d = self.unit.deadline()
            wait = POLL_S if d is None else max(0.0, min(POLL_S, d - now))
            try:
                ready, _, _ = select.select([self.link_fd, stdin], [], [], wait)
            except InterruptedError:
                continue
            now = time.monotonic()
            self.unit.poll(now)
            self._apply()
            if os.getppid() != self.parent:
                self.host_lost("host_lost")
                break
            if self.stopping:
                self.host_lost(f"signal_{signal.Signals(self.stopping[0]).name}")
                break
            if stdin in ready:
                data = os.read(stdin, 4096)
                if not data:
                    self.host_lost("host_lost")
                    break
                self._on_control(data)
            if self.link_fd in ready:
                try:
                    data = os.read(self.link_fd, 4096)
                except OSError:
                    data = b""
                if not data:
                    self.host_lost("host_lost")
                    break
                reply = self.unit.feed(data, now)
                self._apply()  # the valve first, then the answer that says it is done
                if reply:
                    with contextlib.suppress(OSError):
                        os.write(self.link_fd, reply)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description="flamectl torch supervisor (started by flamectl).")
    p.add_argument("--link-fd", type=int, required=True)
    p.add_argument("--parent", type=int, required=True)
    p.add_argument("--backend", choices=("sim", "relay"), required=True)
    p.add_argument("--timeout-ms", type=int, default=DEFAULT_TIMEOUT_MS)
    p.add_argument("--valve", type=Path, help="valve-state file (sim)")
    p.add_argument("--protocol", default="lcus")
    p.add_argument("--port")
    p.add_argument("--baud", type=int, default=9600)
    p.add_argument("--channels", type=int, default=2)
    p.add_argument("--serial-timeout", type=float, default=0.5)
    p.add_argument("--gas-channel", type=int, default=1)
    p.add_argument("--igniter-channel", type=int, default=2)
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    stopping: list[int] = []

    def _on_signal(signum: int, frame: object) -> None:
        stopping.append(signum)  # the loop wakes within POLL_S and closes the gas

    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGINT, _on_signal)
    try:
        actuator: Actuator = SimValve(args.valve) if args.backend == "sim" else RelayValve(args)
    except Exception as err:
        print(f"error: {err}".replace("\n", " "), flush=True)
        return 4
    unit = TcuUnit(timeout_ms=args.timeout_ms)
    sup = Supervisor(args.link_fd, actuator, unit, args.parent, stopping)
    print("ready", flush=True)
    try:
        sup.run()
    finally:
        sup.host_lost(sup.stop_reason or "supervisor_stopped")
        actuator.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
