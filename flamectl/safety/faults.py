"""Fault injection for ``flamectl run-trial --inject FAULT[@SECONDS]`` (simulator).

A spec is ``NAME`` or ``NAME@SECONDS``: with ``@SECONDS`` the fault strikes that many seconds (robot
clock) after the trial started; without, it strikes while the torch is burning — the hardest moment —
:data:`BURN_STRIKE_DELAY_S` after the flame was confirmed. The injection is logged first, as
``{"event": "fault_injected", "fault": NAME, "t": ...}`` (simulated time), then applied through the
simulator world's ``world.inject(NAME)`` hook — except the faults of this process itself
(:data:`HOST_FAULTS`): ``host-kill`` SIGKILLs it, ``host-freeze`` freezes it for
:data:`HOST_FREEZE_S` in a native call holding the GIL. Then the dead-man outside the process must
close the gas within its unit timeout: a flamectl-tcu unit (``torch.backend: tcu``, or its
emulator, whose record shows it), or, with a relay or simulated torch, the torch supervisor
process, which logs its own ``gas_closed`` (``source: supervisor``) to the same ``events.jsonl``.

Wiring (the trial runner)::

    injector = FaultInjector(parse_faults(specs), events, robot.clock, world=robot.sim,
                             torch_backend=config.torch.backend)
    injector.start()                 # t = 0 of @SECONDS
    injector.attach(controller)      # polled at every controller tick (and arm/ignite)
    ...                              # the runner may also call injector.poll() in its own loops

:class:`HostKillRun` orchestrates the host-kill test: the emulator in its own process, the mission in
another (killed by the injection, or from outside), and the emulator's wall-time record.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flamectl.errors import ConfigError, FlamectlError
from flamectl.io.events import EventLog

FAULTS: dict[str, str] = {
    "thermal-dropout": "a thermal camera stops delivering frames",
    "flame-out": "the flame is blown out (the gas keeps flowing)",
    "relay-disconnect": "the torch's relay board / control unit is unplugged",
    "arm-fault": "the arm faults and leaves its commanded pose",
    "estop": "the E-stop is pressed",
    "lease-loss": "the Spot lease is lost",
    "gust": "a sudden strong wind gust",
    "person": "a warm, person-shaped object walks into view (ahead of the nozzle, from the side)",
    "host-kill": (
        "the mission process is SIGKILLed (the heartbeat unit or the torch supervisor must close "
        "the gas)"
    ),
    "host-freeze": (
        "the mission process freezes in a native call that holds the GIL for 5 s (the torch "
        "supervisor process or the heartbeat unit must close the gas)"
    ),
}
"""Every fault and what it does."""

HOST_FAULTS = frozenset({"host-kill", "host-freeze"})
"""Faults of the mission process itself (no simulator hook; the gas is closed from outside)."""

SUPERVISED_BACKENDS = ("sim", "relay")
"""Torch backends switched by the torch supervisor process."""

RIDE_OUT = frozenset({"gust"})
"""Faults the controller may ride out (the trial may still succeed); all others must abort."""

BURN_STRIKE_DELAY_S = 0.5
"""Without ``@SECONDS``: strike this long after the flame was confirmed."""

HOST_FREEZE_S = 5
"""``host-freeze``: seconds the whole mission process stands still (every thread: GIL held)."""


def freeze_process(seconds: int = HOST_FREEZE_S) -> None:
    """Freeze this process the way a blocking vendor binding does (Unitree's
    ``unitree_arm_interface`` spins in C++ without releasing the GIL): libc ``sleep`` called
    through :class:`ctypes.PyDLL`, which — unlike ``CDLL`` — keeps the GIL during the call, so no
    other Python thread (the controller's watchdog, its heartbeats) runs either."""
    import ctypes

    ctypes.PyDLL(None).sleep(int(seconds))


class FaultError(ConfigError):
    """A bad ``--inject`` spec or a fault that cannot be injected in this setup."""


@dataclass(frozen=True)
class FaultSpec:
    """``name`` (a key of :data:`FAULTS`) and ``at_s`` (None: while burning)."""

    name: str
    at_s: float | None = None

    def __str__(self) -> str:
        return self.name if self.at_s is None else f"{self.name}@{self.at_s:g}"


def parse_fault(spec: str) -> FaultSpec:
    """``"flame-out"`` / ``"estop@12.5"`` → :class:`FaultSpec`; FaultError (one line) otherwise."""
    raw = spec.strip()
    name, at, sec = raw.partition("@")
    name = name.strip().lower()
    if name not in FAULTS:
        msg = f"--inject {spec!r}: unknown fault {name!r} (known: {', '.join(FAULTS)})"
        raise FaultError(msg)
    if not at:
        return FaultSpec(name)
    try:
        t = float(sec)
    except ValueError as err:
        msg = f"--inject {spec!r}: expected FAULT@SECONDS with a number of seconds, got {sec!r}"
        raise FaultError(msg) from err
    if not (t >= 0 and t < 1e6):  # also rejects NaN
        msg = f"--inject {spec!r}: SECONDS must be a finite number >= 0"
        raise FaultError(msg)
    return FaultSpec(name, t)


def parse_faults(specs: Sequence[str] | None) -> list[FaultSpec]:
    out = [parse_fault(s) for s in (specs or [])]
    names = [f.name for f in out]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        msg = f"--inject: {', '.join(sorted(dup))} given more than once"
        raise FaultError(msg)
    return out


@dataclass
class FaultInjector:
    """Schedules, logs and applies faults (see the module docstring)."""

    faults: list[FaultSpec]
    events: EventLog
    clock: Any
    world: Any = None
    torch_backend: str | None = None
    kill: Callable[[int, int], None] = os.kill
    freeze: Callable[[], None] = freeze_process
    burn_delay_s: float = BURN_STRIKE_DELAY_S
    t0: float | None = None
    injected: list[FaultSpec] = field(default_factory=list)
    _controller: Any = None

    def __post_init__(self) -> None:
        for f in self.faults:
            if f.name in HOST_FAULTS:
                # every torch backend has a dead-man outside this process: the flamectl-tcu unit,
                # or the torch supervisor process (relay, sim)
                if self.torch_backend not in (None, *SUPERVISED_BACKENDS, "tcu"):
                    msg = f"--inject {f}: unknown torch backend {self.torch_backend!r}"
                    raise FaultError(msg)
            elif self.world is None or not hasattr(self.world, "inject"):
                msg = f"--inject {f}: fault injection needs the simulator (no simulated world here)"
                raise FaultError(msg)

    @property
    def pending(self) -> list[FaultSpec]:
        return [f for f in self.faults if f not in self.injected]

    def start(self, t0: float | None = None) -> None:
        """Set the trial's t = 0 (for ``@SECONDS``)."""
        self.t0 = self.clock.now() if t0 is None else t0

    def attach(self, controller: Any) -> None:
        """Poll at every tick of ``controller`` (a :class:`TorchController`)."""
        self._controller = controller
        controller.add_tick_hook(lambda c: self.poll())

    def poll(self) -> list[FaultSpec]:
        """Strike every fault that is due now; returns those struck."""
        if self.t0 is None:
            self.start()
        assert self.t0 is not None
        now = self.clock.now()
        struck = []
        for f in self.pending:
            if f.at_s is not None:
                due = now - self.t0 >= f.at_s - 1e-9
            else:
                c = self._controller
                since = getattr(c, "burning_since", None) if c is not None else None
                due = since is not None and now - since >= self.burn_delay_s - 1e-9
            if due:
                self.strike(f)
                struck.append(f)
        return struck

    def strike(self, f: FaultSpec) -> None:
        """Log the injection (fsync'd), then apply it."""
        self.injected.append(f)
        self.events.emit(
            "fault_injected", fault=f.name, at_s=f.at_s, description=FAULTS[f.name], pid=os.getpid()
        )
        if f.name == "host-kill":
            self.kill(os.getpid(), signal.SIGKILL)
            return
        if f.name == "host-freeze":
            self.freeze()
            return
        try:
            if f.name == "person" and _walk_person_into_view(self.world):
                return
            self.world.inject(f.name)
        except FlamectlError:
            raise
        except Exception as err:
            msg = f"injecting {f.name} failed: {err}"
            raise FaultError(msg) from err


PERSON_AHEAD_M = 0.8
PERSON_SIDE_M = 0.3
PERSON_WALK_M = 0.7


def _walk_person_into_view(world: Any) -> bool:
    """``person`` in the simulator: a person walks :data:`PERSON_WALK_M` sideways to a spot
    :data:`PERSON_AHEAD_M` ahead of the nozzle along the flame and :data:`PERSON_SIDE_M` beside it,
    i.e. into both thermal views within a few frames, so the fault still strikes during the burn.
    False if the world cannot place people (then ``world.inject("person")`` is used)."""
    if not (hasattr(world, "add_person") and hasattr(world, "T_world_nozzle")):
        return False
    import numpy as np

    T = np.asarray(world.T_world_nozzle(), dtype=np.float64)
    d = T[:3, 2].copy()
    d[2] = 0.0
    n = float(np.linalg.norm(d))
    d = d / n if n > 1e-6 else np.array([1.0, 0.0, 0.0])
    side = np.array([-d[1], d[0], 0.0])
    goal = T[:3, 3] + PERSON_AHEAD_M * d + PERSON_SIDE_M * side
    start = goal + PERSON_WALK_M * side
    world.add_person(start[:2], goal[:2])
    return True


# --------------------------------------------------------------------------------------------
# host-kill orchestration


def read_jsonl_file(path: Path) -> list[dict[str, Any]]:
    if not path.is_file():
        return []
    out = []
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(rec, dict):
            out.append(rec)
    return out


def _closed_after_open(records: list[dict[str, Any]]) -> bool:
    opened = [r["mono"] for r in records if r["event"] == "gas_open"]
    if not opened:
        return True  # never opened: nothing to wait for
    return any(r["event"] == "gas_closed" and r["mono"] >= opened[-1] for r in records)


@dataclass
class HostKillResult:
    returncode: int
    emulator: list[dict[str, Any]]
    killed_wall: float | None
    stdout: str
    stderr: str

    def of(self, event: str) -> list[dict[str, Any]]:
        return [r for r in self.emulator if r["event"] == event]


class HostKillRun:
    """The tcu emulator in its own process, for a host that will be SIGKILLed.

    ``with HostKillRun(tmp) as run: run.port`` is the pty path to put in ``torch.port``;
    :meth:`run` starts the host command and, with ``kill_after_open_s``, SIGKILLs it that long
    (wall) after the emulator saw the gas open (otherwise the command is expected to be killed by
    ``--inject host-kill``). The result carries the emulator's wall-time record.
    """

    def __init__(self, workdir: Path, *, timeout_ms: int = 300) -> None:
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.link = self.workdir / "ttyTCU"
        self.record = self.workdir / "tcu-record.jsonl"
        self.timeout_ms = timeout_ms
        self._proc: subprocess.Popen[str] | None = None
        self.port = str(self.link)

    def __enter__(self) -> HostKillRun:
        cmd = [sys.executable, "-m", "flamectl.hardware.emulators.tcu", "--link", str(self.link)]
        cmd += ["--record", str(self.record), "--timeout-ms", str(self.timeout_ms)]
        self._proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
        assert self._proc.stdout is not None
        line = self._proc.stdout.readline().strip()
        if line != str(self.link):
            self.close()
            msg = f"tcu emulator did not start (said {line!r})"
            raise RuntimeError(msg)
        return self

    def records(self) -> list[dict[str, Any]]:
        return read_jsonl_file(self.record)

    def run(
        self,
        cmd: Sequence[str],
        *,
        env: dict[str, str] | None = None,
        timeout_s: float = 90.0,
        kill_after_open_s: float | None = None,
        cwd: Path | None = None,
    ) -> HostKillResult:
        host = subprocess.Popen(
            list(cmd), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=cwd
        )
        killed = None
        deadline = time.monotonic() + timeout_s
        if kill_after_open_s is not None:
            while time.monotonic() < deadline and host.poll() is None:
                if any(r["event"] == "gas_open" for r in self.records()):
                    time.sleep(kill_after_open_s)
                    killed = time.time()
                    host.send_signal(signal.SIGKILL)
                    break
                time.sleep(0.01)
        try:
            out, err = host.communicate(timeout=max(1.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            host.kill()
            out, err = host.communicate()
        # let the unit's timer run out: wait for it to record the gas closed (or give up)
        give_up = time.monotonic() + max(2.0, 4 * self.timeout_ms / 1000)
        recs = self.records()
        while time.monotonic() < give_up and not _closed_after_open(recs):
            time.sleep(0.02)
            recs = self.records()
        time.sleep(0.05)
        return HostKillResult(host.returncode, self.records(), killed, out, err)

    def close(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(5)
            except subprocess.TimeoutExpired:
                self._proc.kill()

    def __exit__(self, *exc: object) -> None:
        self.close()
