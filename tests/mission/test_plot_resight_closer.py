"""The closer re-sighting (issue 14): a weed whose sighting burn left no heat on it (the aim counts
on the flame's hot gas past its visible tip reaching the weed's top, and there it did not: seed 2
w13 of the default plot, the nozzle 4.5 cm past the visible reach, 4.8 K on the weed) is sighted
once more with the *visible* tip at the weed (:func:`~flamectl.mission.plot_weed.closer_context`):
the same planner, its depth band moved down by the extension's reach, so the nozzle comes lower by
about that much and the visible flame itself reaches the weed's top."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from sim_stage import sim_stage_context

from flamectl.config.schema import PlotConfig
from flamectl.flame.footprint import extend_tube
from flamectl.mission.aim import AimTarget, plan_aim
from flamectl.mission.context import StageContext, vertical
from flamectl.mission.flame_estimate import FlameEstimate, depth_m
from flamectl.mission.plot_weed import closer_context, plot_context


def _flame(length_m: float = 0.30) -> FlameEstimate:
    s = np.linspace(0.0, 1.0, 20)
    # a light wind's bend: 4 cm sideways at the tip
    C = np.column_stack([0.04 * s**2, 0.0 * s, -length_m * s])
    return FlameEstimate(C, 0.012 + 0.02 * s, (), "test", np.array([0.01, 0.01, 0.01]), 16)


def _nozzle_z(ctx: StageContext, flame: FlameEstimate, target: AimTarget) -> float:
    m = ctx.m
    R = vertical(0.0)
    plan = plan_aim(
        flame.in_nozzle(R),
        R,
        target,
        ctx.arm_model(),
        min_nozzle_height_m=m.min_nozzle_height_m,
        max_nozzle_height_m=m.max_nozzle_height_m,
        model=m.aim_footprint,
        extension=m.flame_extension,
        min_penetration_m=m.min_penetration_m,
        max_tip_reach_m=m.max_tip_reach_m,
    )
    return float(plan.T_odom_nozzle[2, 3])


def test_the_closer_sighting_puts_the_visible_tip_at_the_weed(tmp_path: Path) -> None:
    with sim_stage_context(tmp_path) as sim:
        robot = sim.robot
        ctx = plot_context(sim, PlotConfig.for_simulator(2, 6.0, 15))
        flame = _flame()
        arm_x = float(robot.extrinsics["T_body_arm"][0, 3])
        top = 0.09
        target = AimTarget((arm_x + 0.55, 0.0, top), 0.06, 0.0)
        z_first = _nozzle_z(ctx, flame, target)
        near = closer_context(ctx, flame)
        z_near = _nozzle_z(near, flame, target)
        extra = depth_m(extend_tube(flame.tube, ctx.m.flame_extension).center) - depth_m(
            flame.center_rel
        )
        assert extra > 0.05
        # the first aim leaves the visible tip short of the weed's top (the hot gas reaches)
        assert z_first - top > depth_m(flame.center_rel)
        # the closer one: the visible flame reaches it, within the plot's tip band
        past = depth_m(flame.center_rel) - (z_near - top)
        assert ctx.m.min_penetration_m - 0.01 <= past <= ctx.m.max_tip_reach_m + 0.01
        assert z_first - z_near > 0.5 * extra
        # the rest of the mission's settings as they were
        assert near.m.flame_extension == ctx.m.flame_extension
        assert near.m.dwell_s == ctx.m.dwell_s
