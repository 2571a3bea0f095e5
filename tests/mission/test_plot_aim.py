"""The flame predicted for a tilted torch (:func:`flamectl.mission.plot_aim.tilted_flame`): the jet
along the nozzle's axis, the wind's displacement of the estimated flame kept in the world."""

from __future__ import annotations

import numpy as np

from flamectl.mission.aim import nozzle_rotation
from flamectl.mission.context import vertical
from flamectl.mission.flame_estimate import FlameEstimate
from flamectl.mission.plot_aim import tilted_flame


def _flame(bend_xy: tuple[float, float], n: int = 30, length_m: float = 0.3) -> FlameEstimate:
    """A flame from a nozzle pointing down (odom axes): straight down, then carried ``bend_xy``
    off at the tip (the offset growing with the square of the path)."""
    s = np.linspace(0.0, length_m, n)
    u = s / length_m
    C = np.zeros((n, 3))
    C[:, :2] = np.outer(u**2, bend_xy)
    # keep the path length s: the horizontal offset comes out of the vertical drop
    ds = np.diff(C[:, :2], axis=0)
    step = np.diff(s)
    dz = np.sqrt(np.maximum(step**2 - (ds**2).sum(axis=1), 0.0))
    C[1:, 2] = -np.cumsum(dz)
    return FlameEstimate(C, np.full(n, 0.01), (), "test")


def test_pointing_down_it_is_the_estimate() -> None:
    fl = _flame((0.05, -0.02))
    for roll in (0.0, 90.0, 180.0):
        R = vertical(roll)
        np.testing.assert_allclose(tilted_flame(fl, R).center, fl.in_nozzle(R).center, atol=1e-12)


def test_still_air_flame_follows_the_tilted_nozzle() -> None:
    fl = _flame((0.0, 0.0))
    R = nozzle_rotation(np.radians(30.0), np.radians(20.0), np.radians(90.0))
    C = tilted_flame(fl, R).center
    # in the nozzle's own frame a straight jet runs along +Z_H
    np.testing.assert_allclose(C[:, :2], 0.0, atol=1e-12)
    np.testing.assert_allclose(C[:, 2], -fl.center_rel[:, 2], atol=1e-12)
    # and in the world it leaves 20° off the vertical toward azimuth 30°
    tip = R @ C[-1]
    assert np.isclose(np.degrees(np.arccos(-tip[2] / np.linalg.norm(tip))), 20.0)
    assert np.isclose(np.degrees(np.arctan2(tip[1], tip[0])), 30.0)


def test_the_wind_displacement_is_kept_in_the_world() -> None:
    wind = _flame((0.06, 0.0))
    still = _flame((0.0, 0.0))
    R = nozzle_rotation(np.radians(90.0), np.radians(15.0))
    blown = tilted_flame(wind, R).center @ R.T  # odom axes
    straight = tilted_flame(still, R).center @ R.T
    # what the wind did to the flame pointing down, it does to the tilted one (odom x)
    np.testing.assert_allclose(blown - straight, wind.center_rel - still.center_rel, atol=1e-12)
    # the tilt carries the tip toward +y, the wind toward +x
    assert blown[-1, 0] > 0.05 and blown[-1, 1] > 0.05
