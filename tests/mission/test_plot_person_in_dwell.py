"""A person walking in during a plot's dwell stops the plot with the gas closed within 0.5 s.

Issue 14: the person interlock now leaves out the lit flame's own thin edge (a candidate wholly in
the view's flame probe zone that warms towards the nozzle axis); a person walking into view while
the flame burns must still close the gas at once. The small plot below (seed 0, 2 weeds) skips
w00 (too close to crop, judged before the walk) and flames w01 with the gas open from mission
time 57.4 s to 64.6 s; the fault is injected at 60 s (the simulator's clock, so the moment does
not depend on the machine's load; the test checks that it landed in the dwell)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[2]
ARGS = ["--weeds", "2", "--rows", "1", "--length", "2", "--seed", "0"]
INJECT_S = 60.0
LIMIT_S = 0.5  # person → gas closed

pytestmark = pytest.mark.slow


def _events(root: Path) -> list[dict[str, Any]]:
    out = []
    for f in sorted(root.rglob("events.jsonl")):
        for ln in f.read_text(errors="replace").splitlines():
            if ln.strip():
                out.append(json.loads(ln))
    return sorted(out, key=lambda e: e["t"])


def test_a_person_walking_in_during_a_dwell_stops_the_plot(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO), "FLAMECTL_STATE_DIR": str(tmp_path / "state")}
    out = tmp_path / "plots"
    cmd = [sys.executable, "-m", "flamectl", "-q", "run-plot", *ARGS]
    cmd += ["--inject", f"person@{INJECT_S:g}", "--out", str(out)]
    p = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, timeout=600, check=False)
    assert p.returncode != 0, p.stdout.decode(errors="replace")[-2000:]
    root = next(out.glob("plot-*"))
    result = json.loads((root / "result.json").read_text())
    assert result["status"] == "stopped" and "person" in result["reason"]
    events = _events(root)
    (inj,) = [e for e in events if e["event"] == "fault_injected"]
    # injected while the gas was open for a dwell
    before = [e for e in events if e["t"] <= inj["t"]]
    dwell = [e for e in before if e["event"] == "dwell_start"]
    assert dwell and not any(e["event"] == "weed_end" and e["t"] >= dwell[-1]["t"] for e in before)
    opened = [e for e in before if e["event"] == "gas_open"]
    assert opened and not any(
        e["event"] == "gas_closed" and e["t"] > opened[-1]["t"] for e in before
    )
    closed = [e for e in events if e["event"] == "gas_closed" and e.get("trip") == "person"]
    assert closed, "the person did not close the gas"
    assert closed[0]["t"] - inj["t"] <= LIMIT_S
