"""The crop keep-out predicted before the walk to a stop (:mod:`flamectl.mission.plot_keepout_plan`):
from the survey map and the flame estimate in hand, the weed's own check (default aim, then turned
away) on the weed seen from straight above, the arm where the approach would put the base. A weed
whose canopy touches a crop's is skipped before the walk; the 5 cm weed of the acceptance test
(flamed with the flame turned away at its close-up: ``test_plot_keepout.py``) and a weed in the
corridor are not. (On main a weed alone at its stop cost seed 0 light 17.4 s of walking and a
close-up only to be skipped ``too close to crop``.)"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from flamectl.config.loader import load_config
from flamectl.config.schema import PlotConfig
from flamectl.hardware.interfaces import Pose2D
from flamectl.hardware.registry import open_robot
from flamectl.mission.context import RunCache, StageContext
from flamectl.mission.detect import make_detector
from flamectl.mission.flame_estimate import FlameEstimate
from flamectl.mission.flaming_plan import aim_target
from flamectl.mission.plot_keepout_plan import PlannedRobot, map_closeup, predict_keepout
from flamectl.mission.plot_map import MapPlant, PlotMap
from flamectl.mission.runner import fit_params_for
from flamectl.mission.trialdir import TrialDir
from flamectl.safety import TorchController

PLOT = PlotConfig.for_simulator(2, 2.0, 0)
CROP = MapPlant("c0", "crop", (1.0, -0.75), 0.25, 0.08, 3)
R_W = 0.045


def _weed(wid: str, edge_gap_m: float) -> MapPlant:
    # into the corridor (+y) from the crop, ``edge_gap_m`` of soil between the canopies
    return MapPlant(wid, "weed", (1.0, -0.75 + CROP.radius_m + edge_gap_m + R_W), 0.06, R_W, 2)


def _flame() -> FlameEstimate:
    # the default plot's parking-burn flame: about 0.30 m straight down, 0.8-3 cm radius
    n = 16
    C = np.zeros((n, 3))
    C[:, 2] = -np.linspace(0.0, 0.30, n)
    return FlameEstimate(C, np.linspace(0.008, 0.03, n), (), "test", np.full(3, 0.008), 16)


@pytest.fixture(scope="module")
def ctx(tmp_path_factory: pytest.TempPathFactory) -> Any:
    config = load_config(None)
    robot = open_robot(config, seed=0)
    robot.base.stand()
    td = TrialDir(tmp_path_factory.mktemp("kp") / "t", 1, now=robot.clock.now, meta={})
    torch = TorchController.from_config(robot, config, td.events)
    c = StageContext(
        robot, config, td, torch, make_detector(config.mission), fit_params_for(config), RunCache()
    )
    yield c
    robot.close()


def _predict(ctx: Any, w: MapPlant) -> Any:
    pmap = PlotMap((CROP, w), 0.0)
    stop = Pose2D(0.45, 0.0, 0.0, "odom")
    return predict_keepout(ctx, PLOT, pmap, w, _flame(), stop)


def test_a_weed_touching_a_crop_is_skipped_before_the_walk(ctx: Any) -> None:
    t0 = ctx.robot.clock.now()
    got = _predict(ctx, _weed("w0", 0.0))
    assert got is not None and got.skip, got
    assert got.best.gap.gap_m < got.best.required_m - PLOT.keepout_plan_slack_m
    # the weed's own check was run: the default aim, then turned-away candidates
    kinds = [e for e in ctx.ev.of("keepout") if e.get("burn") == "predicted"]
    assert len(kinds) > 1 and kinds[0]["tilt_deg"] == 0.0
    # nothing moved, no mission time spent
    assert ctx.robot.clock.now() == t0


def test_the_5cm_weed_and_a_corridor_weed_are_left_to_their_close_up(ctx: Any) -> None:
    five = _predict(ctx, _weed("w1", 0.05))
    assert five is not None and not five.skip, five
    far = _predict(ctx, MapPlant("w2", "weed", (1.0, 0.0), 0.06, R_W, 2))
    assert far is not None and far.best.ok and not far.skip, far


def test_the_map_view_puts_the_weeds_box_around_its_disk(ctx: Any) -> None:
    w = _weed("w3", 0.1)
    cu = map_closeup(ctx, w, (), 0.0)
    region = np.asarray(aim_target(ctx, cu).region)
    assert np.allclose(np.abs(region - w.xy), R_W, atol=1e-6), region


def test_the_planning_view_cannot_move_the_robot(ctx: Any) -> None:
    p = PlannedRobot(ctx.robot, Pose2D(3.0, 1.0, 0.5, "odom"))
    assert not hasattr(p.base, "walk_to") and not hasattr(p.arm, "move_joints")
    assert not hasattr(p.arm, "move_pose") and not hasattr(p, "torch")
    T = p.base.T_odom_body()
    assert np.allclose(T[:2, 3], (3.0, 1.0)) and np.isclose(np.arctan2(T[1, 0], T[0, 0]), 0.5)
    assert np.isclose(T[2, 3], np.asarray(ctx.robot.base.T_odom_body())[2, 3])
