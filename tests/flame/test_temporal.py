"""Temporal per-frame fits (a burn's other frames' fits as starts) and model selection (auto)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from flame_synth import THRESHOLD_K, synth_flame

from flamectl.errors import ConfigError, FitError
from flamectl.flame import FitParams, fit_views, observe
from flamectl.flame.curves import curve_family
from flamectl.flame.silhouette import ViewObservation
from flamectl.flame.temporal import fit_burn_frames

WIDTHS = np.array([0.008, 0.014, 0.018, 0.02, 0.016])
CAMS = ("cam0", "cam1")


def _views(X_M: np.ndarray, family: str = "arc") -> dict[str, ViewObservation]:
    sf = synth_flame(X_M, WIDTHS, family)
    return {
        c: observe(sf.images[c], sf.cameras[c], sf.T_cam_nozzle[c], THRESHOLD_K, FitParams())
        for c in CAMS
    }


def _burn(n: int, seed: int = 5) -> list[dict[str, ViewObservation]]:
    return [_views(X) for X in _midpoints(n, seed)]


def _midpoints(n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    base = np.array([0.02, 0.01, 0.15])
    return [base + rng.normal(0.0, 0.006, 3) * [1.0, 1.0, 0.3] for _ in range(n)]


def test_causal_fits_use_only_earlier_frames() -> None:
    frames = _burn(4)
    causal = fit_burn_frames(frames, "causal")
    other_future = fit_burn_frames([*frames[:2], *_burn(2, seed=9)], "causal")
    for a, b in zip(causal[:2], other_future[:2], strict=True):
        assert isinstance(a, type(b)) and not isinstance(a, FitError)
        np.testing.assert_allclose(a.model.tip, b.model.tip)  # type: ignore[union-attr]
    off = fit_burn_frames(frames, "off")
    first = fit_views(frames[0])
    # the first frame has no earlier frame: the same as its own fit
    np.testing.assert_allclose(causal[0].model.tip, first.model.tip)  # type: ignore[union-attr]
    np.testing.assert_allclose(off[3].model.tip, fit_views(frames[3]).model.tip)  # type: ignore[union-attr]


def test_smooth_uses_later_frames_and_stays_close_on_synthetic_burns() -> None:
    frames = _burn(4)
    smooth = fit_burn_frames(frames, "smooth")
    causal = fit_burn_frames(frames, "causal")
    # frame 0 has no earlier frame causally, but the smoother gives it the other three
    assert not np.allclose(smooth[0].model.tip, causal[0].model.tip)  # type: ignore[union-attr]
    truth = [synth_flame(X, WIDTHS).model.tip for X in _midpoints(4, 5)]
    err = [np.linalg.norm(r.model.tip - t) for r, t in zip(smooth, truth, strict=True)]  # type: ignore[union-attr]
    assert max(err) < 0.03, err


def test_failed_frames_keep_their_place_and_bad_modes_are_refused() -> None:
    frames = _burn(2)
    blank = dict(frames[0])
    v = blank["cam1"]
    from dataclasses import replace

    blank["cam1"] = replace(v, flame=np.zeros_like(v.flame))
    res = fit_burn_frames([frames[0], blank, frames[1]], "smooth")
    assert isinstance(res[1], FitError) and not isinstance(res[2], FitError)
    with pytest.raises(ConfigError, match="--temporal"):
        fit_burn_frames(frames, "both")


@pytest.mark.parametrize("family", ["arc", "clothoid"])
def test_auto_keeps_the_family_that_fits(family: str) -> None:
    # a strongly bent flame: the arc and the clothoid through the same tip differ visibly
    tip = np.array([0.12, 0.0, 0.2])
    X = curve_family(family).params_from_tip(tip)
    views = _views(X, family)
    res = fit_views(views, model="auto")
    assert res.model.model == family
    assert np.linalg.norm(res.model.tip - tip) < 0.03


def test_flame_fit_temporal_writes_every_frame(tmp_path: Path) -> None:
    from flamectl.io.capture import SessionWriter

    sf = synth_flame(np.array([0.0, 0.02, 0.15]), WIDTHS)
    root = tmp_path / "s"
    with SessionWriter(root, sf.cameras, THRESHOLD_K) as w:
        for t in range(3):
            w.add(sf.images, sf.T_cam_nozzle, 0.1 * t, labels={"burn": "b1"})
    cmd = [sys.executable, "-m", "flamectl", "flame-fit", str(root)]
    res = subprocess.run(
        [*cmd, "--temporal", "smooth"], capture_output=True, text=True, check=False
    )
    assert res.returncode == 0, res.stdout + res.stderr
    recs = [json.loads(x) for x in (root / "fits-arc.jsonl").read_text().splitlines()]
    assert [r["id"] for r in recs] == ["000001", "000002", "000003"]
    assert all(r["temporal"] == "smooth" and len(r["center"]) == 24 for r in recs)
    assert not (root / "fits-arc.jsonl.partial").exists()
    bad = subprocess.run([*cmd, "--temporal", "later"], capture_output=True, text=True, check=False)
    assert bad.returncode == 3 and "--temporal" in bad.stderr and "Traceback" not in bad.stderr


def test_fuse_session_starts_from_the_smoothed_fits(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import flamectl.io.fused as fused_io
    from flamectl.io.capture import Session, SessionWriter

    sf = synth_flame(np.array([0.0, 0.02, 0.15]), WIDTHS)
    root = tmp_path / "s"
    with SessionWriter(root, sf.cameras, THRESHOLD_K) as w:
        for t in range(3):
            w.add(sf.images, sf.T_cam_nozzle, 0.1 * t, labels={"burn": "b1"})
    calls: list[str] = []
    real = fused_io.fit_burn_frames

    def spy(frames: object, mode: str, *a: object, **k: object) -> object:
        calls.append(mode)
        return real(frames, mode, *a, **k)  # type: ignore[arg-type]

    monkeypatch.setattr(fused_io, "fit_burn_frames", spy)
    sess = Session.open(root)
    recs = fused_io.fuse_session(sess, "arc", root / "fused-arc.jsonl", FitParams(), THRESHOLD_K)
    assert calls == ["smooth"] and "error" not in recs[0]
    # fits that are already smoothed are used as they are
    smooth = fused_io.temporal_fits(
        sess, "arc", root / "fits.jsonl", FitParams(), THRESHOLD_K, "smooth"
    )
    calls.clear()
    fused_io.fuse_session(
        sess,
        "arc",
        root / "fused-arc.jsonl",
        FitParams(),
        THRESHOLD_K,
        {r["id"]: r for r in smooth},
    )
    assert calls == []
