"""Stage: the flame estimate. The torch is lit at a safe parking pose (nozzle pointing down, where
the body camera sees the flame side-on; gas only through the safety controller), thermal pairs are
recorded, the gas closed, the pairs fitted (:mod:`.estimate`). Wind and buoyancy act in the world,
so the flame is kept in odom axes relative to the nozzle: it tells where the heat of a downward
nozzle lands for the current wind, at any position and roll. Returns a :class:`FlameEstimate`.

The estimate (``mission.flame_estimate``) is by default the burn's **fused** flame
(:func:`flamectl.flame.fuse.fit_burn`, the same fusion as ``flame-fit --fuse``): one flame fitted
jointly to all the burn's pairs (mean IoU over frames × views), the pairs' own fits as extra
starts, the median standing in if the joint fit fails or is not plausible; then carried on
along its own curve to the path length the burn's per-frame fits reach (:func:`continued`: the
fused flame is the burn's median-occupancy shape, shorter than the instantaneous flames whose heat
the dwell adds up, and the aim's depth band is about those). With ``median`` it is the consensus median of the burn's
good per-frame fits (pooled with the previous estimate's). Either way ``tip_std_m`` (the
frame-to-frame spread of the tip) widens the aim's margins (:mod:`.flaming_plan`).

Run once before choosing where to stand and again at the flaming position (``flame_update``). Each
estimate fuses its own burn's frames only: the previous burn was at another pose and time, and the
flame may have changed (fusing both burns' frames, measured on the Quick-start trials, aimed worse:
92.7 % precision against 96.3 % for this burn's frames alone). The good per-frame fits are still
pooled with the previous estimate's (``good_fits``), for the median that stands in when the joint
fit fails.

Events: ``park``, ``gas_open``, ``flame_confirmed``, ``gas_closed`` (from the controller),
``flame_fit`` (one per pair), ``flame_fit_summary``, ``flame_fused`` (the fused record's frames, tip,
spread, scores, or the reason the median stood in), ``flame_reach`` (the fused flame's length and
depth, the frames' length, the depth continued to it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from flamectl.errors import FitError, GeometryError
from flamectl.flame.fuse import BurnFit, fit_burn
from flamectl.flame.model import FlameModel
from flamectl.flame.silhouette import ViewObservation, observe
from flamectl.flame.tube import Tube
from flamectl.geometry.transforms import invert, transform_points
from flamectl.mission.aim import ArmModel, mean_tube, nominal_tube
from flamectl.mission.burning import burn, fit, fit_iou, record_pairs
from flamectl.mission.context import RunCache, StageContext, StageError, vertical
from flamectl.mission.estimate import ThermalPair
from flamectl.mission.localize import PlantLocation

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class FlameEstimate:
    """The flame to aim with, relative to a nozzle pointing straight down, in odom axes:
    ``center_rel`` (N, 3) m, ``radius`` (N,) m; ``good_fits``: the plausible per-frame fits (same
    axes), pooled with the previous estimate's; ``stage``: which estimate; ``tip_std_m`` (3,): the
    frame-to-frame standard deviation of the flame's tip per odom axis (m); ``n_frames``: the frames
    it rests on; ``fused``: whether it is the joint fit (else the median stood in)."""

    center_rel: Array
    radius: Array
    good_fits: tuple[tuple[Array, Array], ...]
    stage: str
    tip_std_m: Array = field(default_factory=lambda: np.zeros(3))
    n_frames: int = 1
    fused: bool = False

    @property
    def tip_spread_h_m(self) -> float:
        """Horizontal (odom x, y) frame-to-frame spread of the tip (m): how far the flame wanders."""
        return float(np.hypot(self.tip_std_m[0], self.tip_std_m[1]))

    @property
    def tip_sem_h_m(self) -> float:
        """Horizontal standard error (m) of the mean flame's tip: the spread over √n_frames."""
        return self.tip_spread_h_m / float(np.sqrt(max(self.n_frames, 1)))

    @property
    def tube(self) -> Tube:
        """The flame as a tube, for a nozzle pointing down (its {H} axes = odom axes)."""
        return Tube(self.center_rel, self.radius)

    def in_nozzle(self, R_odom_nozzle: Array) -> Tube:
        """The flame in the {H} of a nozzle of orientation ``R_odom_nozzle`` (odom axes → {H})."""
        return Tube(self.center_rel @ R_odom_nozzle, self.radius)

    def sheared(self, center_rel: Array) -> FlameEstimate:
        """The same estimate with its centre line replaced (the sighting's correction)."""
        return replace(self, center_rel=center_rel, stage="sighting")


def estimate_flame(
    ctx: StageContext,
    stage: str,
    ground_z: float,
    plants: Sequence[PlantLocation],
    previous: FlameEstimate | None = None,
) -> FlameEstimate:
    """Light the torch at a safe parking pose (clear of the ground at ``ground_z`` and of
    ``plants``), record thermal pairs, close the gas, fit them (see the module docstring)."""
    m = ctx.m
    ctx.stage("flame_fit", "parking pose")
    arm = ctx.arm_model()
    nominal = nominal_tube(m.nominal_flame_length_m)
    chosen = None
    for roll in list(ctx.cache.nozzle_rolls_deg):
        R = vertical(roll)
        park = park_pose(ctx, R, nominal, arm, ground_z, plants)
        if park is not None:
            chosen = (roll, R, park)
            RunCache.prefer(ctx.cache.nozzle_rolls_deg, roll)
            break
    if chosen is None:
        msg = "flame_fit: no safe parking pose where the thermal cameras see the flame"
        raise StageError(msg)
    roll, R, (q_park, _) = chosen
    ctx.move_q(q_park)
    T_park = ctx.chain().T_odom_nozzle
    ctx.ev.emit(
        "park",
        stage=stage,
        q=[round(float(v), 5) for v in q_park],
        roll_deg=roll,
        nozzle_odom=[round(float(v), 4) for v in T_park[:3, 3]],
        nozzle_dir_odom=[round(float(v), 4) for v in T_park[:3, 2]],
    )
    pairs: list[ThermalPair] = []
    ctx.stage("flame_fit", "burning")
    seconds = min(max(m.fit_frames / 8.0 + 0.25, 0.5), ctx.config.safety.max_burn_s)
    burn(ctx, seconds, record_pairs(ctx, stage, pairs))
    ctx.stage("flame_fit", f"fitting {min(len(pairs), m.fit_frames)} pairs")
    est = fit(ctx, pairs[-m.fit_frames :], stage)
    if not est.ok:
        msg = f"flame_fit: {len(est.errors)} pairs, none fitted ({est.errors[:1]})"
        raise StageError(msg)
    Rp = T_park[:3, :3]
    good = [
        (t.center @ Rp.T, t.radius)
        for t, rec in zip(est.tubes, [r for r in est.records if "error" not in r], strict=True)
        if fit_iou(rec) >= m.min_fit_iou and t.length_m <= m.max_flame_length_m
    ]
    ctx.ev.emit("flame_fit_summary", stage=stage, roll_deg=roll, n_good=len(good), **est.summary())
    pool = (*(previous.good_fits if previous is not None else ()), *good)
    if not pool:
        msg = (
            f"flame_fit: no fit reproduces the thermal views (IoU >= {m.min_fit_iou:g}) "
            f"with a plausible length (<= {m.max_flame_length_m:g} m)"
        )
        raise StageError(msg)
    burn_pairs = pairs[-m.fit_frames :]
    fused = (
        _fused(ctx, stage, burn_pairs, [_views_in_ref(ctx, p, Rp) for p in burn_pairs], good)
        if m.flame_estimate == "fused"
        else None
    )
    if fused is not None:
        tips_odom = fused.frame_tips @ R_REF.T
        std = tips_odom.std(axis=0) if len(tips_odom) > 1 else np.zeros(3)
        C = fused.model.tube.center @ R_REF.T
        r = fused.model.tube.radius
        length = frames_length_m([c for c, _ in good])
        C2, r2 = continued(C, r, length) if length > 0 else (C, r)
        ctx.ev.emit(
            "flame_reach",
            stage=stage,
            length_m=round(_length(C), 4),
            frames_length_m=round(length, 4),
            depth_m=round(depth_m(C), 4),
            reach_depth_m=round(depth_m(C2), 4),
        )
        return FlameEstimate(C2, r2, pool, stage, std, len(fused.frames), True)
    kept = consensus([Tube(c, r) for c, r in pool[-2 * m.fit_frames :]])
    med = mean_tube(kept)
    tips = np.array([t.center[-1] for t in kept])
    std = tips.std(axis=0) if len(kept) > 1 else np.zeros(3)
    return FlameEstimate(med.center, med.radius, pool, stage, std, len(kept))


# the reference nozzle frame of the fused fit: pointing down at roll 0 (its axes → odom axes)
R_REF = vertical(0.0)


def _views_in_ref(
    ctx: StageContext, pair: ThermalPair, R_odom_nozzle: Array
) -> dict[str, ViewObservation]:
    """A pair's observations with camera poses relative to the reference nozzle frame (origin the
    nozzle, orientation :data:`R_REF`): the fused flame comes out in odom axes whatever the roll."""
    T_H_ref = np.eye(4)
    T_H_ref[:3, :3] = R_odom_nozzle.T @ R_REF
    cams = ctx.thermal_cams
    return {
        n: observe(
            pair.images_K[n],
            cams[n],
            pair.T_cam_nozzle[n] @ T_H_ref,
            ctx.threshold_K,
            ctx.fit_params,
        )
        for n in ("cam0", "cam1")
        if n in pair.images_K and n in cams
    }


def _fused(
    ctx: StageContext,
    stage: str,
    pairs: Sequence[ThermalPair],
    views: Sequence[dict[str, ViewObservation]],
    good: Sequence[tuple[Array, Array]],
) -> BurnFit | None:
    """The joint fit of this burn's frames ``views`` (of ``pairs``; the good per-frame fits, in
    odom axes, as extra starts), or None if it fails or is implausible (too short a reprojection
    IoU, too long). The ``flame_fused`` event names the burn (the stage) and its frames."""
    m = ctx.m
    starts = [FlameModel(Tube(c @ R_REF, r)) for c, r in good]
    try:
        res = fit_burn(views, ctx.fit_params, ctx.flame_model, starts=starts)
    except (FitError, GeometryError, ValueError) as err:
        ctx.ev.emit("flame_fused", stage=stage, frames=[p.frame_id for p in pairs], error=str(err))
        return None
    iou = float(np.mean([s["iou"] for s in res.score.values()])) if res.score else 0.0
    ok = iou >= m.min_fit_iou and res.model.tube.length_m <= m.max_flame_length_m
    ctx.ev.emit(
        "flame_fused",
        stage=stage,
        n_frames=len(res.frames),
        frames=[pairs[i].frame_id for i in res.frames],
        tip=[round(float(v), 4) for v in res.model.tip @ R_REF.T],
        tip_std_m=[round(float(v), 4) for v in (res.frame_tips @ R_REF.T).std(axis=0)],
        iou=round(iou, 4),
        ms=round(res.ms, 1),
        used=ok,
    )
    return res if ok else None


def depth_m(center_rel: Array) -> float:
    """How far below the nozzle (m) a flame (centre points, odom axes, nozzle down) reaches."""
    return float(-np.min(np.asarray(center_rel)[:, 2]))


def _length(center: Array) -> float:
    return float(np.sum(np.linalg.norm(np.diff(center, axis=0), axis=1)))


def frames_length_m(frame_centers: Sequence[Array]) -> float:
    """The median path length (m) of the burn's per-frame flames (over their consensus; 0 if
    none): how far along its curve each instantaneous flame reaches."""
    if not frame_centers:
        return 0.0
    kept = consensus([Tube(c, np.zeros(len(c))) for c in frame_centers])
    return float(np.median([_length(t.center) for t in kept]))


def continued(center: Array, radius: Array, length_m: float) -> tuple[Array, Array]:
    """The flame (centre (N, 3), radius (N,)) carried on along its own curve to path length
    ``length_m`` (or cut back to it), N samples again, the radius profile stretched with it.

    The fused flame is the burn's median-occupancy shape: one tube that best overlaps every
    frame, so its tip, which flickers and, in wind, whips sideways along the bend, reaches only
    as far as most frames agree, short of where each frame's flame ends (simulator truth, seed 0:
    fused 3.0 cm shorter than the true flame, the per-frame fits' median 2.2 cm). The dwell's heat
    is the sum of those instantaneous flames, and the aim's depth band and extension
    (``mission.min_penetration_m``, ``max_tip_reach_m``, ``flame_extension``) are about how far
    they reach, as a per-frame fit sees it; the fused shape keeps the bend and the position along
    the cameras' lines of sight. Beyond the tip the curve goes on turning as its last segment did
    (an arc continues as the same arc)."""
    C = np.asarray(center, dtype=np.float64)
    r = np.asarray(radius, dtype=np.float64)
    n = len(C)
    L = _length(C)
    if n < 3 or L <= 1e-6 or length_m <= 0:
        return C, r
    pts = list(C)
    if length_m > L:
        d1, d0 = C[-1] - C[-2], C[-2] - C[-3]
        step = float(np.linalg.norm(d1))
        u1, u0 = d1 / max(step, 1e-12), d0 / max(float(np.linalg.norm(d0)), 1e-12)
        axis = np.cross(u0, u1)
        sin_a = float(np.linalg.norm(axis))
        angle = float(np.arctan2(sin_a, float(np.dot(u0, u1))))
        k = axis / sin_a if sin_a > 1e-9 else np.zeros(3)
        u, grown = u1, L
        while grown < length_m - 1e-9:  # Rodrigues: turn the direction by the last angle
            u = (
                u * np.cos(angle)
                + np.cross(k, u) * np.sin(angle)
                + k * np.dot(k, u) * (1 - np.cos(angle))
            )
            h = min(step, length_m - grown)
            pts.append(pts[-1] + h * u)
            grown += h
    P = np.array(pts)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
    s_new = np.linspace(0.0, min(length_m, float(s[-1])), n)
    C2 = np.column_stack([np.interp(s_new, s, P[:, i]) for i in range(3)])
    s_old = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(C, axis=0), axis=1))])
    r2 = np.interp(s_new / s_new[-1], s_old / s_old[-1], r)
    return C2, r2


def park_pose(
    ctx: StageContext,
    R: Array,
    tube: Tube,
    arm: ArmModel,
    ground_z: float,
    plants: Sequence[PlantLocation],
) -> tuple[Array, Array] | None:
    """A safe pose of orientation ``R`` where the body camera sees the whole flame side-on.

    The nominal flame's middle is put on the body camera's optical axis, as near as the flame
    (with its tip bent up to ``bend`` either way) still fits in the image with a margin; the
    flame, stretched by 10 %, must stay clear of the ground and of every known plant."""
    ch = ctx.chain()
    cam = "cam0" if "cam0" in ctx.robot.thermal else next(iter(ctx.robot.thermal))
    T_oc = ch.T_odom_cam(cam)
    intr = ctx.thermal_cams[cam]
    n = len(tube.center)
    mid_h = tube.center[n // 2]
    bend = 0.2 * tube.length_m
    tip = tube.center[-1]
    probes_h = [tube.center, tip + [[bend, 0, 0], [-bend, 0, 0], [0, bend, 0], [0, -bend, 0]]]
    probes = np.concatenate(probes_h)
    long_h = tube.center * 1.1
    for dist in np.arange(0.40, 0.95, 0.025):
        m = T_oc[:3, 3] + dist * T_oc[:3, 2]
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = m - R @ mid_h
        uv = intr.project(transform_points(invert(T_oc), transform_points(T, probes)))
        if not np.all(intr.in_image(uv, margin_px=3)):
            continue
        if not intr.in_image(uv[:1], margin_px=10)[0]:  # the nozzle well inside (burner masking)
            continue
        low = transform_points(T, long_h)
        floor = ground_z + 0.03
        for p in plants:
            near = np.min(np.linalg.norm(low[:, :2] - p.center_odom[:2], axis=1))
            if near < p.radius_m + 0.1:
                floor = max(floor, float(p.center_odom[2]) + 0.06)
        if float(np.min(low[:, 2])) - float(np.max(tube.radius)) < floor:
            continue
        sol = arm.solve(T, ctx.seed.q)
        if sol is None:
            continue
        q, T_arm_ee, _ = sol
        if not ctx.interlocks_ok(T_arm_ee):
            continue
        return q, T_arm_ee
    return None


def consensus(tubes: list[Tube], min_tol_m: float = 0.04) -> list[Tube]:
    """The fits that agree: tips within ``max(min_tol_m, 2 × median deviation)`` of the median tip
    (a fit caught on a flicker or a partial view is dropped before the point-wise median)."""
    if len(tubes) < 3:
        return tubes
    tips = np.array([t.center[-1] for t in tubes])
    dev = np.linalg.norm(tips - np.median(tips, axis=0), axis=1)
    tol = max(min_tol_m, 2.0 * float(np.median(dev)))
    keep = [t for t, d in zip(tubes, dev, strict=True) if d <= tol]
    return keep or tubes
