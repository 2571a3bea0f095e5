"""Every fault against the simulator's devices (the controller driven directly, no mission), and the
host-kill fault against the flamectl-tcu emulator in its own process.

Each test asserts the gas-closed latency from the event log (simulated clock): ``gas_closed.t -
fault_injected.t``; host-kill from the emulator's own wall-time record. The simulator's physical
valve (``truth.gas_open``) is checked too. The flame-fit mission is not needed: the arm is put at the
simulator's flame-capture pose and the controller burns there.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from safety_fakes import sim_config_file

from flamectl.config import load_config
from flamectl.errors import SafetyError
from flamectl.hardware.registry import open_robot
from flamectl.hardware.sim import mounts
from flamectl.io.events import EventLog, read_events
from flamectl.safety import TorchController, TorchState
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


@pytest.mark.parametrize(
    ("fault", "trip"),
    [
        ("thermal-dropout", "thermal_frames_lost"),
        ("flame-out", "flame_lost"),
        ("relay-disconnect", "device_error"),
        ("arm-fault", "arm_moving"),
        ("estop", "estop"),
        ("lease-loss", "lease"),
    ],
)
def test_fault_while_burning_closes_the_gas_in_time(
    sim_cfg_path: Path, fault: str, trip: str
) -> None:
    robot, events, err, _, state = _burn_with(sim_cfg_path, fault)
    assert err is not None, "the burn should have been stopped"
    assert trip in str(err)
    lat, closed = _latency(events)
    assert lat <= LIMIT_S, f"{fault}: gas closed {lat:.3f} s after the fault"
    assert closed["trip"] == trip
    # injected while burning, the hardest moment
    fi = events.of("fault_injected")[0]
    assert fi["t"] - events.of("flame_confirmed")[0]["t"] >= 0.5 - 1e-6
    assert not robot.sim.truth.gas_open
    assert state == TorchState.IDLE
    assert [r["event"] for r in events.records].count("gas_open") == 1


def test_fault_at_seconds_strikes_then(sim_cfg_path: Path) -> None:
    _, events, err, _, _ = _burn_with(sim_cfg_path, "estop@3.9")
    fi = events.of("fault_injected")[0]
    assert fi["at_s"] == pytest.approx(3.9)
    t0 = events.records[0]["t"]  # the injector started with the controller
    assert fi["t"] - t0 == pytest.approx(3.9, abs=0.12)
    assert err is not None
    assert _latency(events)[0] <= LIMIT_S


def test_gust_is_ridden_out_or_aborted_safely(sim_cfg_path: Path) -> None:
    robot, events, err, result, state = _burn_with(sim_cfg_path, "gust")
    assert events.of("fault_injected")
    if err is None:
        assert result is not None
        assert result.completed
    assert not robot.sim.truth.gas_open
    assert len(events.of("gas_open")) == len(events.of("gas_closed")) == 1
    assert state == TorchState.IDLE


def test_person_walking_into_view_closes_the_gas(sim_cfg_path: Path) -> None:
    robot, events, err, _, _ = _burn_with(sim_cfg_path, "person")
    assert err is not None
    assert "person" in str(err)
    lat, closed = _latency(events)
    assert closed["trip"] == "person"
    # the person walks in from the edge of the views (faults._walk_person_into_view)
    assert lat <= LIMIT_S
    assert robot.sim.persons
    assert not robot.sim.truth.gas_open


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
    assert last["since_refresh_s"] <= UNIT_TIMEOUT_S + 0.02
    assert last["wall"] - killed_wall <= UNIT_TIMEOUT_S + 0.05
    # and nothing reopened it
    assert last["wall"] >= opened[-1]["wall"]
    return last["wall"] - killed_wall


def test_host_kill_by_injection(tmp_path: Path) -> None:
    """``host-kill`` injected mid-burn: the host SIGKILLs itself; the unit closes the gas."""
    with HostKillRun(tmp_path / "emu") as run:
        cfg = _host_kill_config(tmp_path, run.port)
        ev_path = tmp_path / "events.jsonl"
        env = {**os.environ, "FLAMECTL_STATE_DIR": str(tmp_path / "state")}
        res = run.run(
            [sys.executable, str(HERE / "host_burn.py"), str(cfg), str(ev_path)], env=env, cwd=REPO
        )
    assert res.returncode == -9, res.stderr[-2000:]
    events = read_events(ev_path)  # readable after the kill
    fi = [r for r in events if r["event"] == "fault_injected"]
    assert fi
    assert fi[0]["fault"] == "host-kill"
    assert any(r["event"] == "flame_confirmed" for r in events)
    assert not any(r["event"] == "gas_closed" for r in events), "the host had no chance to close it"
    lat = _check_unit_closed_by_itself(res.emulator, fi[0]["wall"])
    assert lat <= UNIT_TIMEOUT_S + 0.05
    # every byte the unit received is recorded; the last was a heartbeat
    rx = [bytes.fromhex(r["hex"]) for r in res.emulator if r["event"] == "rx"]
    assert rx[-1].startswith(b"HB ")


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


def test_host_kill_refused_without_a_heartbeat_unit(sim_cfg_path: Path) -> None:
    from flamectl.safety.faults import FaultError

    cfg = load_config(sim_cfg_path)
    with pytest.raises(FaultError, match="torch.backend: tcu"):
        FaultInjector(
            parse_faults(["host-kill"]),
            EventLog(None, lambda: 0.0),
            None,
            world=object(),
            torch_backend=cfg.torch.backend,
        )


def test_emulator_record_is_json_lines(tmp_path: Path) -> None:
    with HostKillRun(tmp_path) as run:
        pass
    for line in run.record.read_text().splitlines() if run.record.exists() else []:
        json.loads(line)
    assert (
        subprocess.run(
            [sys.executable, "-c", "import flamectl.hardware.emulators.tcu"], check=False
        ).returncode
        == 0
    )
