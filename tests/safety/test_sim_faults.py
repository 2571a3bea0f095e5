"""Faults against the simulator's devices with the controller driven directly (no mission): what
the end-to-end tests (test_faults.py, one per fault) cannot set up — a fault at @SECONDS, a
flame-out with a red-hot burner head, a host SIGKILLed from outside, host-kill without a unit.

Latencies come from the event log (simulated clock) and, for host-kill, from the emulator's own
wall-time record. The arm is put at the simulator's flame-capture pose and the controller burns there.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest
from safety_fakes import sim_config_file

from flamectl.config import load_config
from flamectl.errors import SafetyError
from flamectl.hardware.registry import open_robot
from flamectl.hardware.sim import mounts
from flamectl.io.events import EventLog
from flamectl.safety import TorchController
from flamectl.safety.faults import FAULTS, FaultInjector, HostKillRun, parse_faults

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
LIMIT_S = 0.5  # loss of flame / frames / interlock → gas closed (issue #8)
SEED = 2  # the simulator's igniter lights at the first attempt with this seed


@pytest.fixture(scope="module")
def sim_cfg_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return sim_config_file(tmp_path_factory.mktemp("simcfg"))


def _burn_with(cfg_path: Path, spec: str, seconds: float = 6.0):
    cfg = load_config(cfg_path)
    robot = open_robot(cfg, seed=SEED)
    robot.arm.move_joints(mounts.capture_pose_q())
    T = robot.arm.forward_kinematics()
    events = EventLog(None, robot.clock.now)
    err: Exception | None = None
    result = None
    with TorchController.from_config(robot, cfg, events) as c:
        inj = FaultInjector(
            parse_faults([spec]), events, robot.clock, world=robot.sim, torch_backend="sim"
        )
        inj.start()
        inj.attach(c)
        c.arm(T)
        try:
            result = c.burn(seconds)
        except SafetyError as e:
            err = e
        state = c.state
    return robot, events, err, result, state


def _latency(events: EventLog) -> tuple[float, dict]:
    fi = events.of("fault_injected")
    assert len(fi) == 1
    assert fi[0]["fault"] in FAULTS
    closed = [r for r in events.of("gas_closed") if r["t"] >= fi[0]["t"] - 1e-9]
    assert closed, "no gas_closed after the fault"
    return closed[0]["t"] - fi[0]["t"], closed[0]


def test_fault_at_seconds_strikes_then(sim_cfg_path: Path) -> None:
    _, events, err, _, _ = _burn_with(sim_cfg_path, "estop@3.9")
    fi = events.of("fault_injected")[0]
    assert fi["at_s"] == pytest.approx(3.9)
    t0 = events.records[0]["t"]  # the injector started with the controller
    assert fi["t"] - t0 == pytest.approx(3.9, abs=0.12)
    assert err is not None
    assert _latency(events)[0] <= LIMIT_S


def _hot_ticks(c: TorchController, robot: object, n: int) -> None:
    for _ in range(n):
        c.tick()
        robot.sim.torch["burner_K"] = 300.0  # type: ignore[attr-defined]


def test_flame_out_with_a_hot_burner_head(sim_cfg_path: Path) -> None:
    """Hot metal at the nozzle must not pass for a flame (the burner head 300 K above ambient)."""
    cfg = load_config(sim_cfg_path)
    robot = open_robot(cfg, seed=SEED)
    robot.arm.move_joints(mounts.capture_pose_q())
    events = EventLog(None, robot.clock.now)
    with TorchController.from_config(robot, cfg, events) as c:
        c.arm(robot.arm.forward_kinematics())
        c.ignite()
        for _ in range(10):
            c.tick()
        robot.sim.torch["burner_K"] = 300.0
        c.tick()
        events.emit("fault_injected", fault="flame-out")
        robot.sim.inject("flame-out")
        with pytest.raises(SafetyError, match="flame_lost"):
            _hot_ticks(c, robot, 10)
    assert _latency(events)[0] <= LIMIT_S


# -- host-kill: the mission process SIGKILLed mid-burn; the heartbeat unit closes the gas ---------


# The unit timeout for these runs. The protocol default is 0.3 s (tests/safety/test_tcu.py kills a
# light host at that timeout); here the host also runs the simulator, whose thermal renders hold the
# GIL for up to ~0.25 s on a loaded two-core machine, starving the heartbeat thread — a property of
# the test bench, not of the controller — so the unit is configured (TIMEOUT command) to 0.5 s.
UNIT_TIMEOUT_S = 0.5
JITTER_S = 0.1  # the emulator process's own scheduling on a loaded two-core machine


def _host_kill_config(tmp: Path, port: str) -> Path:
    torch = {"backend": "tcu", "port": port, "baud": 115200, "unit_timeout_s": UNIT_TIMEOUT_S}
    return sim_config_file(tmp, torch=torch)


def _check_unit_closed_by_itself(records: list[dict], killed_wall: float) -> float:
    opened = [r for r in records if r["event"] == "gas_open"]
    closed = [r for r in records if r["event"] == "gas_closed"]
    assert opened, "the unit never opened the gas"
    assert closed, "the unit never closed the gas"
    last = closed[-1]
    assert last["reason"] == "timeout", (
        f"closed for {last['reason']!r}, not by the unit's own timer"
    )
    # within the unit timeout of the last heartbeat, and of the kill
    assert last["since_refresh_s"] <= UNIT_TIMEOUT_S + JITTER_S
    assert last["wall"] - killed_wall <= UNIT_TIMEOUT_S + JITTER_S
    # and nothing reopened it
    assert last["wall"] >= opened[-1]["wall"]
    return last["wall"] - killed_wall


def test_host_kill_from_outside(tmp_path: Path) -> None:
    """The host SIGKILLed by someone else mid-burn (no injection hook involved)."""
    with HostKillRun(tmp_path / "emu") as run:
        cfg = _host_kill_config(tmp_path, run.port)
        env = {**os.environ, "FLAMECTL_STATE_DIR": str(tmp_path / "state")}
        cmd = [
            sys.executable,
            str(HERE / "host_burn.py"),
            str(cfg),
            str(tmp_path / "ev.jsonl"),
            "gust@1000",
        ]
        res = run.run(cmd, env=env, cwd=REPO, kill_after_open_s=1.0)
    assert res.returncode == -9
    assert res.killed_wall is not None
    _check_unit_closed_by_itself(res.emulator, res.killed_wall)
    # the host was heartbeating at about 10 Hz until it died
    opened = [r for r in res.emulator if r["event"] == "gas_open"][-1]["wall"]
    hb = [
        r
        for r in res.emulator
        if r["event"] == "rx" and b"HB" in bytes.fromhex(r["hex"]) and r["wall"] > opened
    ]
    gaps = np.diff([r["wall"] for r in hb])
    assert len(hb) >= 5
    assert gaps.max() < UNIT_TIMEOUT_S


def test_host_faults_accepted_with_every_torch_backend() -> None:
    """host-kill / host-freeze need a dead-man outside the process: a flamectl-tcu unit, or the
    torch supervisor process that now drives the relay and simulated torches (issue 16)."""
    from flamectl.safety.faults import FaultError

    for backend in ("sim", "relay", "tcu"):
        for fault in ("host-kill", "host-freeze"):
            FaultInjector(
                parse_faults([fault]), EventLog(None, lambda: 0.0), None, torch_backend=backend
            )
    with pytest.raises(FaultError, match="unknown torch backend"):
        FaultInjector(
            parse_faults(["host-kill"]), EventLog(None, lambda: 0.0), None, torch_backend="gas-can"
        )
