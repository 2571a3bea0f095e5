"""A resumed plot walks on from where the robot stopped, not from the origin: the simulator's new
world puts its base at the last pose the plot's units logged (:func:`flamectl.mission.plot.
last_base_pose`, by wall clock; the mission clock starts again with every run)."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

from flamectl.config.loader import load_config
from flamectl.hardware.registry import open_robot
from flamectl.mission.plot import _resume_where_stopped, last_base_pose


def _write(path: Path, events: list[dict[str, object]], torn: str = "") -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(json.dumps(e) + "\n" for e in events) + torn)


def _plot(root: Path) -> None:
    _write(
        root / "stop-00" / "events.jsonl",
        [
            {"t": 40.0, "event": "base_arrived", "wall": 100.0, "pose": {"x": 1, "y": 0, "yaw": 0}},
            {"t": 45.0, "event": "base_pose", "wall": 105.0, "x": 1.2, "y": 0.1, "yaw": 0.0},
        ],
    )
    # the second run's clock started again at 0; the wall clock says this is the later pose
    _write(
        root / "weed-w03" / "events.jsonl",
        [
            {"t": 3.0, "event": "trial_start", "wall": 200.0},
            {
                "t": 5.0,
                "event": "base_arrived",
                "wall": 201.0,
                "pose": {"x": 2.5, "y": -0.2, "yaw": 1.0},
            },
        ],
        torn='{"t": 6.0, "event": "base_arr',
    )


def test_the_last_logged_pose_by_wall_clock(tmp_path: Path) -> None:
    assert last_base_pose(tmp_path) is None
    _plot(tmp_path)
    assert last_base_pose(tmp_path) == {"x": 2.5, "y": -0.2, "yaw": 1.0}


def test_the_simulator_resumes_where_the_log_says_it_stopped(tmp_path: Path) -> None:
    _plot(tmp_path)
    emitted: list[tuple[str, dict[str, object]]] = []
    robot = open_robot(load_config(None), seed=0)
    try:
        run = SimpleNamespace(
            robot=robot,
            pd=SimpleNamespace(
                root=tmp_path, events=SimpleNamespace(emit=lambda e, **k: emitted.append((e, k)))
            ),
        )
        _resume_where_stopped(run)  # type: ignore[arg-type]
        p = robot.base.pose()
    finally:
        robot.close()
    assert (round(p.x, 3), round(p.y, 3), round(p.yaw, 3)) == (2.5, -0.2, 1.0)
    assert emitted == [("resume_pose", {"x": 2.5, "y": -0.2, "yaw": 1.0})]
