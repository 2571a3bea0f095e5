"""Mission time per weed of the plot (issue 14), from the plot's event logs (mission clock, never
wall clock): the arm's moves a weed spends its time on.

- The sighting's and the verification's thermal views are the passing views nearest the arm's
  pose (:func:`flamectl.mission.verification.near_view_q`): after the dwell the post-flame image
  comes within 1.5 s of the gas closing, and after the sighting the arm is back at the flaming
  pose within 1.5 s (before: a move to the close-up's line of sight and back, 2.5 s and 2.1-2.6 s).
- A short repositioning step clear of the plants keeps the arm out (no stow and unstow:
  :func:`flamectl.mission.approach.arm_may_stay_out`).
- The first stop, next to where the survey ended and the first estimate was taken, takes no second
  parking burn (:data:`flamectl.mission.plot_stop.REUSE_ESTIMATE_M`).
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from flamectl.config.loader import load_config
from flamectl.config.schema import PlotConfig
from flamectl.hardware.registry import open_robot
from flamectl.mission.approach import UNSTOWED_CLEAR_M, arm_may_stay_out, plan_and_walk
from flamectl.mission.context import RunCache, StageContext, vertical
from flamectl.mission.detect import make_detector
from flamectl.mission.plot import run_plot
from flamectl.mission.runner import fit_params_for
from flamectl.mission.trialdir import TrialDir
from flamectl.safety import TorchController

SEED = 5


def _events(path: Path) -> list[dict[str, Any]]:
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()]


@pytest.fixture(scope="module")
def plot2(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # two weeds in the corridor of a 1.6 m, 2-row plot, well clear of the crops (rows at y ±0.75)
    pc = PlotConfig.for_simulator(2, 1.6, 0).model_copy(
        update={"sim_weed_xyr": ((1.0, -0.35, 0.045), (1.8, 0.3, 0.04))}
    )
    config = load_config(None)
    # the person check off (acknowledged): this test is about arm moves, and the interlock's
    # false stops on self-heated ground at the image border are left open (issue 14)
    safety = config.safety.model_copy(
        update={"person_check": False, "unsafe_ok": ("person_check",)}
    )
    config = config.model_copy(
        update={"sim": config.sim.model_copy(update={"seed": SEED}), "plot": pc, "safety": safety}
    )
    return Path(run_plot(config, plot=pc, out=tmp_path_factory.mktemp("plot2")).root)


@pytest.mark.slow
def test_the_thermal_views_are_taken_near_the_burn_pose(plot2: Path) -> None:
    weeds = sorted(plot2.glob("weed-*/events.jsonl"))
    assert len(weeds) == 2
    dwelt = 0
    for f in weeds:
        ev = _events(f)
        t = {e["event"]: e["t"] for e in ev}  # (the last of each)
        if "burn_end" not in t:
            continue
        dwelt += 1
        assert all(e.get("near") for e in ev if e["event"] == "verify_pose"), f
        # the post-flame image within 1.5 s of the dwell's end, the retreat included (the
        # close-up's line of sight: 2.4-2.7 s)
        assert t["verified"] - t["burn_end"] <= 1.5, (f, t["verified"] - t["burn_end"])
        stages = [e for e in ev if e["event"] == "stage"]
        move = [
            b["t"] - a["t"]
            for a, b in itertools.pairwise(stages)
            if a["detail"] == "moving to the flaming pose"
        ]
        assert move and max(move) <= 1.5, (f, move)
        # both together: 2.5-9.1 s per weed on main (6828788, the default plot, seeds 0-2)
        assert t["verified"] - t["burn_end"] + move[-1] <= 2.4, (f, t, move)
    assert dwelt == 2


@pytest.mark.slow
def test_short_clear_steps_keep_the_arm_out_and_the_first_stop_reuses_the_estimate(
    plot2: Path,
) -> None:
    steps = []
    for f in sorted(plot2.glob("weed-*/events.jsonl")):
        ev = _events(f)
        steps += [
            (str(e["detail"]), f.parent.name)
            for e in ev
            if e["event"] == "stage" and str(e.get("detail", "")).startswith("walking ")
        ]
    short = [s for s in steps if float(s[0].split()[1]) <= 0.3]
    assert short, steps
    assert all(s[0].endswith("(arm out)") for s in short), steps
    plot_ev = _events(plot2 / "events.jsonl")
    stops = [e for e in plot_ev if e["event"] == "stop"]
    burns = [
        f.parent.name
        for f in sorted(plot2.glob("stop-*/events.jsonl"))
        if any(e.get("name") == "flame_fit" and e.get("detail") == "burning" for e in _events(f))
    ]
    assert any(e["event"] == "flame_reused" for e in plot_ev)
    # one parking burn per stop at most, the first estimate's included
    assert len(burns) <= len(stops), (burns, stops)


def _ctx(tmp_path: Path) -> tuple[Any, StageContext, Any]:
    config = load_config(None)
    robot = open_robot(config, seed=0)
    robot.base.stand()
    td = TrialDir(tmp_path / "t", 1, now=robot.clock.now, meta={})
    torch = TorchController.from_config(robot, config, td.events)
    ctx = StageContext(
        robot,
        config,
        td,
        torch,
        make_detector(config.mission),
        fit_params_for(config),
        RunCache(),
    )
    return robot, ctx, torch


def _hold_out(ctx: StageContext, height_m: float) -> np.ndarray:
    """The arm held out with the nozzle down ``height_m`` above the ground, 0.55 m ahead."""
    arm = ctx.arm_model()
    T = np.eye(4)
    T[:3, :3] = vertical(0.0)
    T[:3, 3] = arm.T_odom_arm[:3, 3] + np.array([0.55, 0.0, 0.0])
    T[2, 3] = height_m
    sol = arm.solve(T, None)
    assert sol is not None
    ctx.move_q(sol[0])
    return np.asarray(ctx.robot.arm.joint_positions())


def test_a_short_clear_step_is_walked_with_the_arm_out(tmp_path: Path) -> None:
    robot, ctx, torch = _ctx(tmp_path)
    with torch:
        q0 = _hold_out(ctx, 0.45)
        t0 = robot.clock.now()
        aim = ctx.chain().T_odom_nozzle[:2, 3] + np.array([0.2, 0.0])
        plan_and_walk(ctx, aim, [], 0.0, None, unstowed_ok=True)
        out_s = robot.clock.now() - t0
        assert np.allclose(robot.arm.joint_positions(), q0, atol=1e-3)
        # the same step stowing first (the trial's way) costs the stow on top
        t0 = robot.clock.now()
        aim = ctx.chain().T_odom_nozzle[:2, 3] + np.array([0.2, 0.0])
        plan_and_walk(ctx, aim, [], 0.0, None)
        stowed_s = robot.clock.now() - t0
    robot.close()
    assert out_s <= 2.0, out_s
    assert stowed_s >= out_s + 1.0, (out_s, stowed_s)


def test_the_arm_is_stowed_over_a_plant_it_could_brush_or_for_a_long_step(tmp_path: Path) -> None:
    robot, ctx, torch = _ctx(tmp_path)
    with torch:
        _hold_out(ctx, 0.45)
        nz = ctx.chain().T_odom_nozzle[:3, 3]
        low = SimpleNamespace(center_odom=np.array([nz[0], nz[1], 0.1]), radius_m=0.05)
        tall = SimpleNamespace(
            center_odom=np.array([nz[0] + 0.1, nz[1], nz[2] - UNSTOWED_CLEAR_M / 2]), radius_m=0.1
        )
        far_tall = SimpleNamespace(center_odom=np.array([nz[0] + 2.0, nz[1], 1.0]), radius_m=0.1)
        assert arm_may_stay_out(ctx, [low, far_tall], 0.3, 0.2)
        assert not arm_may_stay_out(ctx, [low, tall], 0.3, 0.2)
        assert not arm_may_stay_out(ctx, [low], 1.0, 0.0)  # too long a step
        assert not arm_may_stay_out(ctx, [low], 0.1, 1.2)  # too large a turn
    robot.close()
