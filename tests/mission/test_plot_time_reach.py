"""A weed already in the arm's flaming workspace from the stop is reached by the arm, not walked to
(:func:`flamectl.mission.plot_reach.in_flaming_reach`, the approach's ``in_reach`` hook)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flamectl.config.loader import load_config
from flamectl.hardware.registry import open_robot
from flamectl.mission.context import RunCache, StageContext
from flamectl.mission.detect import make_detector
from flamectl.mission.plot_reach import in_flaming_reach
from flamectl.mission.runner import fit_params_for
from flamectl.mission.trialdir import TrialDir
from flamectl.safety import TorchController


def test_the_sweet_spot_ring_is_in_reach_and_far_or_under_the_body_is_not(tmp_path: Path) -> None:
    config = load_config(None)
    robot = open_robot(config, seed=0)
    try:
        robot.base.stand()
        td = TrialDir(tmp_path / "t", 1, now=robot.clock.now, meta={})
        with TorchController.from_config(robot, config, td.events) as torch:
            ctx = StageContext(
                robot,
                config,
                td,
                torch,
                make_detector(config.mission),
                fit_params_for(config),
                RunCache(),
            )
            arm_x = float(robot.extrinsics["T_body_arm"][0, 3])

            def reach(x: float, y: float) -> bool:
                return in_flaming_reach(ctx, np.array([x, y]), 0.0, 0.4)

            # the body stands at the origin facing +x: straight ahead at the sweet spot
            assert reach(arm_x + 0.55, 0.0)
            assert not reach(arm_x + 1.2, 0.0)  # too far
            assert not reach(arm_x + 0.1, 0.0)  # under the arm base
            assert not reach(3.0, 2.0)
    finally:
        robot.close()
