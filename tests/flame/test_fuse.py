"""Burn grouping and the joint (fused) fit of a burn's frames."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from flame_synth import THRESHOLD_K, synth_flame

from flamectl.errors import FitError
from flamectl.flame import FitParams, fit_views, observe
from flamectl.flame.fuse import fit_burn, group_burns, same_pose
from flamectl.flame.model import FlameModel
from flamectl.geometry.transforms import matrix_from_rotvec

WIDTHS = np.array([0.008, 0.014, 0.018, 0.02, 0.016])


def _pose(dx_m: float = 0.0, rot_deg: float = 0.0) -> dict[str, np.ndarray]:
    T = matrix_from_rotvec(np.radians([0.0, 0.0, rot_deg]), [dx_m, 0.0, 0.0])
    return {"cam0": T, "cam1": np.eye(4)}


def test_same_pose_tolerances() -> None:
    assert same_pose(_pose(), _pose(0.0009, 0.09))
    assert not same_pose(_pose(), _pose(0.0011))
    assert not same_pose(_pose(), _pose(0.0, 0.11))
    assert not same_pose(_pose(), {"cam0": np.eye(4)})  # other cameras: another burn


def test_group_burns_labels_then_pose_runs() -> None:
    ids = [f"{i:06d}" for i in range(1, 9)]
    labels = ["b1", "b1", None, None, None, "b2", "b1", None]
    poses = [_pose()] * 3 + [_pose(0.0005), _pose(0.01), _pose()] + [_pose(), _pose(0.01)]
    got = group_burns(ids, labels, poses)
    # labelled frames join their label wherever they are; unlabelled runs break on a pose jump,
    # and a labelled frame between two unlabelled ones ends the run
    assert got == [
        ("b1", [0, 1, 6]),
        ("run-000003", [2, 3]),
        ("run-000005", [4]),
        ("b2", [5]),
        ("run-000008", [7]),
    ]


def _frames(tips_jitter_m: float, n: int = 6) -> tuple[list[dict[str, object]], np.ndarray]:
    """``n`` frames of one burn: the same cameras, the flame's midpoint jittered per frame."""
    rng = np.random.default_rng(3)
    base = np.array([0.02, 0.01, 0.15])
    out = []
    for _ in range(n):
        X = base + rng.normal(0.0, tips_jitter_m, 3) * np.array([1.0, 1.0, 0.3])
        sf = synth_flame(X, WIDTHS)
        out.append(
            {
                c: observe(
                    sf.images[c], sf.cameras[c], sf.T_cam_nozzle[c], THRESHOLD_K, FitParams()
                )
                for c in ("cam0", "cam1")
            }
        )
    return out, _volume_end(synth_flame(base, WIDTHS).model)


def _volume_end(fm: FlameModel) -> np.ndarray:
    """Where a rendered (round-ended) synthetic flame's volume ends: its curve's end carried on
    by the last radius (the flame's tip, as the simulators' ground truth defines it)."""
    assert fm.curve is not None
    t = fm.curve.tangents([fm.curve.length])[0]
    return np.asarray(fm.tip + fm.radius[-1] * t)


def test_fused_fit_finds_the_burns_flame_and_its_spread() -> None:
    frames, tip = _frames(0.006)
    # as flame-fit --fuse and the mission do: the frames' own fits are starts too
    starts = [fit_views(f).model for f in frames]  # type: ignore[arg-type]
    res = fit_burn(frames, FitParams(fuse_cap_tip=True), starts=starts)  # type: ignore[arg-type]
    assert res.frames == tuple(range(6))
    err = float(np.linalg.norm(res.model.tip - tip))
    per_frame = float(np.mean([np.linalg.norm(m.tip - tip) for m in starts]))
    assert err < 0.025 and err < per_frame, (err, per_frame)
    assert res.frame_tips.shape == (6, 3)
    assert np.all(res.tip_std_m > 0.0) and np.all(res.tip_std_m < 0.06)
    assert set(res.score) == {"cam0", "cam1"} and res.score["cam0"]["iou"] > 0.6
    rec = res.record("b7", [f"f{i}" for i in range(6)])
    assert rec["burn"] == "b7" and rec["frames"] == [f"f{i}" for i in range(6)]
    assert len(rec["tip_std_m"]) == 3 and rec["model"] == "arc"  # type: ignore[arg-type]
    json.dumps(rec)


def test_fused_tip_is_where_the_burns_flame_ends() -> None:
    """A burn whose flame's length flickers (±5 %) and ends wide: the joint fit's tube ends in a
    blunt ball, so its last centre point lies a tip radius (2.6 cm) short of the flame's end; the
    fused fit's cap (``fuse_cap_tip``, opt-in) puts it where the volume ends."""
    widths = np.array([0.010, 0.018, 0.024, 0.026, 0.024])
    rng = np.random.default_rng(5)
    base = np.array([0.02, 0.01, 0.15])
    frames, ends = [], []
    for _ in range(6):
        sf = synth_flame(base * (1.0 + rng.normal(0.0, 0.05)), widths)
        ends.append(_volume_end(sf.model))
        frames.append(
            {
                c: observe(
                    sf.images[c], sf.cameras[c], sf.T_cam_nozzle[c], THRESHOLD_K, FitParams()
                )
                for c in ("cam0", "cam1")
            }
        )
    end = np.median(ends, axis=0)
    starts = [fit_views(f).model for f in frames]
    # the cap alone (the tip closure, which replaces it, off)
    capped = fit_burn(frames, FitParams(fuse_cap_tip=True, fuse_tip_closure=0.0), starts=starts)
    blunt = fit_burn(frames, FitParams(fuse_cap_tip=False, fuse_tip_closure=0.0), starts=starts)
    closed = fit_burn(frames, FitParams(fuse_tip_closure=0.25), starts=starts)  # closed instead
    err = float(np.linalg.norm(capped.model.tip - end))
    err_blunt = float(np.linalg.norm(blunt.model.tip - end))
    err_closed = float(np.linalg.norm(closed.model.tip - end))
    assert err < 0.012 and err_blunt > 0.02 and err_closed < 0.012, (err, err_blunt, err_closed)
    # the volume is the same tube: the cap ball lies inside the last one
    assert capped.model.radius[-1] < 0.003
    assert abs(capped.objective - blunt.objective) < 0.02


def test_identical_frames_have_a_small_spread_and_empty_frames_are_left_out() -> None:
    frames, _ = _frames(0.0, n=3)
    blank = dict(frames[0])
    v = blank["cam1"]
    blank["cam1"] = replace(v, flame=np.zeros_like(v.flame))  # type: ignore[type-var]
    res = fit_burn([*frames, blank], FitParams())  # type: ignore[list-item]
    assert res.frames == (0, 1, 2)
    assert np.all(res.tip_std_m < 0.003)
    with pytest.raises(FitError, match="no frame"):
        fit_burn([blank], FitParams())  # type: ignore[list-item]


def test_flame_fit_fuse_writes_one_record_per_burn(tmp_path: Path) -> None:
    from flamectl.io.capture import SessionWriter

    sf = synth_flame(np.array([0.0, 0.02, 0.15]), WIDTHS)
    moved = {"cam0": sf.T_cam_nozzle["cam0"].copy(), "cam1": sf.T_cam_nozzle["cam1"]}
    moved["cam0"][0, 3] += 0.005  # a new pose: a new burn
    blank = {"cam0": sf.images["cam0"], "cam1": np.full_like(sf.images["cam1"], 290.0)}
    root = tmp_path / "s"
    with SessionWriter(root, sf.cameras, THRESHOLD_K) as w:
        for t in range(3):
            w.add(sf.images, sf.T_cam_nozzle, 0.1 * t)
        w.add(sf.images, moved, 0.4)
        w.add(blank, sf.T_cam_nozzle, 0.5, labels={"burn": "empty"})
    # a process of its own: the command's per-process worker state must not meet other tests'
    res = subprocess.run(
        [sys.executable, "-m", "flamectl", "flame-fit", str(root), "--fuse"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    lines = (root / "fused-arc.jsonl").read_text().splitlines()
    recs = [json.loads(x) for x in lines]
    assert [r["burn"] for r in recs] == ["run-000001", "run-000004", "empty"]
    assert recs[0]["frames"] == ["000001", "000002", "000003"]
    assert len(recs[0]["center"]) == len(recs[0]["radius"]) and recs[0]["model"] == "arc"
    assert recs[0]["score"]["cam0"]["iou"] > 0.7 and len(recs[0]["tip_std_m"]) == 3
    assert "error" in recs[2]
    assert not (root / "fused-arc.jsonl.partial").exists()
