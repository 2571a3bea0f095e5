"""``plot.aim_nearest_roll``: the weed's aim tries first the nozzle roll the arm reaches from the
close-up with the smallest joint move — timed on the simulator's clock (mission time): after a
parking burn at another roll, the first roll tried turned the wrist round (1.8 s against 0.6 s)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np

from flamectl.mission.approach import nozzle_reach, nozzle_target
from flamectl.mission.camera_poses import clear_view, torch_mask
from flamectl.mission.context import StageContext, vertical
from flamectl.mission.flame_estimate import FlameEstimate
from flamectl.mission.plot_weed import prefer_nearest_roll
from flamectl.mission.views import disk_points
from tests.mission.sim_stage import sim_stage_context


def _flame() -> FlameEstimate:
    C = np.zeros((20, 3))
    C[:, 2] = -np.linspace(0.0, 0.3, 20)
    return FlameEstimate(C, np.linspace(0.004, 0.02, 20), (), "test")


def _closeup_q(ctx: StageContext, tgt: np.ndarray) -> np.ndarray:
    """The close-up's clear view of ``tgt`` (its eyes, region and torch mask: closeup.py)."""
    d = tgt - ctx.chain().T_odom_arm[:3, 3]
    d[2] = 0.0
    d /= float(np.linalg.norm(d))
    h = ctx.m.closeup_height_m
    eyes = [
        tgt - b * d + np.array([0.0, 0.0, z])
        for z in (h, h - 0.08, h + 0.08)
        for b in (0.2, 0.3, 0.1)
    ]
    cam = ctx.robot.rgbd.intrinsics
    region = disk_points(tgt, 0.072, float(tgt[2]))
    q = clear_view(ctx, tgt, eyes, "T_ee_rgbd", cam, region, torch_mask(ctx, "T_ee_rgbd", cam))
    assert q is not None
    return np.asarray(q)


def _move_s(ctx: StageContext, q0: np.ndarray, roll: float, cu: SimpleNamespace) -> float | None:
    """Mission seconds from ``q0`` to the flaming pose at ``roll`` (None: not reachable)."""
    aim_xy, fh = nozzle_target(ctx, _flame(), cu.weed, cu.ground_z)
    _, hz = nozzle_reach(ctx, cu.ground_z, fh)
    T = np.eye(4)
    T[:3, :3] = vertical(roll)
    T[:3, 3] = [aim_xy[0], aim_xy[1], cu.ground_z + hz]
    sol = ctx.arm_model().solve(T, q0)
    if sol is None:
        return None
    ctx.move_q(q0)
    t0 = ctx.robot.clock.now()
    ctx.move_q(sol[0])
    return float(ctx.robot.clock.now() - t0)


def test_the_aim_tries_first_the_roll_nearest_the_closeup(tmp_path: Path) -> None:
    with sim_stage_context(tmp_path, seed=3) as ctx:
        reach, _ = nozzle_reach(ctx, 0.0, None)
        T_oa = ctx.chain().T_odom_arm
        xy = T_oa[:2, 3] + T_oa[:2, :2] @ np.array([reach, 0.0])
        cu = SimpleNamespace(
            weed=SimpleNamespace(center_odom=np.array([xy[0], xy[1], 0.05]), radius_m=0.04),
            ground_z=0.0,
        )
        q_cu = _closeup_q(ctx, np.array([xy[0], xy[1], 0.0]))
        times = {r: _move_s(ctx, q_cu, r, cu) for r in (0.0, 180.0, 90.0, -90.0)}
        reachable = {r: t for r, t in times.items() if t is not None}
        assert len(reachable) >= 2
        # a parking burn at 90 deg left that roll first in the run's order
        ctx.cache.nozzle_rolls_deg[:] = [90.0, 180.0, -90.0, 0.0]
        before = next(r for r in ctx.cache.nozzle_rolls_deg if r in reachable)
        ctx.move_q(q_cu)
        got = prefer_nearest_roll(ctx, _flame(), cu)
        assert got == ctx.cache.nozzle_rolls_deg[0]
        assert got is not None and reachable[got] == min(reachable.values())
        assert reachable[got] < reachable[before] - 0.5, (reachable, before)
        assert sorted(ctx.cache.nozzle_rolls_deg) == [-90.0, 0.0, 90.0, 180.0]
