"""Flame supervision over ground the torch heated (flamectl/safety/supervision.py).

The torch points down at a weed; after seconds of flame the weed and the soil under it read ~380 K
(the simulator caps flamed surfaces ~95 K above the soil), above ``flame_threshold_K`` (373 K),
and the end-effector camera sees the flame root in front of exactly that ground. Before the fix:

- a dwell whose flame was blown out kept its gas open to the end of the dwell (2.4 s of unlit
  propane in an 8 s dwell of ``run-trial``: ``flame_lost`` never tripped);
- an ignition next to just-flamed ground "confirmed" on the ground's pixels, switched the igniter
  off and let unlit gas flow.

The scenes here are the simulator's, with the arm at a dwell pose of the default trial (nozzle
0.37 m above the ground, pointing straight down) and the ground under it heated as a long dwell
leaves it. Each test first checks its own premise: the old rule (any probe pixel above
``flame_threshold_K``) would call the hot ground a flame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from safety_fakes import sim_config_file

from flamectl.config import load_config
from flamectl.config.schema import SafetyConfig
from flamectl.errors import SafetyError
from flamectl.geometry.camera import camera_from_hfov
from flamectl.hardware.registry import open_robot
from flamectl.io.events import EventLog
from flamectl.safety import TorchController
from flamectl.safety.interlocks import burnt_ground_of
from flamectl.safety.supervision import backed_mask, gain_warnings, hot_pixels

SEED = 2  # the simulator's igniter lights at the first attempt with this seed
LIMIT_S = 0.5  # loss of flame → gas closed
# the dwell pose of `run-trial --seed 0` (its `aim` event): nozzle 0.37 m up, pointing down
DWELL_Q = np.array([0.04112, 2.5266, -1.205, -0.18197, -0.06919, 0.14916])
HOT_GROUND_K = 90.0  # what a long dwell leaves (the simulator's cap is 95 K over the soil)


@pytest.fixture(scope="module")
def cfg_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return sim_config_file(tmp_path_factory.mktemp("hotground"))


def _robot(cfg_path: Path):
    cfg = load_config(cfg_path)
    robot = open_robot(cfg, seed=SEED)
    robot.arm.move_joints(DWELL_Q)
    return cfg, robot


def _axis_ground_xy(c: TorchController) -> np.ndarray:
    T = c._person.nozzle_ground_point(c.robot.base.T_odom_body(), c.robot.arm.forward_kinematics())
    assert T is not None
    return T


def _heat_ground(robot, xy: np.ndarray, radius_m: float = 0.12) -> None:
    """Heat the simulated ground (odom = the world frame here) around ``xy`` as a dwell does."""
    f = robot.sim.field
    H, W = f.shape
    cols = f.origin[0] + f.res_m * np.arange(W)
    rows = f.origin[1] + f.res_m * np.arange(H)
    X, Y = np.meshgrid(cols, rows)
    disc = np.hypot(X - xy[0], Y - xy[1]) <= radius_m
    f.heat_K[disc] = np.maximum(f.heat_K[disc], HOT_GROUND_K)


def _old_rule_sees_flame(c: TorchController, frames) -> bool:
    """The rule before the fix: any view with flame_min_hot_px probe pixels above threshold."""
    return any(
        hot_pixels(f.temp_K, c._masks[n], c.safety) >= c.safety.flame_min_hot_px
        for n, f in frames.items()
        if c._masks.get(n) is not None
    )


def _tick(c: TorchController, n: int, seen_old: list[bool]) -> None:
    """Up to ``n`` supervised ticks, noting for each whether the old rule would see a flame."""
    for _ in range(n):
        frames = c.tick()
        seen_old.append(_old_rule_sees_flame(c, frames))


def test_blown_out_dwell_over_hot_ground_closes_the_gas(cfg_path: Path) -> None:
    cfg, robot = _robot(cfg_path)
    events = EventLog(None, robot.clock.now)
    with TorchController.from_config(robot, cfg, events) as c:
        c.arm(robot.arm.forward_kinematics())
        c.ignite()
        for _ in range(5):
            c.tick()
        _heat_ground(robot, _axis_ground_xy(c))  # seconds of dwell on the weed
        robot.sim.inject("flame-out")
        t_out = robot.clock.now()
        events.emit("fault_injected", fault="flame-out")
        seen_old: list[bool] = []
        with pytest.raises(SafetyError, match="flame_lost"):
            _tick(c, 30, seen_old)
        assert seen_old and all(seen_old), "premise: the hot ground reads as flame (old rule)"
    closed = [r for r in events.of("gas_closed") if r["t"] >= t_out]
    assert closed and closed[0]["t"] - t_out <= LIMIT_S


def test_failed_ignition_next_to_flamed_ground_is_not_confirmed(cfg_path: Path) -> None:
    cfg, robot = _robot(cfg_path)
    events = EventLog(None, robot.clock.now)
    with TorchController.from_config(robot, cfg, events) as c:
        xy = c._person.nozzle_ground_point(robot.base.T_odom_body(), robot.arm.forward_kinematics())
        assert xy is not None
        _heat_ground(robot, xy)  # the sighting burn a moment ago
        robot.sim.inject("flame-out")  # this time the gas does not light
        c.arm(robot.arm.forward_kinematics())
        c.start_ignition()
        seen_old: list[bool] = []
        with pytest.raises(SafetyError, match="ignition failed"):
            _tick(c, 60, seen_old)
        assert any(seen_old), "premise: the hot ground reads as flame under the old rule"
    assert not events.of("flame_confirmed")
    closed = events.of("gas_closed")
    assert closed and closed[-1]["trip"] == "ignition_failed"


def test_true_ignition_over_hot_ground_is_confirmed(cfg_path: Path) -> None:
    cfg, robot = _robot(cfg_path)
    events = EventLog(None, robot.clock.now)
    with TorchController.from_config(robot, cfg, events) as c:
        xy = c._person.nozzle_ground_point(robot.base.T_odom_body(), robot.arm.forward_kinematics())
        assert xy is not None
        _heat_ground(robot, xy)
        burnt_ground_of(robot).note(robot.clock.now(), xy)  # and the robot remembers burning it
        c.arm(robot.arm.forward_kinematics())
        c.ignite()
        ok = [c.tick() for _ in range(20)]  # burning, never flame_lost
        c.shutdown("done")
    assert len(ok) == 20
    conf = events.of("flame_confirmed")
    assert conf and conf[0]["after_s"] <= 1.0


def test_unremembered_hot_ground_does_not_confirm_an_ignition(cfg_path: Path) -> None:
    """Heat the robot does not remember (no burn memory, far from the nozzle axis: an earlier
    session's burn) is refused by the rise over the last frame with the gas closed."""
    cfg, robot = _robot(cfg_path)
    safety = cfg.safety.model_copy(update={"flame_heat_radius_m": 0.0})  # no geometric backing
    events = EventLog(None, robot.clock.now)
    with TorchController(robot, safety, events) as c:
        _heat_ground(robot, _axis_ground_xy(c))
        robot.sim.inject("flame-out")
        c.arm(robot.arm.forward_kinematics())
        c.start_ignition()
        with pytest.raises(SafetyError, match="ignition failed"):
            _tick(c, 60, [])
    assert not events.of("flame_confirmed")


# -- backed_mask geometry against a hand-built scene ------------------------------------------


def _scene(cam_height_m: float = 0.6) -> tuple:
    """A camera ``cam_height_m`` up, 0.6 m from a nozzle 0.35 m up pointing straight down at
    (0, 0), looking at the probe (0.25 m up on the axis)."""
    cam = camera_from_hfov(57.0, 160, 120)
    c = np.array([-0.6, 0.0, cam_height_m])
    z = np.array([0.0, 0.0, 0.25]) - c
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T_ground_cam = np.eye(4)
    T_ground_cam[:3, :3] = np.column_stack([x, y, z])
    T_ground_cam[:3, 3] = c
    return cam, T_ground_cam


def _pixel_of(cam, T_ground_cam, p) -> tuple[int, int]:
    uv = cam.project_from(np.linalg.inv(T_ground_cam), np.array([p]))[0]
    return round(uv[1]), round(uv[0])


def test_backed_mask_marks_lines_of_sight_through_heated_canopy() -> None:
    cam, T_gc = _scene()
    s = SafetyConfig(flame_heat_radius_m=0.15, flame_heat_height_m=0.15)
    full = np.ones(cam.shape, dtype=bool)
    probe_px = _pixel_of(cam, T_gc, [0.0, 0.0, 0.25])
    # heat at the impact point: the line of sight through the probe passes over the canopy
    # (0.15 m high within 0.15 m of the axis) and meets the ground 0.3+ m behind the axis
    at_axis = backed_mask(cam, T_gc, full, np.array([[0.0, 0.0]]), s)
    # heat 0.45 m behind the axis, where that line of sight meets the ground
    behind = backed_mask(cam, T_gc, full, np.array([[0.45, 0.0]]), s)
    # heat between the camera and the nozzle, far below this camera's line of sight
    front = backed_mask(cam, T_gc, full, np.array([[-0.3, 0.0]]), s)
    assert behind[probe_px], "the probe's background is the heated ground"
    assert not at_axis[probe_px], "the line of sight passes over the heated canopy"
    assert at_axis[_pixel_of(cam, T_gc, [0.0, 0.0, 0.05])], "but sees the canopy below it"
    assert not front[probe_px]
    assert not behind[0, :].any(), "the top rows look far beyond the heat"
    # a camera low enough to look at the probe through the heated canopy in front of it
    cam_lo, T_lo = _scene(cam_height_m=0.1)
    through = backed_mask(cam_lo, T_lo, full, np.array([[-0.45, 0.0]]), s)
    assert through[_pixel_of(cam_lo, T_lo, [0.0, 0.0, 0.25])]
    # a lower canopy limit never backs more pixels, a larger radius never fewer
    heat = np.array([[0.45, 0.0]])
    low = backed_mask(cam, T_gc, full, heat, s.model_copy(update={"flame_heat_height_m": 0.0}))
    wide = backed_mask(cam, T_gc, full, heat, s.model_copy(update={"flame_heat_radius_m": 0.3}))
    assert not (low & ~behind).any()
    assert not (behind & ~wide).any()
    assert not backed_mask(cam, T_gc, full, np.zeros((0, 2)), s).any()


def test_hot_pixels_backed_threshold_and_rise() -> None:
    s = SafetyConfig()
    img = np.full((4, 4), 300.0)
    img[0, :] = 390.0  # flamed ground
    img[1, :] = 600.0  # flame gas
    mask = np.ones((4, 4), dtype=bool)
    backed = np.zeros((4, 4), dtype=bool)
    backed[:2, :] = True
    assert hot_pixels(img, mask, s) == 8  # the old rule: the ground counts
    assert hot_pixels(img, mask, s, backed) == 4  # backed: only the flame
    before = np.full((4, 4), 300.0)
    before[1, :2] = 580.0  # already that hot with the gas closed
    assert hot_pixels(img, mask, s, backed, before) == 2
    assert hot_pixels(img, mask, s, None, before) == 6


def test_a_confirmed_flame_is_remembered_with_the_person_check_off(cfg_path: Path) -> None:
    """The backed masks read the robot's burn memory; it must fill whatever the person check."""
    cfg, robot = _robot(cfg_path)
    safety = cfg.safety.model_copy(update={"person_check": False, "unsafe_ok": ("person_check",)})
    with TorchController(robot, safety, EventLog(None, robot.clock.now)) as c:
        c.arm(robot.arm.forward_kinematics())
        c.ignite()
        c.shutdown("done")
        xy = _axis_ground_xy(c)
    pts = burnt_ground_of(robot).points(robot.clock.now())
    assert len(pts) and np.min(np.hypot(*(pts - xy).T)) < 0.01


def test_a_backing_of_another_shape_counts_as_backed() -> None:
    s = SafetyConfig()
    img = np.full((4, 4), 450.0)
    mask = np.ones((4, 4), dtype=bool)
    assert hot_pixels(img, mask, s) == 16
    assert hot_pixels(img, mask, s, np.zeros((2, 2), dtype=bool)) == 0
    assert hot_pixels(img, mask, s, None, np.zeros((2, 2))) == 0  # no reference: no evidence


def test_high_gain_leptons_are_warned_about() -> None:
    real = load_config(Path(__file__).resolve().parents[2] / "configs" / "spot-z1.yaml")
    lines = gain_warnings(real)
    assert [ln.split()[0] for ln in lines] == ["cameras.cam0", "cameras.cam1"]
    assert all("low_gain: true" in ln for ln in lines)
    low = real.model_copy(
        update={
            "cameras": real.cameras.model_copy(
                update={
                    "cam0": real.cameras.cam0.model_copy(update={"low_gain": True}),
                    "cam1": real.cameras.cam1.model_copy(update={"low_gain": True}),
                }
            )
        }
    )
    assert gain_warnings(low) == []


def test_the_missions_flame_ground_point_is_heat_and_is_remembered(cfg_path: Path) -> None:
    """A wind-bent flame meets the ground off the nozzle axis: the mission's predicted point
    backs more probe pixels and joins the burn memory; a point far from the axis is ignored."""
    cfg, robot = _robot(cfg_path)
    safety = cfg.safety.model_copy(update={"flame_heat_radius_m": 0.15})  # cam0 clear at the axis
    with TorchController(robot, safety, EventLog(None, robot.clock.now)) as c:
        T = robot.arm.forward_kinematics()
        g = _axis_ground_xy(c)
        c.arm(T)
        plain = {n: m.sum() for n, m in c._backed.items()}
        c.disarm()
        cam0 = c._person.T_ground_cam("cam0", robot.base.T_odom_body(), T)[:2, 3]
        away = (g - cam0) / np.linalg.norm(g - cam0)
        bent = g + 0.2 * away  # bent away from cam0: behind the flame root in its view
        c.arm(T, flame_ground_xy=bent)
        with_point = {n: m.sum() for n, m in c._backed.items()}
        assert all(with_point[n] >= plain[n] for n in plain)
        assert any(with_point[n] > plain[n] for n in plain)
        c.ignite()
        c.shutdown("done")
        pts = burnt_ground_of(robot).points(robot.clock.now())
        assert np.min(np.hypot(*(pts - bent).T)) < 0.01
        c.arm(T, flame_ground_xy=g + np.array([1.0, 0.0]))  # not believed
        assert c._flame_ground is None
        c.disarm()
