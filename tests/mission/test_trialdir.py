"""The trial folder: layout, atomic result, redaction, and crash safety (killed mid-trial → readable)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from flamectl.errors import FormatError
from flamectl.geometry.camera import PinholeCamera
from flamectl.io.capture import Session
from flamectl.mission.trialdir import (
    INCOMPLETE,
    TrialDir,
    find_trials,
    new_run_dir,
    read_trial,
    redact,
)

CAM = PinholeCamera(
    np.array([[100.0, 0, 19.5], [0, 100.0, 14.5], [0, 0, 1]]), np.zeros(5), 40, 30, "cam0"
)


def test_new_trial_reads_as_incomplete_until_finalised(tmp_path: Path) -> None:
    td = TrialDir(
        tmp_path / "trial-001",
        1,
        config_snapshot={"base": {"password": "x", "hostname": "h"}},
        meta={"seed": 7},
    )
    rec = read_trial(td.root)
    assert rec.result["status"] == "aborted" and rec.result["reason"] == INCOMPLETE
    assert rec.info["seed"] == 7 and rec.info["software"]["name"] == "flamectl"
    assert rec.info["config"]["base"]["password"] == "<redacted>"
    assert rec.info["config"]["base"]["hostname"] == "h"
    td.events.emit("detected", n=1)
    td.finalise("ok", None, precision=0.97, center_offset_cm=1.5)
    rec = read_trial(td.root)
    assert rec.ok and rec.result["precision"] == 0.97 and rec.result["trial"] == 1
    assert [e["event"] for e in rec.events] == ["detected"]
    # finalising twice is a no-op; an existing folder is never reused
    td.finalise("aborted", "again")
    assert read_trial(td.root).ok
    with pytest.raises(FormatError, match="already exists"):
        TrialDir(td.root, 1)


def test_records_every_kind(tmp_path: Path) -> None:
    td = TrialDir(tmp_path / "t", 3)
    ses = td.session({"cam0": CAM, "cam1": CAM}, 373.15)
    img = np.full((30, 40), 300.0, np.float32)
    fid = ses.add(
        {"cam0": img, "cam1": img + 100},
        {"cam0": np.eye(4), "cam1": np.eye(4)},
        1.5,
        labels={"stage": "flame_fit"},
    )
    td.add_fit({"id": fid, "error": "no flame", "stage": "flame_fit"})
    color = np.zeros((30, 40, 3), np.uint8)
    color[..., 1] = 200
    depth = np.full((30, 40), 0.4567, np.float32)
    depth[0, 0] = 0.0
    rid = td.add_rgbd(color, depth, CAM, 2.0, "closeup", T_odom_rgbd=np.eye(4))
    td.write_image("verify/overlay.png", color)
    td.write_thermal("verify/post_thermal.png", img)
    td.finalise("aborted", "test")
    rec = read_trial(td.root)
    assert rec.result["status"] == "aborted" and rec.result["reason"] == "test"
    assert len(Session.open(rec.capture_dir)) == 1
    assert rec.fits[0]["id"] == fid
    assert rec.rgbd[0]["id"] == rid and rec.rgbd[0]["stage"] == "closeup"
    d = cv2.imread(str(td.root / rec.rgbd[0]["depth"]), cv2.IMREAD_UNCHANGED)
    assert d.dtype == np.uint16 and d[1, 1] == 457 and d[0, 0] == 0
    c = cv2.imread(str(td.root / rec.rgbd[0]["color"]))
    assert (c == color).all()
    assert (td.root / "verify" / "overlay.png").is_file()


def test_run_dirs_never_collide(tmp_path: Path) -> None:
    import datetime as dt

    now = dt.datetime(2026, 1, 2, 3, 4, 5)
    a, b = new_run_dir(tmp_path, now), new_run_dir(tmp_path, now)
    assert a.name == "run-20260102-030405" and b.name == "run-20260102-030405-2"
    TrialDir(a / "trial-002", 2)
    TrialDir(a / "trial-001", 1)
    assert [p.name for p in find_trials(a)] == ["trial-001", "trial-002"]
    assert find_trials(a / "trial-001") == [a / "trial-001"]


def test_redact_nested() -> None:
    assert redact({"a": [{"api_key": "k"}], "token": None, "credentials_file": "/x"}) == {
        "a": [{"api_key": "<redacted>"}],
        "token": None,
        "credentials_file": "<redacted>",
    }


def test_killed_mid_trial_leaves_a_readable_folder(tmp_path: Path) -> None:
    root = tmp_path / "trial-001"
    ready = tmp_path / "ready"
    script = textwrap.dedent(
        f"""
        import time, numpy as np
        from pathlib import Path
        from flamectl.geometry.camera import PinholeCamera
        from flamectl.mission.trialdir import TrialDir
        cam = PinholeCamera(np.array([[100.0, 0, 19.5], [0, 100.0, 14.5], [0, 0, 1]]), np.zeros(5), 40, 30, "cam0")
        td = TrialDir(Path({str(root)!r}), 1, meta={{"seed": 1}})
        ses = td.session({{"cam0": cam, "cam1": cam}}, 373.15)
        img = np.full((30, 40), 300.0, np.float32)
        i = 0
        while True:
            td.events.emit("stage", name="flame_fit", i=i)
            ses.add({{"cam0": img, "cam1": img}}, {{"cam0": np.eye(4), "cam1": np.eye(4)}}, float(i))
            td.add_fit({{"id": f"{{i + 1:06d}}", "error": "x"}})
            td.update_result(progress=i)
            i += 1
            if i == 5:
                Path({str(ready)!r}).write_text("go")
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=Path(__file__).resolve().parents[2])
    try:
        deadline = time.monotonic() + 60
        while not ready.exists():
            assert proc.poll() is None, "writer died early"
            assert time.monotonic() < deadline
            time.sleep(0.02)
        time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    rec = read_trial(root)
    assert rec.result["status"] == "aborted" and rec.result["reason"] == INCOMPLETE
    assert rec.result["progress"] >= 4
    assert len(rec.events) >= 5
    ses = Session.open(root / "capture")
    frames = ses.frame_list()
    assert len(frames) >= 5
    for f in frames:  # every listed frame has its images
        assert f.load_image("cam0").shape == (30, 40)
    assert yaml.safe_load((root / "trial.yaml").read_text())["seed"] == 1
    json.loads((root / "result.json").read_text())
