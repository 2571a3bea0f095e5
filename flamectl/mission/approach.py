"""Stage: the approach. The stand-off pose (:mod:`.plan_base`) that puts the nozzle position the
estimated flame needs at the arm's flaming sweet spot; the base walks there, takes the close-up
(:mod:`.closeup`), and walks again while the nozzle target is off the sweet spot. Returns the last
:class:`~flamectl.mission.closeup.Closeup`.

The nozzle height comes from the paper's flame-tip approach: the estimated flame's tip (continued
by ``flame_extension``) just reaches the weed's top, ``min_penetration_m`` .. ``max_tip_reach_m``
past it. Events: ``workspace``, ``base_goal``, ``base_arrived``, ``weed_located``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from flamectl.flame.footprint import extend_tube, heat_footprint
from flamectl.hardware.interfaces import Pose2D
from flamectl.mission.closeup import Closeup, take_closeup
from flamectl.mission.context import NotATarget, RunCache, StageContext, StageError, vertical
from flamectl.mission.flame_estimate import FlameEstimate
from flamectl.mission.localize import PlantLocation
from flamectl.mission.plan_base import (
    BaseGoal,
    BodyShape,
    PlanningError,
    Plant,
    plan_base,
    sweet_spot,
    weed_in_arm,
)
from flamectl.mission.survey import Target

Array = NDArray[np.float64]


#: ``in_reach(ctx, aim_xy, ground_z, flaming_h)``: whether the base may stay where it is (the
#: nozzle target already inside the arm's flaming workspace; the plot's stops, :mod:`.plot_reach`).
ReachTest = Callable[[StageContext, Array, float, "float | None"], bool]

#: A repositioning step (the plot's: ``unstowed_steps``) walked with the arm where it is, not
#: stowed first: at most this long (m) and turning at most ``UNSTOWED_TURN_RAD``, with the torch
#: and flange at least ``UNSTOWED_CLEAR_M`` above every plant top within reach of their path.
#: Spot walks with an arm held out (spot-sdk python/examples/arm_and_mobility_command/
#: arm_and_mobility_command.py: one synchronized arm + mobility command; arm_with_body_follow:
#: the body walks while the hand is deployed); the Z1 is a payload Spot does not know about, so
#: only short, slow steps keep the moved mass close to where the stand was balanced.
UNSTOWED_STEP_M = 0.5
UNSTOWED_TURN_RAD = 0.8
UNSTOWED_CLEAR_M = 0.15
#: Stand-off distances (m, from the sweet spot) tried when no bearing is free at the sweet spot.
REACH_FALLBACK_M = (0.05, -0.05)


def approach(
    ctx: StageContext,
    target: Target,
    flame: FlameEstimate,
    in_reach: ReachTest | None = None,
    unstowed_steps: bool = False,
) -> Closeup:
    """Walk to the target, take the close-up; walk again if the nozzle target is off the sweet
    spot (at most ``max_base_corrections`` times). With ``in_reach``, no walk while it holds;
    with ``unstowed_steps``, a short step clear of the plants keeps the arm out
    (:func:`arm_may_stay_out`)."""
    m = ctx.m
    ground_z = target.ground_z
    plant = target.plant
    others = [p for p in target.scene.plants if p is not plant]
    aim_xy, flaming_h = nozzle_target(ctx, flame, plant, ground_z)
    if in_reach is None or not in_reach(ctx, aim_xy, ground_z, flaming_h):
        plan_and_walk(ctx, aim_xy, [*others, plant], ground_z, flaming_h, unstowed_steps)
    expect = plant.center_odom[:2]
    arm_xy = ctx.robot.extrinsics["T_body_arm"][:2, 3]
    radius = plant.radius_m
    located: tuple[PlantLocation, ...] = ()
    for attempt in range(m.max_base_corrections + 1):
        try:
            cu = take_closeup(ctx, expect, radius, ground_z, target.rgbd_camera)
        except NotATarget as err:
            raise NotATarget(str(err), err.ground_z, located) from err
        weed, ground_z, located = cu.weed, cu.ground_z, (cu.weed,)
        radius = weed.radius_m
        aim_xy, flaming_h = nozzle_target(ctx, flame, weed, ground_z)
        wx, wy = weed_in_arm(ctx.robot.base.pose(), weed.center_odom, arm_xy)
        nx, ny = weed_in_arm(ctx.robot.base.pose(), aim_xy, arm_xy)
        reach, _ = nozzle_reach(ctx, ground_z, flaming_h)
        off = float(np.hypot(nx - reach, ny))
        ctx.ev.emit(
            "weed_located",
            attempt=attempt,
            ground_z=round(ground_z, 4),
            weed_in_arm=[round(wx, 4), round(wy, 4)],
            nozzle_in_arm=[round(nx, 4), round(ny, 4)],
            off_sweet_spot_m=round(off, 4),
            neighbours=[p.to_record() for p in cu.neighbours],
            **weed.to_record(),
        )
        if off <= m.reach_tolerance_m or attempt == m.max_base_corrections:
            return cu
        if in_reach is not None and in_reach(ctx, aim_xy, ground_z, flaming_h):
            return cu
        expect = weed.center_odom[:2]
        plan_and_walk(ctx, aim_xy, [*cu.neighbours, weed], ground_z, flaming_h, unstowed_steps)
    raise AssertionError("unreachable")  # pragma: no cover


def nozzle_reach(
    ctx: StageContext, ground_z: float, flaming_h: float | None
) -> tuple[float, float]:
    """(distance ahead of the arm base, height above the ground) of the flaming sweet spot for
    the nozzle: straight ahead, pointing down, the middle of the distances the arm reaches
    at the flaming height ``flaming_h`` (None or lower than the arm gets: just above the lowest
    it can get there). Cached per run."""
    m, cache = ctx.m, ctx.cache
    T_ob = np.asarray(ctx.robot.base.T_odom_body())
    h = round(float(T_ob[2, 3] - ground_z), 2)
    want = None if flaming_h is None else round(float(flaming_h) / 0.02) * 0.02
    key = (h, want)
    if key in cache.reach_m:
        return cache.reach_m[key], cache.reach_height_m[key]
    ctx.stage("base", "finding the flaming workspace")
    T0 = np.eye(4)
    T0[2, 3] = ground_z + h
    arm = ctx.arm_model(T0)
    ax = arm.T_odom_arm[:3, 3]

    def ok(r: float, hz: float) -> bool:
        for roll in list(cache.nozzle_rolls_deg):
            T = np.eye(4)
            T[:3, :3] = vertical(roll)
            T[:3, 3] = [ax[0] + r, ax[1], ground_z + hz]
            if arm.solve(T, None) is not None:
                RunCache.prefer(cache.nozzle_rolls_deg, roll)
                return True
        return False

    # the lowest height reachable half a metre ahead, then the distances at 3 cm above it
    # (or at the flaming height asked for, if higher)
    hz = None
    for cand in np.arange(max(m.min_nozzle_height_m, 0.15), m.max_nozzle_height_m, 0.02):
        if ok(0.5, float(cand)):
            hz = float(cand)
            break
    if hz is None:
        msg = "base planning: the arm cannot point the nozzle down anywhere half a metre ahead"
        raise StageError(msg)
    hz = max(hz + 0.03, min(want, m.max_nozzle_height_m) if want is not None else 0.0)
    r = sweet_spot(lambda d: ok(d, hz), lo_m=0.3, hi_m=0.75, step_m=0.025)
    cache.reach_m[key] = r
    cache.reach_height_m[key] = hz
    ctx.ev.emit("workspace", reach_m=r, nozzle_height_m=round(hz, 3), body_height_m=h)
    return r, hz


def flaming_height(
    ctx: StageContext, flame: FlameEstimate, weed_top_z: float, ground_z: float
) -> float | None:
    """The nozzle height above the ground at which the estimated flame's tip (continued by
    ``flame_extension``) just reaches the weed's top (the paper's flame-tip approach), or None
    (tip-aiming off)."""
    m = ctx.m
    if m.max_tip_reach_m is None:
        return None
    t = extend_tube(flame.tube, m.flame_extension)
    drop = -float(np.min(t.center[:, 2]))
    return weed_top_z - ground_z + drop - 0.5 * (m.min_penetration_m + m.max_tip_reach_m)


def nozzle_target(
    ctx: StageContext, flame: FlameEstimate, plant: PlantLocation, ground_z: float
) -> tuple[Array, float | None]:
    """Where the nozzle must be (odom x, y) for the estimated flame's heat to land on ``plant``,
    and the flaming height (see :func:`flaming_height`) that was planned for."""
    weed_xy = plant.center_odom[:2]
    weed_top_z = float(plant.center_odom[2])
    flaming_h = flaming_height(ctx, flame, weed_top_z, ground_z)
    _, hz = nozzle_reach(ctx, ground_z, flaming_h)
    fp = heat_footprint(
        flame.tube, np.eye(3), weed_top_z - (ground_z + hz), 0.004, ctx.m.flame_extension
    )
    if fp.empty:
        return np.asarray(weed_xy, dtype=np.float64)[:2], flaming_h
    return np.asarray(weed_xy, dtype=np.float64)[:2] - fp.centroid, flaming_h


def plan_and_walk(
    ctx: StageContext,
    aim_xy: Array,
    plants: Sequence[PlantLocation],
    ground_z: float,
    flaming_h: float | None,
    unstowed_ok: bool = False,
) -> None:
    """Walk so that ``aim_xy`` (where the nozzle must be) lies at the arm's flaming sweet spot,
    the body's footprint clear of ``plants``; the arm stowed first unless ``unstowed_ok`` and
    :func:`arm_may_stay_out`."""
    ctx.stage("base", "planning")
    reach, _ = nozzle_reach(ctx, ground_z, flaming_h)
    others = [
        Plant(
            (float(p.center_odom[0]), float(p.center_odom[1])),
            p.radius_m,
            float(p.center_odom[2] - ground_z),
        )
        for p in plants
    ]
    cur = ctx.robot.base.pose()
    goal = stand_off(aim_xy, cur, others, ctx.robot.extrinsics["T_body_arm"][:2, 3], reach)
    ctx.ev.emit(
        "base_goal",
        reach_m=round(reach, 3),
        aim_xy=[round(float(v), 4) for v in aim_xy[:2]],
        **goal.to_record(),
    )
    step = float(np.hypot(goal.pose.x - cur.x, goal.pose.y - cur.y))
    turn = abs(float(np.angle(np.exp(1j * (goal.pose.yaw - cur.yaw)))))
    out = unstowed_ok and arm_may_stay_out(ctx, plants, step, turn)
    ctx.stage("base", f"walking {step:.2f} m" + (" (arm out)" if out else ""))
    if not out:
        ctx.stow()
    ctx.robot.base.walk_to(goal.pose, timeout_s=ctx.config.base.walk_timeout_s)
    got = ctx.robot.base.pose()
    ctx.ev.emit(
        "base_arrived",
        pose={"x": round(got.x, 4), "y": round(got.y, 4), "yaw": round(got.yaw, 4)},
        error_m=round(float(np.hypot(got.x - goal.pose.x, got.y - goal.pose.y)), 4),
    )


def stand_off(
    aim_xy: Array, current: Pose2D, plants: Sequence[Plant], arm_xy: Array, reach_m: float
) -> BaseGoal:
    """:func:`.plan_base.plan_base` at the sweet spot ``reach_m``; if every bearing is blocked
    there, at ``REACH_FALLBACK_M`` nearer or farther (still inside the arm's flaming workspace
    around the sweet spot; the aim's IK has the last word). A low flaming height in a strong wind
    shortens the sweet spot, and the feet then stand among the plants on every side (seed 0
    strong, w03: every bearing blocked at 0.44 m, free at 0.45 m)."""
    try:
        return plan_base(aim_xy, current, plants, arm_xy=arm_xy, reach_m=reach_m, body=BodyShape())
    except PlanningError as err:
        first = err
    for d in REACH_FALLBACK_M:
        try:
            return plan_base(
                aim_xy, current, plants, arm_xy=arm_xy, reach_m=reach_m + d, body=BodyShape()
            )
        except PlanningError:
            continue
    raise first


def arm_may_stay_out(
    ctx: StageContext, plants: Sequence[PlantLocation], step_m: float, turn_rad: float
) -> bool:
    """Whether a base step of ``step_m`` turning ``turn_rad`` may be walked with the arm where
    it is (``UNSTOWED_*``): short, and the nozzle and flange (odom z) at least
    ``UNSTOWED_CLEAR_M`` above the top of every plant their path could pass over."""
    if step_m > UNSTOWED_STEP_M or turn_rad > UNSTOWED_TURN_RAD:
        return False
    ch = ctx.chain()
    pts = np.array([ch.T_odom_nozzle[:3, 3], ch.T_odom_ee[:3, 3]])
    body = np.asarray(ctx.robot.base.T_odom_body())[:2, 3]
    # a point r from the body sweeps at most step + r * turn sideways
    sweep = step_m + float(np.max(np.linalg.norm(pts[:, :2] - body, axis=1))) * turn_rad
    for p in plants:
        c = np.asarray(p.center_odom, dtype=np.float64)
        near = np.linalg.norm(pts[:, :2] - c[:2], axis=1) <= sweep + p.radius_m + 0.05
        if np.any(near & (pts[:, 2] < c[2] + UNSTOWED_CLEAR_M)):
            return False
    return True
