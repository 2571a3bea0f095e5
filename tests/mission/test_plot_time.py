"""run-plot's mission time: the survey of a plot of known length is bounded by walking it
(length / speed, plus a stop per view pose) — not stop-and-go with the arm stowed at every step."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flamectl.config.loader import load_config
from flamectl.config.schema import PlotConfig
from flamectl.hardware.registry import open_robot
from flamectl.mission.plot_log import PlotDir
from flamectl.mission.plot_run import PlotRun
from flamectl.mission.plot_survey import survey_map, survey_poses

ACCEL_MPS2 = 0.8  # the simulated body's (hardware/sim/base.py)
#: per survey stop: the views' arm move and frames (the Z1 at arm.max_joint_speed_rad_s)
STOP_VIEWS_S = 1.5


def test_survey_time_is_walking_the_plot_plus_a_short_stop_per_pose(tmp_path: Path) -> None:
    config = load_config(None)
    plot = PlotConfig.for_simulator(2, 3.0, 3)
    config = config.model_copy(update={"plot": plot})
    robot = open_robot(config, seed=5)
    try:
        pd = PlotDir.create(
            tmp_path / "plot", {"plot": plot.model_dump(mode="json")}, robot.clock.now
        )
        run = PlotRun(config, plot, robot, pd, [], None)
        robot.base.stand()
        poses = list(survey_poses(plot))
        start = robot.base.pose()
        t0 = robot.clock.now()
        pmap = survey_map(run)
        took = robot.clock.now() - t0
        pd.close()
    finally:
        robot.close()
    xy = np.array([[start.x, start.y]] + [[p.x, p.y] for p in poses])
    path_m = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
    v = config.base.max_speed_mps
    bound = path_m / v + len(poses) * (v / ACCEL_MPS2 + STOP_VIEWS_S) + 3.0  # + the final stow
    assert took <= bound, (took, bound, len(poses))
    assert len(pmap.weeds) >= 1 and pmap.crops  # and it still maps the plot
