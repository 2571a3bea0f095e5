"""`run-plot --inject person@S` stops the plot the way a person stops a trial: the torch refused
(or the gas closed within 0.5 s of the trip), a `person` reason, a non-zero exit (issue 14's
person-interlock check on a whole plot)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from flamectl.mission.plot_log import read_plot_events

REPO = Path(__file__).resolve().parents[2]
# seed 2's two-weed plot (events.jsonl of this plot on the current timing): the survey ends at
# t = 30.6 s; the robot walks to stop 0 and parks for its flame estimate; that parking burn opens
# the gas at 45.75 s, the flame is confirmed at 46.32 s and the burn ends at 48.62 s. A person
# injected at 47 s walks in while it burns (at 46.5 s the interlock saw them 0.23 s later, in cam0
# at 1.3 m, and closed the gas 0.115 s after the trip). Earlier, before the walk to the stop, the
# person would be left behind out of view; later, the check before the next burn refuses the torch.
ARGS = ["--weeds", "2", "--rows", "1", "--length", "2", "--seed", "2", "--inject", "person@47"]

pytestmark = pytest.mark.slow


def test_an_injected_person_stops_the_plot_with_the_gas_closed(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO), "FLAMECTL_STATE_DIR": str(tmp_path / "state")}
    out = tmp_path / "plots"
    proc = subprocess.run(
        [sys.executable, "-m", "flamectl", "-q", "run-plot", *ARGS, "--out", str(out)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode != 0, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    root = next(out.glob("plot-*"))
    result = json.loads((root / "result.json").read_text())
    assert result["status"] == "stopped"
    assert "person" in result["reason"], result["reason"]
    events = read_plot_events(root)
    assert events[-1]["event"] == "plot_stopped"
    # after the person walked in, the gas either never opened (the check before arming refused)
    # or closed within 0.5 s of the trip; the interlock names the person
    recs = [
        json.loads(ln)
        for f in sorted(root.rglob("events.jsonl"))
        for ln in f.read_text().splitlines()
        if ln.strip()
    ]
    recs.sort(key=lambda e: (e.get("t", 0.0), e.get("wall", 0.0)))
    t_in = next(e["t"] for e in recs if e.get("event") == "fault_injected")
    after = [e for e in recs if e.get("t", 0.0) >= t_in]
    assert any(e.get("event") == "interlock" and e.get("name") == "person" for e in after)
    opened = [e for e in after if e.get("event") == "gas_open"]
    closed = [e for e in after if e.get("event") == "gas_closed" and e.get("trip") == "person"]
    assert len(closed) >= len(opened)
    assert all(e["latency_s"] <= 0.5 for e in closed), closed
    # the person was seen within a second of walking in (mid-burn on the current timing)
    seen = next(
        e["t"] for e in after if e.get("event") == "interlock" and e.get("name") == "person"
    )
    assert seen - t_in <= 1.0, (t_in, seen)
