"""Issue 20: after any injected fault (and SIGINT/SIGTERM) the terminal shows no traceback at the
default verbosity; every device that could not be closed is one line naming it (for the torch:
whether the gas is known closed and by what), the same line is a ``close_failed`` event, and the
traceback is kept in the trial folder's ``debug.log``.

One real ``flamectl run-trial --trials 1 --seed 7`` process per fault, two at a time (~60 s on
two cores, so marked slow).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

from flamectl.config import DEFAULT_CONFIG
from flamectl.safety.faults import FAULTS, HostKillRun

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
FLAMECTL = [sys.executable, "-m", "flamectl"]
SIM_FAULTS = [f for f in FAULTS if f != "host-kill"]
SIGNALS = ("SIGINT", "SIGTERM")


@dataclass
class Run:
    name: str
    returncode: int
    output: str  # stdout + stderr
    out: Path

    def events(self) -> list[dict]:
        trials = sorted(self.out.glob("run-*/trial-001/events.jsonl"))
        assert trials, f"{self.name}: no trial folder\n{self.output[-2000:]}"
        return [json.loads(line) for line in trials[0].read_text().splitlines() if line.strip()]


def _env(tmp: Path) -> dict[str, str]:
    # wide enough that rich does not wrap a summary line (the test looks for it whole)
    return {**os.environ, "FLAMECTL_STATE_DIR": str(tmp / "state"), "COLUMNS": "1000"}


def _cmd(out: Path, *extra: str) -> list[str]:
    return [*FLAMECTL, "run-trial", "--trials", "1", "--seed", "7", "--out", str(out), *extra]


def _run_fault(base: Path, fault: str) -> Run:
    tmp = base / fault
    tmp.mkdir(parents=True)
    cmd = _cmd(tmp / "out", "--inject", fault, "-c", str(DEFAULT_CONFIG))
    p = subprocess.run(
        cmd, capture_output=True, text=True, env=_env(tmp), cwd=REPO, timeout=240, check=False
    )
    return Run(fault, p.returncode, p.stdout + p.stderr, tmp / "out")


def _run_signal(base: Path, name: str) -> Run:
    """The run signalled while the torch burns (the first gas_open in its event log)."""
    tmp = base / name
    tmp.mkdir(parents=True)
    cmd = _cmd(tmp / "out", "-c", str(DEFAULT_CONFIG))
    p = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=_env(tmp), cwd=REPO
    )
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and p.poll() is None:
        logs = list((tmp / "out").glob("run-*/trial-001/events.jsonl"))
        if logs and '"gas_open"' in logs[0].read_text():
            break
        time.sleep(0.05)
    p.send_signal(getattr(signal, name))
    output, _ = p.communicate(timeout=120)
    return Run(name, p.returncode, output, tmp / "out")


def _run_host_kill(base: Path) -> Run:
    """host-kill needs a torch control unit: the emulator, as ``tests/safety/test_faults.py``."""
    from flamectl.hardware.sim import mounts

    tmp = base / "host-kill"
    tmp.mkdir(parents=True)
    mounts.write_calibration_files(tmp / "calib")
    data = yaml.safe_load(DEFAULT_CONFIG.read_text())
    for cam in ("cam0", "cam1", "rgbd"):
        data["cameras"][cam]["calibration"] = str(tmp / "calib" / f"{cam}.yaml")
    data["arm"]["calibration"] = str(tmp / "calib" / "arm.yaml")
    with HostKillRun(tmp / "emu") as emu:
        data["torch"].update(
            {"backend": "tcu", "port": emu.port, "baud": 115200, "unit_timeout_s": 0.5}
        )
        cfg = tmp / "config.yaml"
        cfg.write_text(yaml.safe_dump(data))
        cmd = _cmd(tmp / "out", "--inject", "host-kill", "-c", str(cfg))
        res = emu.run(cmd, env=_env(tmp), cwd=REPO, timeout_s=240)
    return Run("host-kill", res.returncode, res.stdout + res.stderr, tmp / "out")


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Run]:
    base = tmp_path_factory.mktemp("close")
    with ThreadPoolExecutor(max_workers=2) as pool:
        futs = {f: pool.submit(_run_fault, base, f) for f in SIM_FAULTS}
        futs.update({s: pool.submit(_run_signal, base, s) for s in SIGNALS})
        futs["host-kill"] = pool.submit(_run_host_kill, base)
        return {k: fut.result() for k, fut in futs.items()}


@pytest.mark.parametrize("name", [*FAULTS, *SIGNALS])
def test_no_traceback_and_one_line_per_device(runs: dict[str, Run], name: str) -> None:
    run = runs[name]
    assert "Traceback" not in run.output, f"{name}: a traceback on the terminal\n{run.output}"
    if name == "host-kill":
        assert run.returncode == -9  # SIGKILLed: nothing more to say, the unit closed the gas
        return
    assert run.returncode != 0 or name == "gust", f"{name}: exit 0\n{run.output[-1500:]}"
    ev = run.events()
    assert ev[-1]["event"] == "trial_end"  # the close summary is recorded before the end
    for rec in (r for r in ev if r["event"] == "close_failed"):
        assert rec["device"] in rec["summary"]
        assert rec["summary"] in run.output  # the very same line on the terminal
        if rec["device"] == "torch":
            assert "gas" in rec["summary"]
        debug_log = next(run.out.glob("run-*/trial-001/debug.log"))
        assert f"closing the {rec['device']}" in debug_log.read_text()


def test_relay_disconnect_names_the_torch_and_how_the_gas_closed(runs: dict[str, Run]) -> None:
    run = runs["relay-disconnect"]
    failed = [r for r in run.events() if r["event"] == "close_failed"]
    assert [r["device"] for r in failed] == ["torch"]
    summary = failed[0]["summary"]
    assert "could not close the torch (close_gas): torch relay: board disconnected" in summary
    # the controller's close was not acknowledged either: only the valve's spring closed it
    assert "gas not confirmed closed" in summary
    assert "normally-closed valve" in summary
    traceback = next(run.out.glob("run-*/trial-001/debug.log")).read_text()
    assert "Traceback" in traceback
    assert "HardwareError: torch relay: board disconnected" in traceback


def test_traceback_at_vv(tmp_path: Path) -> None:
    """-vv (debug) shows the close failure's traceback on the terminal too."""
    cmd = [*FLAMECTL, "-vv", *_cmd(tmp_path / "out", "--inject", "relay-disconnect")[3:]]
    p = subprocess.run(
        cmd, capture_output=True, text=True, env=_env(tmp_path), cwd=REPO, timeout=240, check=False
    )
    assert p.returncode != 0
    assert "Traceback" in p.stdout + p.stderr
    assert "could not close the torch" in p.stdout + p.stderr
