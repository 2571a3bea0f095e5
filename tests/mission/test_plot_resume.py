"""run-plot end to end on a small simulated plot, SIGKILLed at several points (after the survey,
mid-dwell with the gas open, at the next weed) and resumed each time: the plot completes and no
weed id has two dwell burns (issue 14's acceptance test)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from flamectl.mission.plot_log import read_plot_events

REPO = Path(__file__).resolve().parents[2]
ARGS = ["--rows", "2", "--length", "1.6", "--weeds", "3", "--seed", "4"]

pytestmark = pytest.mark.slow


def _spawn(tmp: Path, *args: str) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONPATH": str(REPO), "FLAMECTL_STATE_DIR": str(tmp / "state")}
    log = open(tmp / f"log-{time.monotonic_ns()}.txt", "wb")  # noqa: SIM115 - the child owns it
    return subprocess.Popen(
        [sys.executable, "-m", "flamectl", "-q", "run-plot", *args],
        cwd=tmp,
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )


def _lines(path: Path) -> list[dict[str, Any]]:
    out = []
    if not path.exists():
        return out
    for ln in path.read_text(errors="replace").splitlines():
        with contextlib.suppress(json.JSONDecodeError):
            out.append(json.loads(ln))
    return out


def _wait(
    proc: subprocess.Popen[bytes], cond: Callable[[], bool], timeout_s: float = 400.0
) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert proc.poll() is None, "run-plot ended before the kill point"
        assert time.monotonic() < deadline, "kill point not reached"
        time.sleep(0.01)


def _kill(proc: subprocess.Popen[bytes]) -> None:
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


def _dwell_gas_openings(folder: Path) -> int:
    """Gas openings of a weed folder's dwell (after its last non-sighting aim event)."""
    evs = _lines(folder / "events.jsonl")
    n, in_dwell = 0, False
    for e in evs:
        if e.get("event") == "aim":
            in_dwell = not e.get("sighting")
        elif e.get("event") == "gas_open" and in_dwell:
            n += 1
    return n


def test_sigkill_anywhere_then_resume_completes_without_a_second_dwell(tmp_path: Path) -> None:
    out = tmp_path / "plots"
    # 1. killed right after the survey (map written, no gas opened yet)
    p = _spawn(tmp_path, *ARGS, "--out", str(out))
    _wait(p, lambda: any(out.glob("plot-*/events.jsonl")))
    root = next(out.glob("plot-*"))
    ev = root / "events.jsonl"
    _wait(p, lambda: any(e.get("event") == "survey_done" for e in _lines(ev)))
    _kill(p)
    assert json.loads((root / "plot.json").read_text())["map"]["weeds"]

    # 2. resumed, killed mid-dwell: the gas open for the first weed's dwell
    p = _spawn(tmp_path, "--resume", str(root))
    _wait(p, lambda: any(e.get("event") == "dwell_start" for e in _lines(ev)))
    first = next(e for e in _lines(ev) if e.get("event") == "dwell_start")
    folder = root / first["folder"]
    _wait(p, lambda: _dwell_gas_openings(folder) >= 1)
    _kill(p)
    # killed mid-burn with the gas open: the torch supervisor process closes it by itself and
    # records that in the weed's events (it notices the mission's death within its timeout)
    deadline = time.monotonic() + 5.0
    while True:
        gas = [e for e in _lines(folder / "events.jsonl") if e["event"].startswith("gas_")]
        if gas[-1]["event"] == "gas_closed" or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    assert gas[-2]["event"] == "gas_open"
    assert gas[-1]["event"] == "gas_closed" and gas[-1].get("source") == "supervisor", gas[-1]
    n_dwell = _dwell_gas_openings(folder)
    assert n_dwell == 1

    # 3. resumed, killed when the next weed starts
    p = _spawn(tmp_path, "--resume", str(root))
    _wait(
        p,
        lambda: any(
            e.get("event") == "weed_start" and e.get("weed") != first["weed"] for e in _lines(ev)
        ),
    )
    _kill(p)

    # 4. resumed to the end
    p = _spawn(tmp_path, "--resume", str(root))
    assert p.wait(timeout=900) == 0
    result = json.loads((root / "result.json").read_text())
    assert result["status"] == "ok"
    assert result["runs"] == 4
    assert result["weeds_pending"] == []
    events = read_plot_events(root)
    dwells: dict[str, int] = {}
    for e in events:
        if e["event"] == "dwell_start":
            dwells[e["weed"]] = dwells.get(e["weed"], 0) + 1
    assert dwells and max(dwells.values()) == 1, dwells
    assert first["weed"] in dwells
    # and in the weed folders themselves: one dwell gas opening per weed at most
    per_weed: dict[str, int] = {}
    for f in root.glob("weed-*"):
        wid = f.name.split("-")[1]
        per_weed[wid] = per_weed.get(wid, 0) + _dwell_gas_openings(f)
    assert max(per_weed.values()) == 1, per_weed
    # the weed killed mid-dwell is counted as treated (interrupted), never flamed again
    row = next(r for r in result["weeds"] if r["weed"] == first["weed"])
    assert row["outcome"] in ("interrupted", "treated")
    assert result["weeds_treated"] >= 1


def test_a_fault_stops_the_plot_with_its_reason_and_a_non_zero_exit(tmp_path: Path) -> None:
    out = tmp_path / "plots"
    p = _spawn(tmp_path, *ARGS, "--out", str(out), "--inject", "estop@15")
    code = p.wait(timeout=600)
    assert code != 0
    root = next(out.glob("plot-*"))
    result = json.loads((root / "result.json").read_text())
    assert result["status"] == "stopped"
    assert "stop" in result["reason"].lower()
    events = read_plot_events(root)
    assert events[-1]["event"] == "plot_stopped"
    assert not any(e["event"] == "dwell_start" for e in events)
    # every folder the fault stopped is finalised with its reason (readable, resumable)
    for f in root.iterdir():
        if f.is_dir() and (f / "result.json").exists():
            assert json.loads((f / "result.json").read_text())["status"] in ("ok", "aborted")
