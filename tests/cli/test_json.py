"""``--json``: one JSON document on stdout and nothing else there (run as a subprocess, so any
stray print to stdout fails the parse); human output and warnings on stderr."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flamectl.errors import ConfigError, MissionAborted
from flamectl.io.capture import SessionWriter

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests" / "flame"))  # the synthetic flame of the flame-fit tests
from flame_synth import THRESHOLD_K, synth_flame  # noqa: E402


def _json(*args: str, cwd: Path, code: int = 0, timeout: float = 120) -> tuple[Any, str]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    env.pop("FLAMECTL_CONFIG", None)
    r = subprocess.run(
        [sys.executable, "-m", "flamectl", *args, "--json"],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        timeout=timeout,
    )
    assert r.returncode == code, r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    return json.loads(r.stdout), r.stderr  # the whole of stdout is one document


def test_config_validate_json(tmp_path: Path) -> None:
    doc, _ = _json("config", "validate", cwd=tmp_path)
    assert doc["valid"] is True and doc["name"] == "sim-default"
    assert doc["path"].endswith("default.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nnope: 1\n")
    doc, err = _json("config", "validate", str(bad), cwd=tmp_path, code=ConfigError.exit_code)
    assert doc["valid"] is False and "nope" in doc["error"]
    assert "nope" in err  # the one-line error on stderr, as without --json


def test_hw_check_json(tmp_path: Path) -> None:
    doc, err = _json("hw", "check", cwd=tmp_path)
    assert doc["ok"] is True
    devices = {d["device"]: d for d in doc["devices"]}
    assert {"cam0", "cam1", "base", "arm", "torch"} <= set(devices)
    assert all(set(d) == {"device", "kind", "backend", "ok", "detail"} for d in doc["devices"])
    assert "warning" in err or err == ""  # the supervisor warning, if any, is not on stdout


def test_flame_fit_json_is_table_one(tmp_path: Path) -> None:
    root = tmp_path / "s"
    sf = synth_flame(np.array([0.0, 0.02, 0.15]), np.array([0.01, 0.015, 0.02, 0.02, 0.015]))
    with SessionWriter(root, sf.cameras, THRESHOLD_K) as w:
        w.add(sf.images, sf.T_cam_nozzle, 0.0, labels={"wind": "light"})
        blank = {"cam0": sf.images["cam0"], "cam1": np.full_like(sf.images["cam1"], 290.0)}
        w.add(blank, sf.T_cam_nozzle, 0.1, labels={"wind": "strong"})
    doc, err = _json("flame-fit", str(root), "--model", "both", cwd=tmp_path)
    assert set(doc["table1"]) == {"arc", "line"}
    arc = doc["table1"]["arc"]
    assert set(arc) == {"light", "strong", "overall"}
    assert arc["overall"]["n"] == 2 and arc["strong"]["precision"] == 0.0  # unfittable: 0
    assert 0.5 < arc["light"]["iou"] <= 1.0
    assert doc["failed_frames"] == {"arc": 1, "line": 1}
    assert Path(doc["fits"]["arc"]).is_file()
    assert "wrote" in err  # the human lines moved to stderr


@pytest.mark.slow
def test_run_trial_and_report_json(tmp_path: Path) -> None:
    doc, _ = _json("run-trial", "--trials", "1", "--out", "trials", cwd=tmp_path, timeout=300)
    run_dir = Path(doc["run_dir"])
    assert (tmp_path / run_dir).is_dir() or run_dir.is_dir()
    assert len(doc["trials"]) == 1 and doc["ok"] + doc["aborted"] == 1
    if doc["ok"]:
        assert 0.0 <= doc["mean_precision"] <= 1.0
    rep, _ = _json("report", "trials", "--out", "rep", cwd=tmp_path, timeout=300)
    assert rep["format"].startswith("flamectl-report")
    assert len(rep["table2"]["rows"]) == 1
    assert any(p.endswith("report.html") for p in rep["written"])


def test_run_trial_json_on_an_aborted_trial(tmp_path: Path) -> None:
    """An aborted run still prints its document (and exits with the mission code)."""
    doc, err = _json(
        "run-trial", "-n", "1", "-o", "t", "--inject", "estop@0", cwd=tmp_path,
        code=MissionAborted.exit_code, timeout=300,
    )  # fmt: skip
    assert doc["aborted"] == 1 and doc["trials"][0]["status"] == "aborted"
    assert "aborted" in err


def test_json_mode_ends_with_the_command() -> None:
    """In one process (tests, a library user) the next command prints to stdout again."""
    from typer.testing import CliRunner

    from flamectl.cli.main import app

    runner = CliRunner()
    first = runner.invoke(app, ["hw", "check", "--json"])
    assert first.exit_code == 0 and json.loads(first.stdout)["ok"] is True
    second = runner.invoke(app, ["hw", "check"])
    assert second.exit_code == 0 and "devices of" in second.stdout
