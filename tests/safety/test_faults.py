"""``flamectl run-trial --inject FAULT`` end to end, one real ``flamectl`` process per fault.

For each fault: a clear reason and a non-zero exit (gust may succeed), ``events.jsonl`` with
``fault_injected`` (simulated time) and ``gas_closed`` within 0.5 s of it, the trial folder readable
with ``status: aborted``. ``host-kill`` runs the mission with ``torch.backend: tcu`` on the emulator
(in its own process); the mission SIGKILLs itself mid-burn and the emulator's wall-time record shows
the unit closing the gas by itself within its timeout.

The runs are started together (two at a time) by a module fixture, so the file takes ~30 s.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml
from safety_fakes import sim_config_file

from flamectl.config import DEFAULT_CONFIG
from flamectl.io.events import read_events
from flamectl.safety.faults import FAULTS, RIDE_OUT, HostKillRun, parse_fault

REPO = Path(__file__).resolve().parents[2]
FLAMECTL = [sys.executable, "-m", "flamectl"]
SEED = "3"
LIMIT_S = 0.5
UNIT_TIMEOUT_S = 0.5  # see test_sim_faults.py: the simulator's renders starve the heartbeat thread
JITTER_S = 0.1  # the emulator process's own scheduling on a loaded machine
SIM_FAULTS = [
    f for f in FAULTS if f not in ("host-kill", "host-freeze")
]  # host-freeze: test_supervisor.py


@dataclass
class Run:
    fault: str
    returncode: int
    stdout: str
    stderr: str
    out: Path
    emulator: list[dict] | None = None

    @property
    def trial(self) -> Path:
        dirs = sorted(self.out.glob("run-*/trial-001"))
        assert dirs, f"no trial folder under {self.out}\n{self.stderr[-2000:]}"
        return dirs[0]

    def events(self) -> list[dict]:
        return read_events(self.trial / "events.jsonl")

    def result(self) -> dict:
        return json.loads((self.trial / "result.json").read_text())


def _env(tmp: Path) -> dict[str, str]:
    return {**os.environ, "FLAMECTL_STATE_DIR": str(tmp / "state"), "COLUMNS": "200"}


def _run_sim_fault(base: Path, fault: str) -> Run:
    tmp = base / fault
    tmp.mkdir(parents=True)
    cmd = [
        *FLAMECTL,
        "-q",
        "run-trial",
        "-n",
        "1",
        "--seed",
        SEED,
        "-o",
        str(tmp / "out"),
        "--inject",
        fault,
    ]
    cmd += ["-c", str(DEFAULT_CONFIG)]
    p = subprocess.run(
        cmd, capture_output=True, text=True, env=_env(tmp), cwd=REPO, timeout=180, check=False
    )
    return Run(fault, p.returncode, p.stdout, p.stderr, tmp / "out")


def _run_host_kill(base: Path) -> Run:
    tmp = base / "host-kill"
    with HostKillRun(tmp / "emu") as emu:
        torch = {
            "backend": "tcu",
            "port": emu.port,
            "baud": 115200,
            "unit_timeout_s": UNIT_TIMEOUT_S,
        }
        cfg = sim_config_file(tmp, torch=torch)
        # the simulator's default calibration files (the same design values) are fine too
        data = yaml.safe_load(cfg.read_text())
        cfg.write_text(yaml.safe_dump(data))
        cmd = [*FLAMECTL, "-q", "run-trial", "-n", "1", "--seed", SEED, "-o", str(tmp / "out")]
        cmd += ["--inject", "host-kill", "-c", str(cfg)]
        res = emu.run(cmd, env=_env(tmp), cwd=REPO, timeout_s=180)
    return Run("host-kill", res.returncode, res.stdout, res.stderr, tmp / "out", res.emulator)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Run]:
    base = tmp_path_factory.mktemp("faults")
    with ThreadPoolExecutor(max_workers=2) as pool:
        futs = {f: pool.submit(_run_sim_fault, base, f) for f in SIM_FAULTS}
        futs["host-kill"] = pool.submit(_run_host_kill, base)
        return {f: fut.result() for f, fut in futs.items()}


def _fault_and_close(run: Run) -> tuple[dict, dict | None]:
    ev = run.events()
    fi = [r for r in ev if r["event"] == "fault_injected"]
    assert len(fi) == 1, f"{run.fault}: fault_injected logged {len(fi)} times"
    assert fi[0]["fault"] == run.fault
    assert isinstance(fi[0]["t"], float)
    closed = [r for r in ev if r["event"] == "gas_closed" and r["t"] >= fi[0]["t"] - 1e-9]
    return fi[0], closed[0] if closed else None


@pytest.mark.parametrize("fault", [f for f in SIM_FAULTS if f not in RIDE_OUT and f != "person"])
def test_fault_closes_the_gas_and_aborts(runs: dict[str, Run], fault: str) -> None:
    run = runs[fault]
    assert run.returncode != 0, f"{fault}: exit 0\n{run.stdout[-1500:]}"
    fi, closed = _fault_and_close(run)
    # struck while the torch was burning (no @SECONDS)
    ev = run.events()
    assert any(r["event"] == "flame_confirmed" and r["t"] <= fi["t"] for r in ev)
    assert closed is not None, f"{fault}: no gas_closed after the fault"
    assert closed["t"] - fi["t"] <= LIMIT_S, (
        f"{fault}: gas closed {closed['t'] - fi['t']:.3f} s after"
    )
    res = run.result()
    assert res["status"] == "aborted"
    assert res["reason"]
    assert "\n" not in res["reason"]
    # the reason reaches the user
    assert "aborted" in (run.stdout + run.stderr)
    # no gas after the fault
    assert not any(r["event"] == "gas_open" and r["t"] > fi["t"] for r in ev)
    # every gas_open has its gas_closed
    assert sum(r["event"] == "gas_open" for r in ev) == sum(r["event"] == "gas_closed" for r in ev)


def test_person(runs: dict[str, Run]) -> None:
    run = runs["person"]
    assert run.returncode != 0
    fi, closed = _fault_and_close(run)
    ev = run.events()
    res = run.result()
    assert res["status"] == "aborted"
    assert "person" in res["reason"]
    trip = [r for r in ev if r["event"] == "interlock" and r["name"] == "person"]
    assert trip
    assert closed is not None
    assert closed["t"] - fi["t"] <= LIMIT_S  # the person walks in from the edge of the views
    assert not any(r["event"] == "gas_open" and r["t"] > fi["t"] for r in ev)
    assert sum(r["event"] == "gas_open" for r in ev) == sum(r["event"] == "gas_closed" for r in ev)


def test_gust_is_ridden_out_or_aborted_safely(runs: dict[str, Run]) -> None:
    run = runs["gust"]
    _fault_and_close(run)
    ev = run.events()
    res = run.result()
    assert res["status"] in ("ok", "aborted")
    assert (run.returncode == 0) == (res["status"] == "ok")
    assert sum(r["event"] == "gas_open" for r in ev) == sum(r["event"] == "gas_closed" for r in ev)


def test_host_kill(runs: dict[str, Run]) -> None:
    run = runs["host-kill"]
    assert run.returncode == -9, f"not SIGKILLed: {run.returncode}\n{run.stderr[-2000:]}"
    ev = run.events()  # the trial folder stays readable after a SIGKILL
    fi = [r for r in ev if r["event"] == "fault_injected"]
    assert fi
    assert fi[0]["fault"] == "host-kill"
    res = run.result()
    assert res["status"] == "aborted"  # written at creation, never finalised
    assert run.emulator is not None
    closed = [r for r in run.emulator if r["event"] == "gas_closed"]
    opened = [r for r in run.emulator if r["event"] == "gas_open"]
    assert opened
    assert closed
    assert closed[-1]["wall"] >= opened[-1]["wall"]
    assert closed[-1]["reason"] == "timeout"
    assert closed[-1]["since_refresh_s"] <= UNIT_TIMEOUT_S + JITTER_S
    assert closed[-1]["wall"] - fi[0]["wall"] <= UNIT_TIMEOUT_S + JITTER_S


def test_bad_inject_specs_fail_before_anything_moves(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from flamectl.cli.main import app
    from flamectl.errors import ConfigError, FlamectlError

    for spec, needle in (
        ("nope", "unknown fault"),
        ("estop@soon", "SECONDS"),
        ("estop@-1", ">= 0"),
    ):
        r = CliRunner().invoke(
            app, ["run-trial", "-n", "1", "-o", str(tmp_path / "o"), "--inject", spec]
        )
        assert isinstance(r.exception, FlamectlError), r.output
        assert r.exception.exit_code == ConfigError.exit_code  # 3 (2 is usage)
        assert needle in str(r.exception)
        assert not (tmp_path / "o").exists()


def test_parse_fault() -> None:
    assert parse_fault("flame-out").at_s is None
    assert parse_fault(" Estop@2.5 ").name == "estop"
    assert parse_fault("estop@2.5").at_s == 2.5
    assert str(parse_fault("gust@3")) == "gust@3"
