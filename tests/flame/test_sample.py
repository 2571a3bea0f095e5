"""Real-data figures on ../shared/data/flame-sample (an independent simulator; not tuned to)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from shared_data import FLAME_SAMPLE, FLAME_SAMPLE_GT, need_shared

from flamectl.flame import FitParams, evaluate_3d, fit_frame
from flamectl.io.capture import Session
from flamectl.io.gt import read_truth, read_truth_index


@pytest.fixture(scope="module")
def sample_fits(request: pytest.FixtureRequest) -> dict[str, list[dict[str, Any]]]:
    root: Path = need_shared(FLAME_SAMPLE)
    gt_dir: Path = need_shared(FLAME_SAMPLE_GT)
    s = Session.open(root)
    index = read_truth_index(gt_dir)
    out: dict[str, list[dict[str, Any]]] = {"arc": [], "line": []}
    for f in s.frames():
        images = {c: f.load_image(c) for c in ("cam0", "cam1")}
        truth = read_truth(gt_dir, f.id, index.get(f.id))
        for model in out:
            r = fit_frame(images, s.cameras, f.T_cam_nozzle, s.threshold_K, FitParams(), model)
            ev = evaluate_3d(
                r.model.tube, r.model.tip, truth.occ, truth.origin, truth.voxel, truth.tip
            )
            out[model].append(
                {
                    "wind": f.wind,
                    "precision": np.mean([v["precision"] for v in r.score.values()]),
                    "iou": np.mean([v["iou"] for v in r.score.values()]),
                    "iou3d": ev.iou,
                    "tip": ev.tip_error_m,
                }
            )
    return out


def _mean(rows: list[dict[str, Any]], key: str, wind: str | None = None) -> float:
    return float(np.mean([r[key] for r in rows if wind is None or r["wind"] == wind]))


def test_arc_meets_acceptance(sample_fits: dict[str, list[dict[str, Any]]]) -> None:
    arc = sample_fits["arc"]
    assert len(arc) == 24
    assert _mean(arc, "precision") >= 0.80
    assert _mean(arc, "iou") >= 0.68


def test_arc_beats_line_in_strong_wind(sample_fits: dict[str, list[dict[str, Any]]]) -> None:
    assert _mean(sample_fits["arc"], "iou", "strong") > _mean(sample_fits["line"], "iou", "strong")


def test_3d_figures_are_sane(sample_fits: dict[str, list[dict[str, Any]]]) -> None:
    for rows in sample_fits.values():
        assert all(0.0 <= r["iou3d"] <= 1.0 and np.isfinite(r["tip"]) for r in rows)
        assert _mean(rows, "iou3d") > 0.1
