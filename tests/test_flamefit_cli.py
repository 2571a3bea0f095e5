"""`flamectl flame-fit` end to end: a small synthetic session (one good frame, one empty view)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

sys.path.insert(0, str(Path(__file__).resolve().parent / "flame"))
from flame_synth import THRESHOLD_K, synth_flame

from flamectl.cli.main import app
from flamectl.io.capture import SessionWriter
from flamectl.io.fits import read_fits


def _session(root: Path) -> Path:
    sf = synth_flame(np.array([0.0, 0.02, 0.15]), np.array([0.01, 0.015, 0.02, 0.02, 0.015]))
    with SessionWriter(root, sf.cameras, THRESHOLD_K) as w:
        w.add(sf.images, sf.T_cam_nozzle, 0.0, labels={"wind": "light"})
        blank = {"cam0": sf.images["cam0"], "cam1": np.full_like(sf.images["cam1"], 290.0)}
        w.add(blank, sf.T_cam_nozzle, 0.1, labels={"wind": "strong"})
    return root


def test_flame_fit_both_models(tmp_path: Path) -> None:
    root = _session(tmp_path / "s")
    res = CliRunner().invoke(app, ["flame-fit", str(root), "--model", "both"])
    assert res.exit_code == 0, res.output
    assert "Circular Arc" in res.output and "Straight Line" in res.output
    for m in ("arc", "line"):
        fits = read_fits(root / f"fits-{m}.jsonl")
        assert list(fits) == ["000001", "000002"]
        good, bad = fits["000001"], fits["000002"]
        assert good["model"] == m and len(good["center"]) == len(good["radius"])
        assert set(good["score"]) == {"cam0", "cam1"} and good["ms"] > 0
        assert "error" in bad and "cam1" in bad["error"]
        lines = (root / f"fits-{m}.jsonl").read_text().splitlines()
        assert all(json.loads(x)["id"] for x in lines)


def test_flame_fit_out_threshold_and_bad_model(tmp_path: Path) -> None:
    root = _session(tmp_path / "s")
    out = tmp_path / "o" / "f.jsonl"
    res = CliRunner().invoke(app, ["flame-fit", str(root), "-o", str(out), "--threshold", "400"])
    assert res.exit_code == 0, res.output
    assert len(read_fits(out)) == 2
    res = CliRunner().invoke(app, ["flame-fit", str(root), "--model", "spline"])
    assert res.exit_code != 0
