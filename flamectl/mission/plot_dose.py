"""A dwell sized to the weed: longer, and at several aim points, when one footprint does not
cover the canopy.

One dwell of ``dwell_s`` at one aim point heats the flame's footprint on the weed (20–40 cm²),
while a weed's canopy reaches 200 cm²: a large weed then gets the lethal dose on too little of it.
The predicted *lethal* footprint of a dwell is the aim planner's heat footprint on the target
plane (:func:`heat_hull`: :func:`flamectl.flame.footprint.heat_footprint` of the plan's tube and
extension) inset by :func:`lethal_inset_m` — near the edge of the flame's gas the surface heats
too slowly to take the dose within the dwell: ``plot.dose_inset_m`` for the mission's ``dwell_s``,
less for a longer dwell. The dose is sized against the weed's *leaves* (:func:`leaf_area`: the
close-up's points on the weed inside its canopy, the detected disk inside its box on the target
plane; shapely), to cover ``plot.dose_cover_frac`` of them (:func:`cover`):

1. the dwell's time first, in steps up to ``plot.dose_max_dwell_s`` (and ``safety.max_burn_s``:
   one burn, no further ignition);
2. then, if ``plot.dose_max_points`` > 1, further aim points: the same nozzle orientation and
   height moved horizontally so that its footprint covers most of the leaves not yet covered,
   each footprint kept inside the canopy (at most ``plot.dose_max_spill`` of it outside) and
   **each aim point checked by the crop keep-out** (:func:`.plot_aim.check`) before it is
   accepted; each burned for the dose's time, the arm moving between them only with the gas
   closed (:func:`burn_points`). Off by default: a further point re-ignites over ground the last
   one just heated, which the flame confirmation can take for a flame.

The crop keep-out checked the whole heat footprint (not the inset one) with its margin and the
flame's spread: a longer dwell heats more of the footprint, not beyond it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely import affinity
from shapely.geometry import MultiPoint, Point, Polygon
from shapely.geometry.base import BaseGeometry

from flamectl.config.schema import PlotConfig
from flamectl.flame.footprint import heat_footprint
from flamectl.mission.aim import AimTarget
from flamectl.mission.burning import burn
from flamectl.mission.closeup import Closeup
from flamectl.mission.context import StageContext
from flamectl.mission.flaming_plan import FlamingPlan, aim_target, move_to_plan, retreat
from flamectl.mission.keepout import Canopy
from flamectl.mission.plot_aim import check, required_gap_m

Array = NDArray[np.float64]

#: Directions (rad) tried for each further aim point, and the offsets along them as fractions of
#: the canopy's radius.
_DIRECTIONS = np.radians(np.arange(0.0, 360.0, 30.0))
_OFFSETS_FRAC = (0.35, 0.55, 0.75)
#: The close-up keeps about 400 of a weed's points (4–5 mm apart on a 60–100 cm² weed): each
#: stands for a disk this large (m) of leaf.
_LEAF_CELL_M = 0.003
#: The dose's dwell time grows in steps of this (s).
_DWELL_STEP_S = 0.5


@dataclass(frozen=True)
class DosePlan:
    """The aim points of one dwell (the first is the plan the sighting corrected), the fraction
    of the weed's leaves their predicted lethal footprints cover, that of the first point alone
    at the mission's ``dwell_s``, the leaves' area (m²), and the time (s) each point burns."""

    points: tuple[FlamingPlan, ...]
    covered_frac: float
    first_frac: float
    leaf_area_m2: float = 0.0
    dwell_s: float = 3.0

    def to_record(self) -> dict[str, object]:
        return {
            "points": len(self.points),
            "covered_frac": round(self.covered_frac, 4),
            "first_frac": round(self.first_frac, 4),
            "leaf_area_cm2": round(self.leaf_area_m2 * 1e4, 1),
            "dwell_s": round(self.dwell_s, 2),
            "nozzles_odom": [
                [round(float(v), 4) for v in p.aim.T_odom_nozzle[:3, 3]] for p in self.points
            ],
        }


def canopy_region(target: AimTarget) -> BaseGeometry:
    """The weed's canopy on the target plane: its detected disk, inside its box if it has one."""
    disk = Point(target.center[0], target.center[1]).buffer(target.radius_m, 32)
    if target.region is None:
        return disk
    box = Polygon(target.region)
    if not box.is_valid or box.area <= 0:
        return disk
    out = disk.intersection(box)
    return out if out.area > 0 else disk


def leaf_area(cu: Closeup, canopy: BaseGeometry, cell_m: float = _LEAF_CELL_M) -> BaseGeometry:
    """The weed's leaves seen from above: its close-up 3-D points (odom x, y) each a disk of
    ``cell_m``, inside ``canopy``; the canopy itself if the close-up has no points. (A grass's
    blades fill a tenth of the disk its box spans: the dose is what lands on the leaves.)"""
    pts = np.asarray(cu.weed.footprint_odom, dtype=np.float64).reshape(-1, 2)
    if pts.shape[0] < 3:
        return canopy
    leaves = shapely.union_all(shapely.buffer(shapely.points(pts), cell_m, quad_segs=4))
    out = leaves.intersection(canopy)
    return out if out.area > 0 else canopy


def heat_hull(plan: FlamingPlan, plane_z: float, extension: float) -> BaseGeometry:
    """The convex hull of the plan's predicted heat footprint on the plane ``z = plane_z`` (odom,
    m; empty if the flame does not reach it)."""
    noz = np.asarray(plan.aim.T_odom_nozzle, dtype=np.float64)[:3, 3]
    fp = heat_footprint(plan.tube, plan.R, plane_z - float(noz[2]), 0.003, extension)
    if fp.empty:
        return Polygon()
    pts = fp.points + noz[:2]
    return MultiPoint([tuple(p) for p in pts]).convex_hull


def lethal_inset_m(plot: PlotConfig, dwell_s: float, base_dwell_s: float) -> float:
    """How far inside the heat footprint's edge a dwell of ``dwell_s`` gives no lethal dose:
    ``plot.dose_inset_m`` for the mission's ``base_dwell_s``, shrinking as 1/time (a cell nearer
    the edge sees cooler gas and takes longer to take the dose)."""
    return plot.dose_inset_m * base_dwell_s / max(dwell_s, 1e-3)


def shifted(ctx: StageContext, plan: FlamingPlan, d_xy: Array) -> FlamingPlan | None:
    """``plan`` with the nozzle moved ``d_xy`` (odom x, y, m) at the same height and orientation
    (its footprint moves with it), or None if the arm cannot reach it."""
    T = np.array(plan.aim.T_odom_nozzle, dtype=np.float64)
    T[0, 3] += float(d_xy[0])
    T[1, 3] += float(d_xy[1])
    sol = ctx.arm_model().solve(T, plan.aim.q)
    if sol is None:
        return None
    q, T_arm_ee, margin = sol
    fc = np.asarray(plan.aim.footprint_center, dtype=np.float64) + np.asarray(d_xy)[:2]
    aim = replace(
        plan.aim, T_odom_nozzle=T, T_arm_ee=T_arm_ee, q=q, footprint_center=fc, margin_rad=margin
    )
    return replace(plan, aim=aim)


def cover(
    ctx: StageContext,
    plot: PlotConfig,
    cu: Closeup,
    first: FlamingPlan,
    canopies: Sequence[Canopy],
) -> DosePlan:
    """The dwell's time and aim points (see the module docstring); ``first`` always among them."""
    m = ctx.m
    target = aim_target(ctx, cu)
    canopy = canopy_region(target)
    leaves = leaf_area(cu, canopy)
    area = float(leaves.area)
    hull = heat_hull(first, float(target.center[2]), m.flame_extension)

    def frac_of(geom: BaseGeometry) -> float:
        return float(geom.intersection(leaves).area) / area if area > 0 else 1.0

    first_frac = frac_of(hull.buffer(-lethal_inset_m(plot, m.dwell_s, m.dwell_s)))
    # the dwell's time first (no more ignitions): the shortest that covers enough
    longest = min(plot.dose_max_dwell_s, ctx.config.safety.max_burn_s)
    dwell_s = m.dwell_s
    while dwell_s < longest - 1e-9:
        if frac_of(hull.buffer(-lethal_inset_m(plot, dwell_s, m.dwell_s))) >= plot.dose_cover_frac:
            break
        dwell_s = min(dwell_s + _DWELL_STEP_S, longest)
    fp0 = hull.buffer(-lethal_inset_m(plot, dwell_s, m.dwell_s))
    covered = fp0.intersection(leaves)
    frac = frac_of(fp0)
    points = [first]
    if fp0.is_empty or plot.dose_max_points <= 1:
        return DosePlan(tuple(points), frac, first_frac, area, dwell_s)
    need = required_gap_m(plot, first.flame)
    c0 = np.asarray(fp0.centroid.coords[0], dtype=np.float64)
    centre = np.asarray(target.center[:2], dtype=np.float64)
    while frac < plot.dose_cover_frac and len(points) < plot.dose_max_points:
        best: tuple[float, Array] | None = None
        for ang in _DIRECTIONS:
            u = np.array([np.cos(ang), np.sin(ang)])
            for f in _OFFSETS_FRAC:
                want = centre + f * target.radius_m * u
                d = want - c0
                fp = affinity.translate(fp0, float(d[0]), float(d[1]))
                spill = float(fp.difference(canopy).area) / max(float(fp.area), 1e-12)
                if spill > plot.dose_max_spill:
                    continue
                gain = float(fp.intersection(leaves).difference(covered).area) / area
                if gain >= plot.dose_min_gain and (best is None or gain > best[0]):
                    best = (gain, d)
        if best is None:
            break
        d = best[1]
        cand = shifted(ctx, first, d)
        ok = False
        if cand is not None:
            gap = check(ctx, plot, cand, cu.ground_z, canopies)
            ok = gap.ok(need)
            ctx.ev.emit(
                "keepout",
                burn="dwell_point",
                margin_m=plot.crop_margin_m,
                ok=ok,
                required_m=round(need, 4),
                **gap.to_record(),
            )
        fp = affinity.translate(fp0, float(d[0]), float(d[1]))
        # covered even if not taken: the next point looks elsewhere instead of trying it again
        covered = covered.union(fp.intersection(leaves))
        if cand is None or not ok:
            continue
        points.append(cand)
        frac = min(frac + best[0], 1.0)
    return DosePlan(tuple(points), frac, first_frac, area, dwell_s)


def with_dwell(ctx: StageContext, dwell_s: float) -> StageContext:
    """``ctx`` whose mission dwells ``dwell_s`` (the dose's time; the trial's config untouched)."""
    if abs(dwell_s - ctx.m.dwell_s) < 1e-9:
        return ctx
    mission = ctx.config.mission.model_copy(update={"dwell_s": dwell_s})
    return replace(ctx, config=ctx.config.model_copy(update={"mission": mission}))


def _no_frames(frames: object) -> None:
    """(A further point's frames are not fitted: the first point's dwell fit checks the wind.)"""


def burn_points(ctx: StageContext, dose: DosePlan) -> float:
    """The further aim points of ``dose`` (after the first, which :func:`.flaming.dwell` burns),
    each for ``dwell_s``, the arm moving with the gas closed: to the first from above, then from
    point to point at the nozzle's height, retreating after the last. Events
    ``aim_point``, ``burn_end`` (``point``). Returns the seconds of confirmed flame."""
    total = 0.0
    dwell_s = dose.dwell_s
    for k, plan in enumerate(dose.points[1:], start=1):
        ctx.stage("aim", f"dose point {k + 1}/{len(dose.points)}")
        ctx.ev.emit("aim_point", point=k, model=ctx.flame_model, **plan.aim.to_record())
        if k == 1:
            move_to_plan(ctx, plan.aim)
        else:
            # from the last point at the same height, the gas closed: a few cm sideways, high
            # above the weed
            ctx.move_q(plan.aim.q)
        burned = 0.0
        for _ in range(3):
            res = burn(
                ctx,
                min(dwell_s - burned, ctx.config.safety.max_burn_s),
                _no_frames,
                plan.aim.footprint_center,
            )
            burned += res.burn_s
            if res.completed or dwell_s - burned < 0.2:
                break
        ctx.ev.emit("burn_end", point=k, burn_s=round(burned, 3), dwell_s=dwell_s)
        total += burned
    if len(dose.points) > 1:
        retreat(ctx, dose.points[-1].aim)
    return total
