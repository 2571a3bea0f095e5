"""The parking burn's estimate is the burn's fused flame, and the aim's margins grow with its
spread (flame_estimate.py, flaming_plan.py)."""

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
from flamectl.mission import flame_estimate
from flamectl.mission.aim import AimTarget, Neighbour
from flamectl.mission.chain import Chain
from flamectl.mission.context import RunCache, StageContext
from flamectl.mission.estimate import PairFits, ThermalPair
from flamectl.mission.flame_estimate import FlameEstimate, estimate_flame
from flamectl.mission.flaming_plan import with_flame_spread
from flamectl.mission.trialdir import TrialDir

WIDTHS = np.array([0.008, 0.014, 0.018, 0.02, 0.016])


@pytest.fixture
def ctx(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> StageContext:
    robot: Any = SimpleNamespace(base=None, extrinsics={}, thermal={}, sim=None)
    cfg = load_config(None)
    # the fused parking-burn estimate is opt-in (mission.flame_estimate; the default is the median)
    cfg = cfg.model_copy(
        update={"mission": cfg.mission.model_copy(update={"flame_estimate": "fused"})}
    )
    c = StageContext(
        robot,
        cfg,
        TrialDir(tmp_path / "trial-001", 1),
        torch=None,  # type: ignore[arg-type]  # the burn is replaced
        detector=SimpleNamespace(name="fake"),  # type: ignore[arg-type]
        fit_params=FitParams(),
        cache=RunCache(),
        on_weed=lambda w: None,
    )
    # the synthetic flame's cameras and threshold stand in for the robot's
    c.__dict__["thermal_cams"] = cameras()
    c.__dict__["threshold_K"] = THRESHOLD_K
    return c


def _park(ctx: StageContext, monkeypatch: pytest.MonkeyPatch, pairs: list[ThermalPair]) -> None:
    """Parked pointing down, rolled 90° about odom z; the burn records ``pairs``; each pair's own
    fit is the real one (the fused fit takes them as starts)."""
    T_arm_ee = np.eye(4)
    T_arm_ee[:3, :3] = [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]
    chain = Chain(np.eye(4), T_arm_ee, {"T_body_arm": np.eye(4), "T_ee_nozzle": np.eye(4)})
    monkeypatch.setattr(StageContext, "chain", lambda self, q=None: chain)
    monkeypatch.setattr(StageContext, "arm_model", lambda self, T=None: None)
    monkeypatch.setattr(StageContext, "move_q", lambda self, q: None)
    monkeypatch.setattr(flame_estimate, "park_pose", lambda *a: (np.zeros(6), T_arm_ee))
    monkeypatch.setattr(flame_estimate, "burn", lambda *a: None)
    monkeypatch.setattr(flame_estimate, "record_pairs", lambda c, s, sink: sink.extend(pairs))
    from flamectl.mission.estimate import fit_pairs

    def fit(c: StageContext, ps: list[ThermalPair], stage: str) -> PairFits:
        return fit_pairs(ps, c.thermal_cams, c.threshold_K, c.flame_model, c.fit_params)

    monkeypatch.setattr(flame_estimate, "fit", fit)


def test_parking_burn_is_fused_in_odom_axes_with_its_spread(
    ctx: StageContext, monkeypatch: pytest.MonkeyPatch
) -> None:
    rng = np.random.default_rng(5)
    base = np.array([0.02, 0.01, 0.15])
    pairs = []
    for k in range(4):
        sf = synth_flame(base + rng.normal(0.0, 0.003, 3), WIDTHS)
        pairs.append(
            ThermalPair(dict(sf.images), dict(sf.T_cam_nozzle), np.zeros(3), 0.1 * k, f"{k}")
        )
    _park(ctx, monkeypatch, pairs)
    est = estimate_flame(ctx, "flame_fit", 0.0, ())
    assert est.fused and est.n_frames == 4
    # {H} → odom: the flame hangs down, {H} x is odom y
    tip_h = synth_flame(base, WIDTHS).model.tip
    want = np.array([tip_h[1], tip_h[0], -tip_h[2]])
    assert np.linalg.norm(est.center_rel[-1] - want) < 0.03, (est.center_rel[-1], want)
    assert est.tip_std_m.shape == (3,) and np.all(est.tip_std_m < 0.05)
    assert ctx.ev.of("flame_fused")[0]["used"] is True
    # the refit fuses its own burn's frames; the per-frame fits pool with the first estimate's
    again = estimate_flame(ctx, "flame_update", 0.0, (), est)
    assert again.fused and again.n_frames == 4 and len(again.good_fits) == 8
    assert np.linalg.norm(again.center_rel[-1] - want) < 0.03


def test_margins_grow_with_the_flames_spread() -> None:
    t = AimTarget((0.0, 0.0, 0.0), 0.05, 0.0, (Neighbour((0.2, 0.0), 0.04),), margin_m=0.015)
    c = np.zeros((8, 3))
    still = FlameEstimate(c, np.full(8, 0.01), (), "flame_fit", np.zeros(3), 16)
    wobbly = FlameEstimate(c, np.full(8, 0.01), (), "flame_fit", np.array([0.03, 0.04, 0.0]), 16)
    assert with_flame_spread(t, still) == t
    grown = with_flame_spread(t, wobbly)
    assert grown.margin_m == pytest.approx(0.015 + 0.05 / 4)  # the standard error: σ / √16
    assert grown.neighbours[0].radius_m == pytest.approx(0.04 + 0.05)  # the wander: σ
