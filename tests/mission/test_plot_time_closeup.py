"""The plot's close-up view on the arm's way to the flaming pose (``plot.closeup_toward_aim``):
of the clear views the close-up tries, the one the arm gets to and on to the flaming pose
soonest, timed on the simulator's clock (mission time, never wall clock)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flamectl.mission.approach import HOVER_M, hover_q, nozzle_reach
from flamectl.mission.camera_poses import clear_view, detour_s, torch_mask
from flamectl.mission.context import StageContext
from flamectl.mission.views import disk_points
from tests.mission.sim_stage import sim_stage_context


def _closeup_views(
    ctx: StageContext, tgt: np.ndarray, toward: np.ndarray | None
) -> np.ndarray | None:
    """:func:`clear_view` with the close-up's eyes, region and torch mask (closeup.py)."""
    arm_xy = ctx.chain().T_odom_arm[:3, 3]
    d = tgt - arm_xy
    d[2] = 0.0
    d /= float(np.linalg.norm(d))
    h = ctx.m.closeup_height_m
    eyes = [
        tgt - back * d + np.array([0.0, 0.0, z])
        for z in (h, h - 0.08, h + 0.08)
        for back in (0.2, 0.3, 0.1)
    ]
    cam = ctx.robot.rgbd.intrinsics
    blocked = torch_mask(ctx, "T_ee_rgbd", cam)
    region = disk_points(tgt, 1.3 * 0.04 + 0.02, float(tgt[2]))
    return clear_view(ctx, tgt, eyes, "T_ee_rgbd", cam, region, blocked, toward)


def _via_s(ctx: StageContext, q0: np.ndarray, q_via: np.ndarray, q_next: np.ndarray) -> float:
    """Mission seconds of the arm moving from ``q0`` through ``q_via`` to ``q_next``."""
    ctx.move_q(q0)
    t0 = ctx.robot.clock.now()
    ctx.move_q(q_via)
    ctx.move_q(q_next)
    return float(ctx.robot.clock.now() - t0)


def test_detour_is_the_largest_joint_move_of_each_leg() -> None:
    a, b, c = np.zeros(6), np.array([0.1, -0.4, 0, 0, 0, 0.2]), np.array([0.1, 0, 0, 0.3, 0, 0])
    assert np.isclose(detour_s(a, b, c), 0.4 + 0.4)
    assert np.isclose(detour_s(a, a, c), 0.3)


def test_the_closeup_toward_the_flaming_pose_gets_there_sooner(tmp_path: Path) -> None:
    with sim_stage_context(tmp_path, seed=3) as ctx:
        ground_z = 0.0
        T_oa = ctx.chain().T_odom_arm
        reach, hz = nozzle_reach(ctx, ground_z, None)
        for side in (0.0, 0.1, -0.1):
            # a weed at the sweet spot, straight ahead or a little aside, and its nozzle target
            aim = T_oa[:2, 3] + T_oa[:2, :2] @ np.array([reach, side])
            tgt = np.array([aim[0], aim[1], ground_z])
            q_hover = hover_q(ctx, aim, ground_z, None)
            assert q_hover is not None
            # the hover pose: the nozzle pointing down HOVER_M above its flaming height
            nz = ctx.chain(q_hover).T_odom_nozzle
            assert np.allclose(nz[:3, 3], [aim[0], aim[1], ground_z + hz + HOVER_M], atol=2e-3)
            assert nz[2, 2] < -0.999
            q0 = np.zeros(6)  # stowed, as after a walk
            ctx.move_q(q0)
            q_first = _closeup_views(ctx, tgt, None)
            q_near = _closeup_views(ctx, tgt, q_hover)
            assert q_first is not None and q_near is not None
            assert detour_s(q0, q_near, q_hover) <= detour_s(q0, q_first, q_hover) + 1e-9
            first_s = _via_s(ctx, q0, q_first, q_hover)
            near_s = _via_s(ctx, q0, q_near, q_hover)
            assert near_s <= first_s + 0.05, (side, near_s, first_s)
