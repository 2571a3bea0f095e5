"""The mission's parking burn uses burn fusion by default (issue 15): its flame estimate is the
fused record that ``flame-fit --fuse`` (:func:`flamectl.io.fused.fuse_session`) writes for that
burn's frames, in odom axes."""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "flame"))
from flame_synth import THRESHOLD_K, cameras, synth_flame

from flamectl.config import load_config
from flamectl.flame.params import FitParams
from flamectl.io.capture import Session, SessionWriter
from flamectl.io.fused import fuse_session
from flamectl.mission import flame_estimate
from flamectl.mission.chain import Chain
from flamectl.mission.context import RunCache, StageContext
from flamectl.mission.estimate import PairFits, ThermalPair, fit_pairs
from flamectl.mission.flame_estimate import estimate_flame
from flamectl.mission.trialdir import TrialDir

WIDTHS = np.array([0.008, 0.014, 0.018, 0.02, 0.016])
# parked pointing down, rolled 90° about odom z: {H} x is odom y, {H} y is odom x
R_PARK = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def test_the_default_config_selects_the_fused_estimate() -> None:
    assert load_config(None).mission.flame_estimate == "fused"


@pytest.fixture
def ctx(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> StageContext:
    """A stage context with the default config; the burn, the park and the arm are stubbed."""
    robot: Any = SimpleNamespace(base=None, extrinsics={}, thermal={}, sim=None)
    c = StageContext(
        robot,
        load_config(None),
        TrialDir(tmp_path / "trial-001", 1),
        torch=None,  # type: ignore[arg-type]  # the burn is replaced
        detector=SimpleNamespace(name="fake"),  # type: ignore[arg-type]
        fit_params=FitParams(),
        cache=RunCache(),
        on_weed=lambda w: None,
    )
    c.__dict__["thermal_cams"] = cameras()
    c.__dict__["threshold_K"] = THRESHOLD_K
    T_arm_ee = np.eye(4)
    T_arm_ee[:3, :3] = R_PARK
    chain = Chain(np.eye(4), T_arm_ee, {"T_body_arm": np.eye(4), "T_ee_nozzle": np.eye(4)})
    monkeypatch.setattr(StageContext, "chain", lambda self, q=None: chain)
    monkeypatch.setattr(StageContext, "arm_model", lambda self, T=None: None)
    monkeypatch.setattr(StageContext, "move_q", lambda self, q: None)
    monkeypatch.setattr(flame_estimate, "park_pose", lambda *a: (np.zeros(6), T_arm_ee))
    monkeypatch.setattr(flame_estimate, "burn", lambda *a: None)
    return c


def test_the_parking_burn_estimate_is_the_fused_record_of_its_frames(
    ctx: StageContext, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    rng = np.random.default_rng(11)
    base = np.array([0.03, -0.01, 0.16])
    # the burn, recorded as a capture session (what the trial folder's capture/ holds)
    writer = SessionWriter(tmp_path / "session", cameras(), THRESHOLD_K)
    pairs = []
    for k in range(5):
        sf = synth_flame(base + rng.normal(0.0, 0.004, 3), WIDTHS)
        fid = writer.add(dict(sf.images), dict(sf.T_cam_nozzle), t=0.115 * k)
        pairs.append(ThermalPair(dict(sf.images), dict(sf.T_cam_nozzle), np.zeros(3), 0.1 * k, fid))
    writer.close()
    monkeypatch.setattr(flame_estimate, "record_pairs", lambda c, s, sink: sink.extend(pairs))
    fits: dict[str, PairFits] = {}

    def fit(c: StageContext, ps: list[ThermalPair], stage: str) -> PairFits:
        fits[stage] = fit_pairs(ps, c.thermal_cams, c.threshold_K, c.flame_model, c.fit_params)
        return fits[stage]

    monkeypatch.setattr(flame_estimate, "fit", fit)

    est = estimate_flame(ctx, "flame_fit", 0.0, ())

    assert est.fused and est.n_frames == len(pairs)
    ev = ctx.ev.of("flame_fused")[0]
    assert ev["used"] is True and ev["frames"] == [p.frame_id for p in pairs]
    # flame-fit --fuse on the same frames (the per-frame fits as starts): one burn, one record
    records = {r["id"]: r for r in fits["flame_fit"].records}
    (rec,) = fuse_session(
        Session.open(tmp_path / "session"),
        ctx.flame_model,
        tmp_path / "fused.jsonl",
        ctx.fit_params,
        THRESHOLD_K,
        fits=records,
    )
    assert rec["frames"] == [p.frame_id for p in pairs]
    center_odom = np.asarray(rec["center"]) @ R_PARK.T  # {H} → odom axes
    # ... carried on along its curve to the path length the burn's own per-frame fits reach
    (reach,) = ctx.ev.of("flame_reach")
    assert reach["frames_length_m"] == pytest.approx(
        np.median([t.length_m for t in flame_estimate.consensus(fits["flame_fit"].tubes)]), abs=1e-4
    )
    center_odom, radius = flame_estimate.continued(
        center_odom, np.asarray(rec["radius"]), reach["frames_length_m"]
    )
    assert est.center_rel.shape == center_odom.shape
    gap = np.linalg.norm(est.center_rel - center_odom, axis=1)
    assert np.max(gap) < 0.01
    np.testing.assert_allclose(est.radius, radius, atol=0.004)


def _arc(length_m: float, radius_m: float = 0.5, n: int = 16) -> np.ndarray:
    """A wind-bent flame: centre points on a circle of ``radius_m`` from the nozzle, going down."""
    th = np.linspace(0.0, length_m / radius_m, n)
    return np.column_stack([radius_m * (1 - np.cos(th)), np.zeros(n), -radius_m * np.sin(th)])


def test_continued_carries_the_flame_on_along_its_own_arc() -> None:
    from flamectl.mission.flame_estimate import _length, continued

    C, r = _arc(0.30), np.linspace(0.008, 0.03, 16)
    C2, r2 = continued(C, r, 0.36)
    assert C2.shape == C.shape and _length(C2) == pytest.approx(0.36, abs=1e-3)
    # the same circle (the bend goes on), the nozzle and the radius profile kept
    np.testing.assert_allclose(np.linalg.norm(C2 - [0.5, 0.0, 0.0], axis=1), 0.5, atol=1e-3)
    np.testing.assert_allclose(C2[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(r2[[0, -1]], r[[0, -1]])
    C3, _ = continued(C, r, 0.20)  # cut back
    assert _length(C3) == pytest.approx(0.20, abs=1e-3)
    np.testing.assert_allclose(C3[-1], _arc(0.20)[-1], atol=2e-3)


def test_frames_length_is_the_median_over_the_consensus() -> None:
    from flamectl.mission.flame_estimate import frames_length_m

    frames = [_arc(d) for d in (0.32, 0.33, 0.34, 0.335)] + [_arc(0.60, 0.2)]  # a stray fit
    assert frames_length_m(frames) == pytest.approx(0.3325, abs=1e-3)
    assert frames_length_m([]) == 0.0
