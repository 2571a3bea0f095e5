"""The fused fit's closed tip (flamectl/flame/closure.py) against synthetic plumes of known shape."""

from __future__ import annotations

import numpy as np
import pytest
from flame_synth import AMBIENT_K, FLAME_K, THRESHOLD_K, cameras, poses

from flamectl.flame import FitParams, fit_views, observe, voxel_iou
from flamectl.flame.closure import close_tip, closure_factor
from flamectl.flame.curves import CURVES
from flamectl.flame.fuse import fit_burn
from flamectl.flame.model import TIP_RADIUS_M, FlameModel
from flamectl.flame.tube import Tube
from flamectl.flame.width import interpolant

VOXEL_M = 0.004
WHIP_M = 0.012
"""Standard deviation of the midpoint's sideways wobble (a tip whipping by about twice that)."""


def _plume(scale: float, bend_m: np.ndarray, n: int = 60) -> Tube:
    """A Gaussian plume's threshold isotherm on an arc: section width σ(s) = 6 mm + 0.03·s and an
    axis excess falling as exp(−2 s/L) to the threshold at the end, so the threshold radius
    ``σ·sqrt(2·ln(ΔT/ΔT_th))`` closes as sqrt(L − s) (the physics the closure assumes, written
    out independently of it). ``scale`` stretches the flame (a frame's flicker), ``bend_m`` (2,)
    moves its midpoint sideways (the tip whips, most at the end, as turbulence grows along it)."""
    curve = CURVES["arc"].from_params((np.array([0.02, 0.01, 0.15]) + np.r_[bend_m, 0.0]) * scale)
    s = np.linspace(0.0, curve.length, n)
    sigma = 0.006 + 0.03 * s
    r = sigma * np.sqrt(2.0 * 2.0 * np.clip(1.0 - s / curve.length, 0.0, 1.0))
    return Tube(curve.points(s), np.maximum(r, 1e-4))


def _frames(whip_m: float, n: int = 6) -> tuple[list[dict[str, object]], list[Tube]]:
    rng, rng_whip = np.random.default_rng(11), np.random.default_rng(12)
    cams, Ts = cameras(), poses()
    frames, tubes = [], []
    for _ in range(n):
        t = _plume(1.0 + rng.normal(0.0, 0.05), rng_whip.normal(0.0, whip_m, 2))
        tubes.append(t)
        frames.append(
            {
                c: observe(
                    np.where(t.silhouette(cams[c], Ts[c], scale=4), FLAME_K, AMBIENT_K),
                    cams[c],
                    Ts[c],
                    THRESHOLD_K,
                    FitParams(),
                )
                for c in ("cam0", "cam1")
            }
        )
    return frames, tubes


def _median_flame(tubes: list[Tube]) -> tuple[np.ndarray, np.ndarray]:
    """The burn's median flame (voxels inside at least half of the frames' tubes; lattice
    origin) as the shared samples' ground truth defines it."""
    lo = np.min([t.bounds()[0] for t in tubes], axis=0) - 0.02
    hi = np.max([t.bounds()[1] for t in tubes], axis=0) + 0.02
    shape = tuple(int(v) for v in np.ceil((hi - lo) / VOXEL_M) + 1)
    count = np.sum([t.voxelize(lo, VOXEL_M, shape) for t in tubes], axis=0)  # type: ignore[arg-type]
    return count >= len(tubes) / 2, lo


def test_closure_factor_is_one_then_a_square_root_to_zero() -> None:
    u = np.array([0.0, 0.5, 0.75, 0.8125, 0.9375, 1.0])
    assert np.allclose(closure_factor(u, 0.25), [1.0, 1.0, 1.0, np.sqrt(0.75), 0.5, 0.0])
    assert np.all(closure_factor(u, 0.0) == 1.0)


def test_close_tip_keeps_the_reach_and_the_body_and_ends_at_the_tip() -> None:
    curve = CURVES["arc"].from_params(np.array([0.02, 0.01, 0.15]))
    width = interpolant(
        np.linspace(0, 1, 5), np.array([0.01, 0.018, 0.024, 0.026, 0.025]), 1.25, 0.015
    )
    fm = FlameModel.from_curve(curve, width, 24, "arc")
    closed = close_tip(fm, 0.25)
    end_dir = fm.center[-1] - fm.center[-2]
    end_dir /= np.linalg.norm(end_dir)
    reach = fm.tip + fm.radius[-1] * end_dir  # where the blunt tube's end ball reaches
    assert np.linalg.norm(closed.tip - reach) < 1e-9
    assert closed.radius[-1] == pytest.approx(TIP_RADIUS_M)
    # the volume still ends there: nothing of the closed tube lies beyond it
    probe = reach + np.outer(np.linspace(0.003, 0.03, 10), end_dir)
    assert not closed.contains(probe).any() and fm.contains(reach - 0.001 * end_dir).all()
    # before the last quarter the tube is the fitted one
    body = np.linalg.norm(closed.center - closed.center[0], axis=1) < 0.5 * closed.length
    body[0] = False  # the tube's flat base
    assert np.allclose(fm.sdf(closed.center[body]), -closed.radius[body], atol=5e-4)
    assert closed.curve is curve and closed.width is width and close_tip(fm, 0.0) is fm


def _fused_iou_and_tip(whip_m: float) -> dict[float, tuple[float, float]]:
    """Per closure fraction (0: off, 0.25: the default): the fused flame's 3-D IoU with the
    burn's median flame and its tip's distance (m) from the median of the frames' tips."""
    frames, tubes = _frames(whip_m)
    occ, lo = _median_flame(tubes)
    tip = np.median([t.center[-1] for t in tubes], axis=0)
    starts = [fit_views(f).model for f in frames]  # type: ignore[arg-type]
    out = {}
    for fraction in (0.0, 0.25):
        res = fit_burn(frames, FitParams(fuse_tip_closure=fraction), starts=starts)  # type: ignore[arg-type]
        iou = voxel_iou(res.model.tube, occ, lo, VOXEL_M)[0]
        out[fraction] = (iou, float(np.linalg.norm(res.model.tip - tip)))
    return out


def test_fused_closed_tip_fits_a_whipping_plume_better_in_3d() -> None:
    """Frames of a plume whose isotherm closes as sqrt(L − s), flickering ±5 % in length and
    whipping sideways at the tip: the frames' silhouettes stay wide to the end and the joint fit's
    tube ends in a wide hemisphere; closed, it overlaps the burn's median flame more and its last
    centre point is nearer the burn's tip (measured: 0.742 → 0.772, 2.5 → 1.7 cm)."""
    out = _fused_iou_and_tip(WHIP_M)
    (iou_open, tip_open), (iou_closed, tip_closed) = out[0.0], out[0.25]
    assert iou_closed > iou_open + 0.02, out
    assert tip_closed < tip_open - 0.004, out


def test_fused_closed_tip_keeps_a_steady_plume() -> None:
    """The same plume without the whip: the joint fit's knots already follow its closing
    silhouettes, and the closure keeps the fit as good (measured: 0.884 / 1.5 cm → 0.881 / 1.7 cm)."""
    out = _fused_iou_and_tip(0.0)
    (iou_open, _), (iou_closed, tip_closed) = out[0.0], out[0.25]
    assert iou_closed > iou_open - 0.01 and iou_closed > 0.85, out
    assert tip_closed < 0.02, out
