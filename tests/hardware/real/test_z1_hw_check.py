"""`flamectl hw check` with the arm on the Z1 backend (the fake binding), everything else simulated:
the arm opens, answers, and is closed at the controller's startFlat pose in PASSIVE."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flamectl.hardware.kinematics import z1 as kin

REPO = Path(__file__).resolve().parents[3]
FAKE_SDK = Path(__file__).resolve().parent / "fake_z1_sdk"

pytestmark = pytest.mark.timeout(180)


def test_hw_check_opens_and_closes_the_z1_ending_passive_at_start_flat(tmp_path: Path) -> None:
    cfg = (REPO / "configs" / "default.yaml").read_text()
    cfg = cfg.replace("../calib/", f"{REPO}/calib/")
    cfg = cfg.replace(
        "arm:\n  backend: sim\n",
        f"arm:\n  backend: z1\n  sdk_lib_dir: {FAKE_SDK}\n",
    )
    assert "backend: z1" in cfg
    path = tmp_path / "z1-fake.yaml"
    path.write_text(cfg)
    log = tmp_path / "calls.jsonl"
    env = {k: v for k, v in os.environ.items() if not k.startswith("FAKE_Z1_")}
    env.pop("FLAMECTL_CONFIG", None)
    env.update(FAKE_Z1_LOG=str(log), COLUMNS="400", PYTHONPATH=str(REPO))
    proc = subprocess.run(
        [sys.executable, "-m", "flamectl", "hw", "check", "--config", str(path)],
        capture_output=True,
        text=True,
        timeout=170,
        cwd=tmp_path,
        env=env,
    )
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert "Traceback" not in out, out
    arm_row = next(line for line in out.splitlines() if " arm " in f" {line} " and "z1" in line)
    assert "ok" in arm_row.lower(), arm_row
    assert str(np.round(np.degrees(kin.START_FLAT_Q), 1).tolist()) in " ".join(out.split())
    calls = [json.loads(line) for line in log.read_text().splitlines()]
    names = [c["call"] for c in calls]
    assert names[-3:] == ["backToStart", "setFsm", "loopOff"], names
    assert calls[-2]["args"] == ["PASSIVE"]
    state, q = calls[-1]["args"]
    assert state == "PASSIVE"
    assert np.allclose(q, kin.START_FLAT_Q)
