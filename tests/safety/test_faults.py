"""``flamectl run-trial`` end to end under every fault and signal, one real ``flamectl`` process
each, started together (two at a time) by one module fixture; the assertions of each run's subject
are grouped below.

- Each fault: a clear reason and a non-zero exit (gust may succeed), ``events.jsonl`` with
  ``fault_injected`` (simulated time) and ``gas_closed`` within 0.5 s of it, the trial folder
  readable with ``status: aborted``. ``host-kill`` runs the mission with ``torch.backend: tcu`` on
  the emulator (in its own process); the mission SIGKILLs itself mid-burn and the emulator's
  wall-time record shows the unit closing the gas by itself within its timeout. ``host-freeze``
  (a native call holding the GIL for 5 s): the torch supervisor process closes the gas.
- SIGTERM / SIGINT while the torch burns: the gas closed first, then the folder finalised, and the
  run stops (no next trial).
- Issue 20: after any fault or signal the terminal shows no traceback at the default verbosity;
  every device that could not be closed is one line naming it (for the torch: whether the gas is
  known closed and by what), the same line is a ``close_failed`` event, and the traceback is kept
  in the trial folder's ``debug.log``; ``-vv`` shows it on the terminal too.

The runs are at the default verbosity (the terminal is one of the subjects), seed 3. Before, four
files ran 23 such processes for these assertions (this file at ``-q``, the issue-20 file at seed
7, the signal and host-freeze tests of ``test_trial.py`` and ``test_supervisor.py``); each run
here serves every assertion about it.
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
from safety_fakes import sim_config_file

from flamectl.config import DEFAULT_CONFIG
from flamectl.io.events import read_events
from flamectl.mission.trialdir import read_trial
from flamectl.safety.faults import FAULTS, RIDE_OUT, HostKillRun, parse_fault

# the runs fixture counts against its first test's timeout: 13 runs, ~2 min on an idle 2-core host
pytestmark = [pytest.mark.slow, pytest.mark.timeout(1500)]

REPO = Path(__file__).resolve().parents[2]
FLAMECTL = [sys.executable, "-m", "flamectl"]
SEED = "3"
LIMIT_S = 0.5
UNIT_TIMEOUT_S = 0.5  # see test_sim_faults.py: the simulator's renders starve the heartbeat thread
JITTER_S = 0.1  # the emulator process's own scheduling on a loaded machine
SIM_FAULTS = [f for f in FAULTS if f not in ("host-kill", "host-freeze")]
SIGNALS = ("SIGINT", "SIGTERM")
VV = "relay-disconnect -vv"  # the run whose traceback the terminal shows


@dataclass
class Run:
    fault: str
    returncode: int
    stdout: str
    stderr: str
    out: Path
    emulator: list[dict] | None = None

    @property
    def output(self) -> str:
        return self.stdout + self.stderr

    @property
    def trial(self) -> Path:
        dirs = sorted(self.out.glob("run-*/trial-001"))
        assert dirs, f"{self.fault}: no trial folder under {self.out}\n{self.output[-2000:]}"
        return dirs[0]

    def events(self) -> list[dict]:
        return read_events(self.trial / "events.jsonl")

    def result(self) -> dict:
        return json.loads((self.trial / "result.json").read_text())


def _env(tmp: Path) -> dict[str, str]:
    # wide enough that rich does not wrap a summary line (the issue-20 tests look for it whole)
    return {**os.environ, "FLAMECTL_STATE_DIR": str(tmp / "state"), "COLUMNS": "1000"}


def _cmd(out: Path, *extra: str, trials: int = 1) -> list[str]:
    return [*FLAMECTL, *extra, "run-trial", "-n", str(trials), "--seed", SEED, "-o", str(out)]


def _run_fault(base: Path, fault: str, *flags: str, name: str | None = None) -> Run:
    tmp = base / (name or fault).replace(" ", "")
    tmp.mkdir(parents=True)
    cmd = [*_cmd(tmp / "out", *flags), "--inject", fault, "-c", str(DEFAULT_CONFIG)]
    p = subprocess.run(
        cmd, capture_output=True, text=True, env=_env(tmp), cwd=REPO, timeout=300, check=False
    )
    return Run(name or fault, p.returncode, p.stdout, p.stderr, tmp / "out")


def _run_signal(base: Path, name: str) -> Run:
    """A two-trial run signalled while the torch burns (the first gas_open in its event log)."""
    tmp = base / name
    tmp.mkdir(parents=True)
    cmd = [*_cmd(tmp / "out", trials=2), "-c", str(DEFAULT_CONFIG)]
    p = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(tmp),
        cwd=REPO,
    )
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and p.poll() is None:
            logs = list((tmp / "out").glob("run-*/trial-001/events.jsonl"))
            if logs and '"gas_open"' in logs[0].read_text():
                break
            time.sleep(0.05)
        p.send_signal(getattr(signal, name))
        stdout, stderr = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    return Run(name, p.returncode, stdout, stderr, tmp / "out")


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
        cmd = [*_cmd(tmp / "out"), "--inject", "host-kill", "-c", str(cfg)]
        res = emu.run(cmd, env=_env(tmp), cwd=REPO, timeout_s=240)
    return Run("host-kill", res.returncode, res.stdout, res.stderr, tmp / "out", res.emulator)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Run]:
    base = tmp_path_factory.mktemp("faults")
    with ThreadPoolExecutor(max_workers=2) as pool:
        # the runs judged by wall-clock latency first (host-kill's unit, host-freeze's supervisor)
        futs = {"host-kill": pool.submit(_run_host_kill, base)}
        futs["host-freeze"] = pool.submit(_run_fault, base, "host-freeze")
        futs.update({f: pool.submit(_run_fault, base, f) for f in SIM_FAULTS})
        futs.update({s: pool.submit(_run_signal, base, s) for s in SIGNALS})
        futs[VV] = pool.submit(_run_fault, base, "relay-disconnect", "-vv", name=VV)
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
    assert "aborted" in run.output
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


def test_host_freeze(runs: dict[str, Run]) -> None:
    """``--inject host-freeze``: a native call holding the GIL for 5 s; the torch supervisor
    process closes the gas within 0.5 s of wall time and records it."""
    run = runs["host-freeze"]
    assert run.returncode != 0, run.stdout[-2000:]
    ev = run.events()
    fi = [r for r in ev if r["event"] == "fault_injected"]
    assert len(fi) == 1 and fi[0]["fault"] == "host-freeze"
    assert any(r["event"] == "flame_confirmed" and r["t"] <= fi[0]["t"] for r in ev)
    sup = [r for r in ev if r["event"] == "gas_closed" and r.get("source") == "supervisor"]
    assert len(sup) == 1, "the supervisor did not record closing the gas"
    latency = sup[0]["wall"] - fi[0]["wall"]
    print(f"host-freeze: supervisor closed the gas {latency:.3f} s after the freeze began")
    assert 0 < latency <= LIMIT_S, f"closed {latency:.3f} s after the freeze began"
    assert sup[0]["reason"] == "torch supervisor: timeout"
    # the mission stood still meanwhile: its next event comes after the freeze
    later = [r for r in ev if r["wall"] > fi[0]["wall"] and r.get("source") != "supervisor"]
    assert later and later[0]["wall"] - fi[0]["wall"] >= 4.5
    assert not any(r["event"] == "gas_open" and r["wall"] > fi[0]["wall"] for r in ev)
    assert run.result()["status"] == "aborted"
    assert "aborted" in run.output


@pytest.mark.parametrize("name", SIGNALS)
def test_signal_while_burning_closes_the_gas_first_and_finalises(
    runs: dict[str, Run], name: str
) -> None:
    run = runs[name]
    assert run.returncode != 0
    rec = read_trial(run.trial)
    assert rec.result["status"] == "aborted"
    assert name in rec.result["reason"]
    names = [e["event"] for e in rec.events]
    assert "gas_open" in names, "the torch never lit"
    last_open = len(names) - 1 - names[::-1].index("gas_open")
    closes = [i for i, n in enumerate(names) if n == "gas_closed" and i > last_open]
    assert closes, "the gas was not closed after it opened"
    assert closes[0] < names.index("aborted")  # torch off first, then the folder finalised
    assert not list(run.out.glob("run-*/trial-002"))  # the run stopped: no next trial


# -- issue 20: the terminal after a fault or a signal -----------------------------------------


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


def test_traceback_at_vv(runs: dict[str, Run]) -> None:
    """-vv (debug) shows the close failure's traceback on the terminal too."""
    run = runs[VV]
    assert run.returncode != 0
    assert "Traceback" in run.output
    assert "could not close the torch" in run.output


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
