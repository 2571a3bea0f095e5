"""The optional session fields of docs/capture-format-extensions.md: a UTC start time in
session.yaml, the odom → body and body → nozzle poses per frame; older sessions still read."""

from __future__ import annotations

import datetime as dt
import sys
from pathlib import Path

import numpy as np
import yaml
from typer.testing import CliRunner

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from shared_data import FLAME_SAMPLE, need_shared

from flamectl.cli.main import app
from flamectl.io.capture import Session


def test_capture_records_start_time_and_robot_poses(tmp_path: Path) -> None:
    before = dt.datetime.now(dt.UTC)
    run = CliRunner().invoke(app, ["-q", "capture", "--frames", "3", "--out", str(tmp_path / "s")])
    assert run.exit_code == 0, run.output
    meta = yaml.safe_load((tmp_path / "s" / "session.yaml").read_text())
    start = dt.datetime.fromisoformat(meta["start_time_utc"])
    assert start.utcoffset() == dt.timedelta(0)
    assert before - dt.timedelta(seconds=1) <= start <= dt.datetime.now(dt.UTC)
    frames = Session.open(tmp_path / "s").frame_list()
    assert len(frames) == 3
    for f in frames:
        T_odom_nozzle = np.asarray(f.extra["T_odom_body"]) @ np.asarray(f.extra["T_body_nozzle"])
        # gravity in {H} follows from the recorded chain (odom +Z is up)
        g = T_odom_nozzle[:3, :3].T @ np.array([0.0, 0.0, -1.0])
        np.testing.assert_allclose(g, f.gravity_nozzle, atol=1e-6)


def test_sessions_without_the_fields_still_read() -> None:
    s = Session.open(need_shared(FLAME_SAMPLE))
    assert "start_time_utc" not in s.meta
    assert all("T_odom_body" not in f.extra for f in s.frame_list())
