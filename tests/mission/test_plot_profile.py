"""benchmarks/plot_profile.py: every second of the simulator's clock is charged to the plot's phase
then and to the device that waited (the breakdown ``benchmarks/plot.py --profile`` prints)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from flamectl.config.loader import load_config
from flamectl.hardware.interfaces import Pose2D
from flamectl.hardware.registry import open_robot

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from plot_profile import TimeProfile, phase_of, profile_lines


def test_phases_of_the_plots_stages() -> None:
    assert phase_of("base", "walking 0.42 m (arm out)") == "walking"
    assert phase_of("base", "walking to stop 3") == "walking"
    assert phase_of("flame_fit", "burning") == "parking burn"
    assert phase_of("aim", "sighting burn") == "sighting"
    assert phase_of("aim", "flaming 3.0 s") == "dwell"
    assert phase_of("verify", "post-flame images") == "verification"
    assert phase_of("locate", "close-up") == "close-up"


def test_each_simulated_second_is_charged_to_its_phase_and_device() -> None:
    robot = open_robot(load_config(None), seed=0)
    try:
        tp = TimeProfile()
        tp.attach(robot)
        t0 = robot.clock.now()
        tp.status({"stage": "base", "detail": "walking 1.00 m"})
        robot.base.walk_to(Pose2D(1.0, 0.0, 0.0, "odom"))
        t_walk = robot.clock.now() - t0
        tp.status({"stage": "locate", "detail": "close-up"})
        t1 = robot.clock.now()
        robot.arm.move_joints(np.array([0.3, 0.5, -0.5, 0.0, 0.0, 0.0]))
        t_arm = robot.clock.now() - t1
        robot.thermal["cam0"].read()
        robot.clock.sleep(0.25)  # a wait of no device (the controller's)
        total = robot.clock.now() - t0
    finally:
        robot.close()
    rec = tp.to_record()
    ph = rec["by_phase"]
    assert t_walk > 2.0 and t_arm == pytest.approx(0.5, abs=0.05)
    assert ph["walking"] == {"walk": pytest.approx(t_walk, abs=1e-6)}
    assert ph["close-up"]["arm"] == pytest.approx(t_arm, abs=1e-6)
    assert ph["close-up"]["other"] == pytest.approx(0.25, abs=1e-6)
    assert sum(sum(d.values()) for d in ph.values()) == pytest.approx(total, abs=1e-6)
    # the arm move: its phase, seconds and largest joint move (joint 1, 0.5 rad)
    assert rec["arm_moves"] == [["close-up", pytest.approx(t_arm, abs=1e-3), 1, 0.5]]
    lines = profile_lines(rec, 2)
    assert lines[-1].split()[0] == "all"
    assert float(lines[-1].split()[1]) == pytest.approx(total / 2, abs=0.01)
