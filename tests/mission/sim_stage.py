"""A stage context on the simulated robot (default config), for tests that call a stage's
planner with the real arm model and controller but run no mission."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from flamectl.config.loader import load_config
from flamectl.hardware.registry import open_robot
from flamectl.mission.context import RunCache, StageContext
from flamectl.mission.detect import make_detector
from flamectl.mission.runner import fit_params_for
from flamectl.mission.trialdir import TrialDir
from flamectl.safety import TorchController


@contextmanager
def sim_stage_context(tmp_path: Path, seed: int = 0) -> Iterator[StageContext]:
    """The standing simulated robot's :class:`StageContext`, closed on exit."""
    config = load_config(None)
    robot = open_robot(config, seed=seed)
    try:
        robot.base.stand()
        td = TrialDir(tmp_path / "t", 1, now=robot.clock.now, meta={})
        with TorchController.from_config(robot, config, td.events) as torch:
            yield StageContext(
                robot,
                config,
                td,
                torch,
                make_detector(config.mission),
                fit_params_for(config),
                RunCache(),
            )
    finally:
        robot.close()
