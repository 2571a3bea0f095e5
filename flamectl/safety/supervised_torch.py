"""The torch as the mission process sees it when a supervisor process switches the gas
(``torch.backend: relay`` and ``sim``): a flamectl-tcu/2 host on a local socket.

:func:`open_relay_torch` / :func:`open_sim_torch` (the registry's factories for those backends)
start :mod:`flamectl.safety.torch_supervisor` once per opened robot — it opens the relay board's
port (or writes the simulated valve) and nothing in this process does — and return a
:class:`SupervisedTorch`: :class:`flamectl.hardware.real.tcu.TcuTorch` over the link, so the
controller drives it exactly like a hardware unit (``OPEN``, ``IGN``, ``HB`` from every tick and
from its watchdog thread, ``CLOSE``), and the supervisor closes the gas by itself when the
heartbeats or the flame evidence stop. ``hardware_watchdog`` stays False (the dead-man is software
on the same computer) and ``supervised`` is True; the controller warns accordingly.

:class:`SupervisedSimTorch` also keeps the simulator world's relay bookkeeping (channel states,
ignition draws, heat marks, the ``relay-disconnect`` fault) in step with the acknowledged
commands, so simulated runs are unchanged; the world's *physical* valve is the supervisor's
valve-state file.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import select
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from flamectl.errors import HardwareError
from flamectl.hardware.real.tcu import ANSWER_TIMEOUT_S, TcuTorch
from flamectl.io.valve_state import ValveFile, create_valve_file

log = logging.getLogger(__name__)

SCRIPT = Path(__file__).with_name("torch_supervisor.py")
START_TIMEOUT_S = 20.0
"""How long the supervisor may take to start and open its actuator (a loaded machine)."""
SIM_EVIDENCE_S = 5.0
"""With a simulated clock a tick's wall time is rendering time (see SIM_WATCHDOG_TIMEOUT_S)."""


class SupervisorLink:
    """The supervisor process and its socket, with pyserial's interface for :class:`TcuTorch`."""

    def __init__(self, args: list[str]) -> None:
        self._sock, child = socket.socketpair()
        self._buf = b""
        try:
            self.proc = subprocess.Popen(
                [sys.executable, str(SCRIPT), "--link-fd", str(child.fileno())]
                + ["--parent", str(os.getpid()), *args],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                pass_fds=(child.fileno(),),
                start_new_session=True,  # a terminal's Ctrl-C goes to the mission, not to it
            )
        finally:
            child.close()
        assert self.proc.stdout is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], START_TIMEOUT_S)
        line = self.proc.stdout.readline().decode(errors="replace").strip() if ready else ""
        if line != "ready":
            self.close()
            why = line.removeprefix("error: ") if line else f"no answer in {START_TIMEOUT_S:g} s"
            msg = f"torch supervisor did not start: {why}"
            raise HardwareError(msg)
        self._sock.settimeout(ANSWER_TIMEOUT_S)

    @property
    def pid(self) -> int:
        return self.proc.pid

    # -- pyserial's interface ----------------------------------------------------------------
    def reset_input_buffer(self) -> None:
        self._buf = b""
        self._sock.setblocking(False)
        try:
            while self._sock.recv(4096):
                pass
        except (BlockingIOError, InterruptedError):
            pass
        finally:
            self._sock.settimeout(ANSWER_TIMEOUT_S)

    def write(self, data: bytes) -> int:
        self._sock.sendall(data)
        return len(data)

    def flush(self) -> None:
        return None

    def readline(self) -> bytes:
        """Up to and including ``\\n``, or what came within the answer timeout."""
        deadline = time.monotonic() + ANSWER_TIMEOUT_S
        while b"\n" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            self._sock.settimeout(left)
            try:
                chunk = self._sock.recv(4096)
            except TimeoutError:
                break
            if not chunk:
                msg = "torch supervisor closed the link"
                raise OSError(msg)
            self._buf += chunk
        line, nl, rest = self._buf.partition(b"\n")
        self._buf = rest
        return line + nl

    # -- control -----------------------------------------------------------------------------
    def control(self, **msg: Any) -> None:
        """One JSON line on the supervisor's control pipe (event log path, robot clock)."""
        if self.proc.stdin is None:
            return
        try:
            self.proc.stdin.write(json.dumps(msg).encode() + b"\n")
            self.proc.stdin.flush()
        except (OSError, ValueError) as err:
            msg_ = f"torch supervisor control pipe: {err}"
            raise HardwareError(msg_) from err

    def close(self) -> None:
        """End the supervisor (it closes the gas on EOF) and wait for it."""
        with contextlib.suppress(OSError):
            self._sock.close()
        if self.proc.stdin is not None:
            with contextlib.suppress(OSError, ValueError):
                self.proc.stdin.close()
        try:
            self.proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        if self.proc.stdout is not None:
            self.proc.stdout.close()


class SupervisedTorch(TcuTorch):
    """A torch whose gas only the supervisor process switches (see the module docstring)."""

    device = "torch supervisor"
    supervised = True

    def __init__(self, link: SupervisorLink, name: str, clock: Any, **kw: Any) -> None:
        self.link = link
        self._clock = clock
        try:
            super().__init__(f"pid {link.pid}, {name}", link, **kw)
        except BaseException:
            link.close()
            raise

    @property
    def hardware_watchdog(self) -> bool:
        return False

    def attach_event_log(self, path: Path | None) -> None:
        """Where the supervisor records the gas it closes by itself (the trial's events.jsonl)."""
        self.link.control(events=str(path) if path is not None else None, t=self._now())

    def _now(self) -> float:
        try:
            return float(self._clock.now())
        except Exception:
            return 0.0

    def heartbeat(self) -> None:
        if self._open:
            self.link.control(t=self._now())
        super().heartbeat()

    def keepalive(self) -> None:
        """The watchdog thread's refresh between ticks: the supervisor's timer only (never the
        simulator world, which belongs to the main thread)."""
        SupervisedTorch.heartbeat(self)

    def close(self) -> None:
        try:
            super().close()
        finally:
            self.link.close()


class SupervisedSimTorch(SupervisedTorch):
    """The simulated torch through the supervisor (world bookkeeping kept in step)."""

    def __init__(
        self, link: SupervisorLink, world: Any, gas_channel: int, igniter_channel: int, **kw: Any
    ) -> None:
        self.world = world
        self.gas_channel = gas_channel
        self.igniter_channel = igniter_channel
        super().__init__(link, "sim", world.clock, **kw)

    @property
    def hardware_watchdog(self) -> bool:
        return bool(self.world.sim.torch_hardware_watchdog)

    def open_gas(self) -> None:
        self.world.get_channel(self.gas_channel)  # a disconnected board: HardwareError first
        super().open_gas()
        self.world.set_channel(self.gas_channel, True)

    def close_gas(self) -> None:
        try:
            super().close_gas()  # the supervisor's valve first, whatever the world says
        finally:
            self.world.set_channel(self.gas_channel, False)

    def set_igniter(self, on: bool) -> None:
        self.world.get_channel(self.igniter_channel)
        super().set_igniter(on)
        self.world.set_channel(self.igniter_channel, on)

    def gas_is_open(self) -> bool:
        self.world.get_channel(self.gas_channel)
        return bool(self.world.gas_valve_open())

    def heartbeat(self) -> None:
        self.world.heartbeat()
        super().heartbeat()

    def flame_sensor(self) -> bool | None:
        if not self.world.sim.torch_flame_sensor:
            return None
        if not self.world.torch["connected"]:
            msg = "torch unit: disconnected (no answer on its port)"
            raise HardwareError(msg)
        return bool(self.world.torch["intensity"] > 0.5)

    def close(self) -> None:
        try:
            if self.world.torch["connected"]:
                self.world.set_channel(self.igniter_channel, False)
                self.world.set_channel(self.gas_channel, False)
        finally:
            try:
                TcuTorch.close_gas(self)
            except HardwareError:
                log.warning("closing the gas through the supervisor failed (it closes on EOF)")
            finally:
                self.link.close()


def _evidence_ms(ctx: Any, simulated: bool) -> int:
    wd = float(getattr(ctx.config.safety, "watchdog_timeout_s", 0.5))
    return round(1000 * max(wd, SIM_EVIDENCE_S if simulated else wd))


def open_sim_torch(section: Any, ctx: Any) -> SupervisedSimTorch:
    """Registry factory for ``torch.backend: sim``: the simulated torch behind a supervisor."""
    world = ctx.world
    if world is None:
        msg = f"{ctx.name}: the simulated torch needs the simulator world"
        raise HardwareError(msg)
    folder = Path(tempfile.mkdtemp(prefix="flamectl-valve-"))
    path = folder / "valve"
    create_valve_file(path)
    try:
        link = SupervisorLink(
            ["--backend", "sim", "--valve", str(path), "--timeout-ms", _timeout_ms(section)]
        )
        world.attach_valve(ValveFile(path))
    finally:
        # both processes hold their mappings; the name is not needed any more
        with contextlib.suppress(OSError):
            path.unlink()
            folder.rmdir()
    return SupervisedSimTorch(
        link,
        world,
        int(section.gas_channel),
        int(section.igniter_channel),
        evidence_ms=_evidence_ms(ctx, True),
    )


def _timeout_ms(section: Any) -> str:
    return str(round(float(section.unit_timeout_s) * 1000))


def open_relay_torch(section: Any, ctx: Any) -> SupervisedTorch:
    """Registry factory for ``torch.backend: relay``: the relay board owned by a supervisor."""
    link = SupervisorLink(
        [
            "--backend",
            "relay",
            "--timeout-ms",
            _timeout_ms(section),
            "--protocol",
            str(section.protocol),
            "--port",
            str(section.port),
            "--baud",
            str(int(section.baud)),
            "--channels",
            str(int(section.relay_channels)),
            "--serial-timeout",
            str(float(section.serial_timeout_s)),
            "--gas-channel",
            str(int(section.gas_channel)),
            "--igniter-channel",
            str(int(section.igniter_channel)),
        ]
    )
    return SupervisedTorch(
        link, str(section.port), ctx.clock, evidence_ms=_evidence_ms(ctx, ctx.world is not None)
    )
