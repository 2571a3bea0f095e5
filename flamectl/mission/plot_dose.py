"""A dwell sized to the weed: longer, and at several aim points, when one footprint does not
cover the canopy.

One dwell of ``dwell_s`` at one aim point heats the flame's footprint on the weed (20–40 cm²),
while a weed's canopy reaches 200 cm²: a large weed then gets the lethal dose on too little of it.

Two models predict a dwell's lethal cover (``plot.dose_model``). **measured** (opt-in,
:func:`measured_cover`): the burner's measured ground heating (:mod:`.dose_model`) — what drives
the lethal cover is how far above the weed the visible flame ends and how long it dwells (the
hot gas past the tip and its wall jet; 3 s heat 104 cm² to the dose with the tip at the weed's
top, 54 cm² 4 cm above it, none 8 cm above), not the flame's cross-section there. The lethal and
hot areas are disks on the weed's leaves where the plan aims; the dwell is the shortest that
covers ``plot.dose_lethal_cover`` of the leaves with its disk off by ``plot.dose_aim_error_m``,
its predicted hot spot kept ``plot.dose_min_precision`` inside the weed's box; and with
``plot.dose_aim_standoff`` the aim itself puts the tip at the height (within
``plot.dose_standoff_m``) that kills soonest (:func:`standoff_context`): a large weed gets the
flame lower, a small one higher. A flame bent by a strong wind (its tip further than
``plot.dose_measured_min_cos`` from straight down) takes the inset model: its lethal region runs
downwind of the aim, which the disks do not see. **inset** (the default, below):
the predicted *lethal* footprint of a dwell is the aim planner's heat footprint on the target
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

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely import affinity
from shapely.geometry import MultiPoint, Point, Polygon
from shapely.geometry.base import BaseGeometry

from flamectl.config.schema import PlotConfig
from flamectl.flame.footprint import extend_tube, heat_footprint
from flamectl.mission.aim import AimTarget
from flamectl.mission.burning import burn
from flamectl.mission.closeup import Closeup
from flamectl.mission.context import StageContext
from flamectl.mission.dose_model import hot_area_m2, lethal_area_m2, tip_cos, tip_standoff_m
from flamectl.mission.flame_estimate import FlameEstimate, depth_m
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
    model: str = "inset"
    standoff_m: float | None = None
    precision_pred: float | None = None

    def to_record(self) -> dict[str, object]:
        extra: dict[str, object] = {}
        if self.standoff_m is not None:
            extra["standoff_m"] = round(self.standoff_m, 4)
        if self.precision_pred is not None:
            extra["precision_pred"] = round(self.precision_pred, 4)
        return {
            "model": self.model,
            **extra,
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
    if measured_applies(plot, np.asarray(first.tube.center) @ np.asarray(first.R).T):
        return measured_cover(ctx, plot, cu, first)
    return inset_cover(ctx, plot, cu, first, canopies)


def measured_applies(plot: PlotConfig, center_odom_rel: Array) -> bool:
    """Whether the ``measured`` model sizes the dose of a flame (centre (N, 3), odom axes from
    the nozzle): chosen, and the flame's tip within ``plot.dose_measured_min_cos`` of straight
    down (a strong wind's bent flame takes the ``inset`` model)."""
    return plot.dose_model == "measured" and tip_cos(center_odom_rel) >= plot.dose_measured_min_cos


def _disk(xy: Array, area_m2: float) -> BaseGeometry:
    if area_m2 <= 0:
        return Polygon()
    return Point(float(xy[0]), float(xy[1])).buffer(float(np.sqrt(area_m2 / np.pi)), 32)


@dataclass(frozen=True)
class _Weed:
    """What the measured model needs of a weed: its leaves and their area (m²), the box its hot
    spot should stay in, the target plane's height above the ground (m)."""

    leaves: BaseGeometry
    area_m2: float
    box: BaseGeometry
    height_m: float


def _weed(ctx: StageContext, cu: Closeup) -> tuple[_Weed, AimTarget]:
    target = aim_target(ctx, cu)
    canopy = canopy_region(target)
    leaves = leaf_area(cu, canopy)
    height = max(float(target.center[2]) - float(cu.ground_z), 0.0)
    return _Weed(leaves, float(leaves.area), shapely.envelope(canopy), height), target


def _dwell_times(plot: PlotConfig, longest: float) -> list[float]:
    t = min(plot.dose_min_dwell_s, longest)
    times = [t]
    while t < longest - 1e-9:
        t = min(t + _DWELL_STEP_S, longest)
        times.append(t)
    return times


@dataclass(frozen=True)
class _Dose:
    dwell_s: float
    cover: float
    precision: float


def _measured_dose(
    plot: PlotConfig, weed: _Weed, centre: Array, standoff_m: float, cos: float, longest: float
) -> tuple[_Dose, Callable[[float], float]]:
    """The measured model's dwell for a flame whose visible tip ends ``standoff_m`` above the
    weed's top, aimed at ``centre`` (odom x, y), and the cover it predicts for any dwell (see
    :func:`measured_cover`)."""
    e = plot.dose_aim_error_m
    shifts = [np.zeros(2)] + [
        e * np.array([np.cos(a), np.sin(a)]) for a in np.radians(np.arange(0.0, 360.0, 45.0))
    ]
    soil_standoff = standoff_m + weed.height_m

    def frac(t: float) -> float:
        # the flame's reach scatters 1-2 cm (flicker, wind, the fit): the lethal disk as if
        # the tip ended that much higher (near the tip the lethal area falls steeply)
        a = lethal_area_m2(standoff_m + plot.dose_reach_margin_m, t, cos)
        if weed.area_m2 <= 0:
            return 1.0 if a > 0 else 0.0
        return min(
            float(_disk(centre + d, a).intersection(weed.leaves).area) / weed.area_m2
            for d in shifts
        )

    def precision(t: float) -> float:
        on_leaves = _disk(centre, hot_area_m2(standoff_m, t, cos)).intersection(weed.leaves)
        on_soil = _disk(centre, hot_area_m2(soil_standoff, t, cos)).difference(weed.leaves)
        hot = on_leaves.union(on_soil)
        return float(hot.intersection(weed.box).area) / float(hot.area) if hot.area > 0 else 1.0

    times = _dwell_times(plot, longest)
    chosen = _Dose(times[0], frac(times[0]), precision(times[0]))
    for t in times[1:]:
        if chosen.cover >= plot.dose_lethal_cover:
            break
        p = precision(t)
        if p < plot.dose_min_precision:
            break
        chosen = _Dose(t, frac(t), p)
    return chosen, frac


def measured_cover(
    ctx: StageContext, plot: PlotConfig, cu: Closeup, first: FlamingPlan
) -> DosePlan:
    """The dwell's time from the burner's measured heating (:mod:`.dose_model`): the plan's
    visible flame ends ``standoff`` above the weed's top (the soil beside it that much plus the
    weed's height lower); a dwell of ``t`` heats a disk of :func:`.dose_model.lethal_area_m2`
    to the dose, centred where the plan aims. The dwell is the shortest (from
    ``plot.dose_min_dwell_s`` in 0.5 s steps, up to ``plot.dose_max_dwell_s`` and
    ``safety.max_burn_s``) whose lethal disk, moved ``plot.dose_aim_error_m`` in its worst
    direction, covers ``plot.dose_lethal_cover`` of the leaves — but none longer than the
    shortest whose predicted hot spot (the hot disk on the leaves, the soil's hot disk off them)
    falls below ``plot.dose_min_precision`` inside the weed's box: then the longest that keeps it.
    One aim point (further points need the ``inset`` model)."""
    weed, target = _weed(ctx, cu)
    noz = np.asarray(first.aim.T_odom_nozzle, dtype=np.float64)[:3, 3]
    C = np.asarray(first.tube.center, dtype=np.float64) @ np.asarray(first.R).T
    standoff = tip_standoff_m(C, float(noz[2]), float(target.center[2]))
    centre = np.asarray(first.aim.footprint_center, dtype=np.float64)[:2]
    longest = min(plot.dose_max_dwell_s, ctx.config.safety.max_burn_s)
    dose, frac = _measured_dose(plot, weed, centre, standoff, tip_cos(C), longest)
    return DosePlan(
        (first,),
        dose.cover,
        frac(ctx.m.dwell_s),
        weed.area_m2,
        dose.dwell_s,
        model="measured",
        standoff_m=standoff,
        precision_pred=dose.precision,
    )


def best_standoff_m(
    ctx: StageContext, plot: PlotConfig, cu: Closeup, flame: FlameEstimate
) -> tuple[float, _Dose]:
    """The visible tip's height above the weed's top (m, in ``plot.dose_standoff_m``'s range,
    1 cm steps) whose measured dose kills the weed soonest: the lethal cover reached with the
    hot spot inside its box (``plot.dose_min_precision``), the shortest dwell, the highest tip
    on a tie (the flame spreads least); if no height does, the one that covers most with the hot
    spot inside the box, else the one that covers most."""
    weed, target = _weed(ctx, cu)
    centre = np.asarray(target.center[:2], dtype=np.float64)
    cos = tip_cos(np.asarray(flame.center_rel, dtype=np.float64))
    longest = min(plot.dose_max_dwell_s, ctx.config.safety.max_burn_s)
    lo, hi = plot.dose_standoff_m
    best: tuple[tuple[bool, float, float], float, _Dose] | None = None
    for s in np.arange(hi, lo - 1e-9, -0.01):
        dose, _ = _measured_dose(plot, weed, centre, float(s), cos, longest)
        clean = dose.precision >= plot.dose_min_precision
        ok = clean and dose.cover >= plot.dose_lethal_cover
        key = (ok, clean, -dose.dwell_s if ok else dose.cover)
        if best is None or key > best[0]:
            best = (key, float(s), dose)
    assert best is not None
    return best[1], best[2]


def standoff_context(
    ctx: StageContext, plot: PlotConfig, cu: Closeup, flame: FlameEstimate
) -> StageContext:
    """``ctx`` whose aim puts the visible tip :func:`best_standoff_m` above the weed's top
    (``plot.dose_aim_standoff``; the aim's depth band for the extended flame, ±1 cm, moved
    there: :func:`flamectl.flame.footprint.extend_tube`'s reach past the visible tip less the
    standoff); event ``dose_standoff``. Unchanged when off or where the ``inset`` model sizes the
    dose (:func:`measured_applies`)."""
    if not plot.dose_aim_standoff or not measured_applies(plot, flame.center_rel):
        return ctx
    s, dose = best_standoff_m(ctx, plot, cu, flame)
    m = ctx.m
    extra = max(
        depth_m(extend_tube(flame.tube, m.flame_extension).center) - depth_m(flame.center_rel),
        0.0,
    )
    reach = extra - s
    upd = {"min_penetration_m": max(reach - 0.01, 0.0), "max_tip_reach_m": max(reach + 0.01, 0.0)}
    ctx.ev.emit(
        "dose_standoff",
        standoff_m=round(s, 3),
        dwell_s=dose.dwell_s,
        cover_pred=round(dose.cover, 4),
        precision_pred=round(dose.precision, 4),
        **{k: round(v, 4) for k, v in upd.items()},
    )
    mission = ctx.config.mission.model_copy(update=upd)
    return replace(ctx, config=ctx.config.model_copy(update={"mission": mission}))


def inset_cover(
    ctx: StageContext,
    plot: PlotConfig,
    cu: Closeup,
    first: FlamingPlan,
    canopies: Sequence[Canopy],
) -> DosePlan:
    """The ``inset`` model's dwell time and aim points (see the module docstring)."""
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
