"""A weed already in the arm's flaming workspace from the stop is reached by the arm, not walked to
(:func:`flamectl.mission.plot_reach.in_flaming_reach`, the approach's ``in_reach`` hook)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
from sim_stage import sim_stage_context

from flamectl.config.loader import load_config
from flamectl.hardware.interfaces import Pose2D
from flamectl.mission.plot_reach import in_flaming_reach


def test_the_sweet_spot_ring_is_in_reach_and_far_or_under_the_body_is_not(tmp_path: Path) -> None:
    with sim_stage_context(tmp_path) as ctx:
        robot = ctx.robot
        arm_x = float(robot.extrinsics["T_body_arm"][0, 3])

        def reach(x: float, y: float) -> bool:
            return in_flaming_reach(ctx, np.array([x, y]), 0.0, 0.4)

        # the body stands at the origin facing +x: straight ahead at the sweet spot
        assert reach(arm_x + 0.55, 0.0)
        assert not reach(arm_x + 1.2, 0.0)  # too far
        assert not reach(arm_x + 0.1, 0.0)  # under the arm base
        assert not reach(3.0, 2.0)
        # reachable beside the body, but the nozzle would point unlike the approach's pose
        assert not reach(arm_x, 0.5)


def test_the_approach_does_not_walk_while_the_weed_is_in_reach(monkeypatch: Any) -> None:
    from flamectl.mission import approach as ap

    walks: list[Any] = []
    monkeypatch.setattr(ap, "plan_and_walk", lambda *a, **k: walks.append(a))
    monkeypatch.setattr(ap, "nozzle_target", lambda ctx, f, p, g: (p.center_odom[:2].copy(), None))
    monkeypatch.setattr(ap, "nozzle_reach", lambda ctx, g, h: (0.55, 0.4))
    weed = SimpleNamespace(center_odom=np.array([1.5, 0.3, 0.05]), radius_m=0.04, to_record=dict)
    cu = SimpleNamespace(weed=weed, ground_z=0.0, neighbours=())
    monkeypatch.setattr(ap, "take_closeup", lambda *a, **k: cu)
    config = load_config(None)
    ctx = SimpleNamespace(
        m=config.mission,
        robot=SimpleNamespace(
            extrinsics={"T_body_arm": np.eye(4)}, base=SimpleNamespace(pose=lambda: Pose2D(0, 0, 0))
        ),
        ev=SimpleNamespace(emit=lambda *a, **k: None),
    )
    target = SimpleNamespace(plant=weed, scene=SimpleNamespace(plants=[weed]), ground_z=0.0)
    target.rgbd_camera = None
    # the weed is 1.5 m off the sweet spot: without the hook the approach walks (and corrects)
    ap.approach(ctx, target, None)  # type: ignore[arg-type]
    assert len(walks) == 1 + config.mission.max_base_corrections
    walks.clear()
    ap.approach(ctx, target, None, in_reach=lambda *a: True)  # type: ignore[arg-type]
    assert walks == []
