"""Stage: the flame estimate. The torch is lit at a safe parking pose (nozzle pointing down, where
the body camera sees the flame side-on; gas only through the safety controller), thermal pairs are
recorded, the gas closed, the pairs fitted (:mod:`.estimate`). Wind and buoyancy act in the world,
so the flame is kept in odom axes relative to the nozzle: it tells where the heat of a downward
nozzle lands for the current wind, at any position and roll. Returns a :class:`FlameEstimate`.

Run once before choosing where to stand and again at the flaming position (``flame_update``); each
estimate pools the good fits of the one before it (``previous``), so a mission flaming several weeds
from one base stop can estimate once there and reuse the record for each.

Events: ``park``, ``gas_open``, ``flame_confirmed``, ``gas_closed`` (from the controller),
``flame_fit`` (one per pair), ``flame_fit_summary``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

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
    ``center_rel`` (N, 3) m, ``radius`` (N,) m; ``good_fits``: the plausible fits (same axes) it
    is the consensus median of, pooled with the previous estimate's; ``stage``: which estimate."""

    center_rel: Array
    radius: Array
    good_fits: tuple[tuple[Array, Array], ...]
    stage: str

    @property
    def tube(self) -> Tube:
        """The flame as a tube, for a nozzle pointing down (its {H} axes = odom axes)."""
        return Tube(self.center_rel, self.radius)

    def in_nozzle(self, R_odom_nozzle: Array) -> Tube:
        """The flame in the {H} of a nozzle of orientation ``R_odom_nozzle`` (odom axes → {H})."""
        return Tube(self.center_rel @ R_odom_nozzle, self.radius)

    def sheared(self, center_rel: Array) -> FlameEstimate:
        """The same estimate with its centre line replaced (the sighting's correction)."""
        return FlameEstimate(center_rel, self.radius, self.good_fits, "sighting")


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
    med = mean_tube(consensus([Tube(c, r) for c, r in pool[-2 * m.fit_frames :]]))
    return FlameEstimate(med.center, med.radius, pool, stage)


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
