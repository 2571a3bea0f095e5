"""The plot's aim: a flaming pose whose predicted flame stays clear of every crop canopy.

Before every burn of a plot (sighting and dwell) the predicted heat footprint of the planned flame
(:func:`.keepout.clearance`: the fitted 3-D flame on the ground and at the crops' canopy heights)
must stay ``plot.crop_margin_m`` plus the flame estimate's frame-to-frame tip spread
(:attr:`.flame_estimate.FlameEstimate.tip_spread_h_m`: the flame wanders that far) off every crop.
The default aim (:func:`.flaming_plan.plan_flaming`: nozzle straight down) is taken when it clears;
else the flame is **turned away from the crop** (:func:`_candidates`, the least extrapolated
first): the footprint moved off the crop side of the weed (up to ``plot.aim_max_shift_frac`` of
its radius; a lethal dose needs 60 % of the canopy, not all of it), then the torch tilted by
``plot.aim_tilts_deg`` away from the crop, along the row or against the flame's own bend, each at
the rolls the arm prefers; for every orientation :func:`.aim.plan_aim` chooses the nozzle height
and places the nozzle within the arm's reachable set. The first candidate that clears wins; if
none does (``plot.aim_max_candidates`` tried), the weed is skipped ``too close to crop``.

The flame of a tilted nozzle is predicted from the estimate for a nozzle pointing down
(:func:`tilted_flame`): the jet leaves along the nozzle's axis, and what the wind and buoyancy did
to the estimated flame — its displacement from a straight jet at each arc length, in the world —
is added to it (the simulator's and a real torch's jet superpose the same way to first order).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from flamectl.config.schema import PlotConfig
from flamectl.flame.tube import Tube
from flamectl.mission.aim import AimError, nozzle_rotation, plan_aim
from flamectl.mission.closeup import Closeup
from flamectl.mission.context import RunCache, StageContext
from flamectl.mission.flame_estimate import FlameEstimate
from flamectl.mission.flaming_plan import FlamingPlan, aim_target, plan_flaming, with_flame_spread
from flamectl.mission.keepout import Canopy, Clearance, clearance

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ClearPlan:
    """A flaming plan, its clearance from the crops, the clearance it needed (m), and how it was
    turned (tilt from straight down and its azimuth, rad; 0, None: the default aim)."""

    plan: FlamingPlan
    gap: Clearance
    required_m: float
    tilt_rad: float = 0.0
    azimuth_rad: float | None = None
    shift_xy_m: tuple[float, float] | None = None

    @property
    def ok(self) -> bool:
        return self.gap.ok(self.required_m)

    def to_record(self) -> dict[str, object]:
        az = None if self.azimuth_rad is None else round(float(np.degrees(self.azimuth_rad)), 1)
        return {
            "ok": self.ok,
            "required_m": round(self.required_m, 4),
            "tilt_deg": round(float(np.degrees(self.tilt_rad)), 1),
            "azimuth_deg": az,
            "height_m": round(self.plan.aim.height_m, 4),
            **self.gap.to_record(),
            **(
                {"shift_m": [round(v, 4) for v in self.shift_xy_m]}
                if self.shift_xy_m is not None
                else {}
            ),
        }


def tilted_flame(flame: FlameEstimate, R_odom_nozzle: Array) -> Tube:
    """The estimated flame predicted for a nozzle at ``R_odom_nozzle``, in that nozzle's {H} (see
    the module docstring); for a nozzle pointing down it is :meth:`FlameEstimate.in_nozzle`."""
    C = np.asarray(flame.center_rel, dtype=np.float64)
    R = np.asarray(R_odom_nozzle, dtype=np.float64)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(C, axis=0), axis=1))])
    down = np.array([0.0, 0.0, -1.0])
    deviation = C - s[:, None] * down[None, :]  # the wind's and buoyancy's doing (odom axes)
    C_t = s[:, None] * R[:, 2][None, :] + deviation
    return Tube(C_t @ R, np.asarray(flame.radius, dtype=np.float64))


def required_gap_m(plot: PlotConfig, flame: FlameEstimate) -> float:
    """The clearance every burn needs: the margin and the flame's frame-to-frame tip spread."""
    return plot.crop_margin_m + flame.tip_spread_h_m


def check(
    ctx: StageContext,
    plot: PlotConfig,
    plan: FlamingPlan,
    ground_z: float,
    canopies: Sequence[Canopy],
) -> Clearance:
    """The plan's predicted flame against the crops (:func:`.keepout.clearance`)."""
    return clearance(
        plan.tube,
        plan.R,
        plan.aim.T_odom_nozzle,
        ground_z,
        canopies,
        extension=ctx.m.flame_extension,
    )


def aim_oriented(
    ctx: StageContext,
    cu: Closeup,
    flame: FlameEstimate,
    R: Array,
    *,
    shift_xy_m: Array | None = None,
    min_h: float | None = None,
    max_h: float | None = None,
) -> FlamingPlan:
    """The flaming pose for the nozzle orientation ``R`` (the planner's search over the nozzle's
    position), the footprint centred ``shift_xy_m`` (odom, m) off the weed's centre, heights within
    [``min_h``, ``max_h``] (default: the mission's band)."""
    m = ctx.m
    tube = tilted_flame(flame, R)
    lo = m.min_nozzle_height_m if min_h is None else max(min_h, m.min_nozzle_height_m)
    hi = m.max_nozzle_height_m if max_h is None else min(max_h, m.max_nozzle_height_m)
    if hi <= lo:
        msg = "aim: empty nozzle height band"
        raise AimError(msg)
    target = with_flame_spread(aim_target(ctx, cu), flame)
    if shift_xy_m is not None:
        x, y, z = target.center
        target = replace(target, center=(x + float(shift_xy_m[0]), y + float(shift_xy_m[1]), z))
    plan = plan_aim(
        tube,
        R,
        target,
        ctx.arm_model(),
        min_nozzle_height_m=lo,
        max_nozzle_height_m=hi,
        q_seed=ctx.seed.q,
        max_ik=4,
        model=m.aim_footprint,
        extension=m.flame_extension,
        min_penetration_m=m.min_penetration_m,
        max_tip_reach_m=m.max_tip_reach_m,
    )
    return FlamingPlan(R, tube, plan, flame)


@dataclass(frozen=True)
class _Candidate:
    """A turned-away aim to try: the tilt (rad) toward ``azimuth_rad``, the roll (rad), the
    footprint's shift off the weed centre away from the crop (odom x, y, m)."""

    tilt_rad: float
    azimuth_rad: float | None
    roll_rad: float
    shift_xy_m: Array


def _candidates(
    ctx: StageContext, plot: PlotConfig, cu: Closeup, crop: Canopy | None, flame: FlameEstimate
) -> Iterator[_Candidate]:
    """The turned-away aims, the least extrapolated first: the nozzle still pointing down with the
    footprint moved off the crop side of the weed (by up to ``plot.aim_max_shift_frac`` of its
    radius), then tilts (``plot.aim_tilts_deg``) away from the crop, along the row and against the
    flame's own bend (the wind's push), each unshifted and shifted."""
    weed_xy = np.asarray(cu.weed.center_odom[:2], dtype=np.float64)
    away = np.zeros(2)
    azimuths: list[float] = []
    if crop is not None:
        v = weed_xy - np.asarray(crop.xy, dtype=np.float64)
        away = v / max(float(np.linalg.norm(v)), 1e-9)
        a = float(np.arctan2(away[1], away[0]))
        azimuths += [a, a + np.pi / 2, a - np.pi / 2]
    bend = np.asarray(flame.center_rel[-1, :2], dtype=np.float64)
    if float(np.linalg.norm(bend)) > 0.01:
        azimuths.append(float(np.arctan2(-bend[1], -bend[0])))
    r = float(cu.weed.radius_m)
    shifts = [f * plot.aim_max_shift_frac * r * away for f in (1 / 3, 2 / 3, 1.0)]
    rolls = [float(np.radians(v)) for v in list(ctx.cache.nozzle_rolls_deg)[:2]]
    if crop is not None:
        for sh in shifts:
            yield _Candidate(0.0, None, rolls[0], sh)
    for tilt in plot.aim_tilts_deg:
        for az in azimuths:
            for sh in (np.zeros(2), shifts[1]):
                for roll in rolls:
                    yield _Candidate(float(np.radians(tilt)), az, roll, sh)


def plan_clear(
    ctx: StageContext,
    plot: PlotConfig,
    cu: Closeup,
    flame: FlameEstimate,
    canopies: Sequence[Canopy],
    burn: str,
) -> ClearPlan:
    """The flaming plan for ``burn`` (``sighting`` / ``dwell``) that clears the crops (see the
    module docstring); every candidate's clearance is logged (``keepout``), the chosen one as
    ``keepout_plan``. Raises :class:`~.context.StageError` if not even the default aim exists;
    returns a plan that does not clear (``ok`` False) only when no candidate does."""
    need = required_gap_m(plot, flame)
    ground_z = cu.ground_z

    def scored(plan: FlamingPlan, c: _Candidate | None = None) -> ClearPlan:
        gap = check(ctx, plot, plan, ground_z, canopies)
        if c is None:
            cp = ClearPlan(plan, gap, need)
        else:
            sh = (float(c.shift_xy_m[0]), float(c.shift_xy_m[1]))
            cp = ClearPlan(plan, gap, need, c.tilt_rad, c.azimuth_rad, sh)
        ctx.ev.emit("keepout", burn=burn, margin_m=plot.crop_margin_m, **cp.to_record())
        return cp

    first = scored(plan_flaming(ctx, cu, flame))
    if first.ok or not plot.aim_turn_away:
        return _chosen(ctx, burn, first)
    crop = canopies[first.gap.crop] if first.gap.crop is not None else None
    best = first
    tried = 0
    for c in _candidates(ctx, plot, cu, crop, flame):
        if tried >= plot.aim_max_candidates:
            break
        R = nozzle_rotation(c.azimuth_rad or 0.0, c.tilt_rad, c.roll_rad)
        try:
            plan = aim_oriented(ctx, cu, flame, R, shift_xy_m=c.shift_xy_m)
        except AimError:
            continue
        tried += 1
        cp = scored(plan, c)
        if cp.ok:
            RunCache.prefer(ctx.cache.nozzle_rolls_deg, float(np.degrees(c.roll_rad)))
            return _chosen(ctx, burn, cp)
        if cp.gap.gap_m > best.gap.gap_m:
            best = cp
    ctx.ev.emit("keepout_no_clear_plan", burn=burn, tried=tried, **best.to_record())
    return best


def _chosen(ctx: StageContext, burn: str, cp: ClearPlan) -> ClearPlan:
    ctx.ev.emit("keepout_plan", burn=burn, **cp.to_record())
    return cp
