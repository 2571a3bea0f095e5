"""The sighting burn's hot spot (issue 14: ``unsighted`` was the plot's biggest loss). Its 1 s
burn leaves about a third of a 3 s dwell's heat; measured against the verification's 15 K over the
image median, the heat it left on the weed (10–15 K, in view, clear of the torch) counted as none,
and the weed failed ``unsighted`` (seed 0 w12, seed 1 w03, seed 2 w14 of the default plot, light
wind). The recorded post-sighting thermal images are the stage inputs here: at the sighting's own
threshold (:func:`~flamectl.mission.plot_weed.sighting_delta_K`) their hot spot is found, and a
view the sighting's flame missed (seed 0 strong w00: no flamed surface in view) still has none."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from flamectl.config.loader import load_config
from flamectl.config.schema import PlotConfig
from flamectl.io.thermal import read_thermal_png
from flamectl.mission.plot_weed import sighting_delta_K
from flamectl.mission.verify import hotspot_mask

DATA = Path(__file__).parent / "data" / "sighting"
SIGHTED = ["seed0_light_w12", "seed1_light_w03", "seed2_light_w14"]


def _plot(**kw: object) -> PlotConfig:
    return PlotConfig.for_simulator(2, 6.0, 15).model_copy(update=kw)


def _measure(name: str, delta_K: float) -> np.ndarray:
    temp = np.asarray(read_thermal_png(DATA / f"{name}.png"), dtype=np.float64)
    # the burner head (hot metal, 60 K and more over the soil) as the measurement leaves it out
    # (there its mask is rendered from the torch's pose; here the hot metal itself, dilated)
    head = (temp > np.median(temp) + 40.0).astype(np.uint8)
    head = cv2.dilate(head, np.ones((15, 15), np.uint8)).astype(bool)
    assert head.any()
    mask, _ = hotspot_mask(temp, delta_K, exclude=head, keep="all", min_area_px=3)
    return mask


def test_the_sighting_threshold_scales_with_its_burn() -> None:
    m = load_config(None).mission
    got = sighting_delta_K(m, _plot())
    assert got is not None
    assert got < m.hotspot_delta_K
    assert got == pytest.approx(max(m.hotspot_delta_K * m.sighting_s / m.dwell_s, 6.0))
    # the trial's threshold where the plot asks for it, or there is no sighting
    assert sighting_delta_K(m, _plot(sighting_hotspot_scaled=False)) is None
    assert sighting_delta_K(m.model_copy(update={"sighting_s": 0.0}), _plot()) is None


@pytest.mark.parametrize("name", SIGHTED)
def test_the_heat_a_sighting_left_on_the_weed_is_found(name: str) -> None:
    m = load_config(None).mission
    delta = sighting_delta_K(m, _plot())
    assert delta is not None
    assert not _measure(name, m.hotspot_delta_K).any()  # (what the plot measured: unsighted)
    assert int(_measure(name, delta).sum()) >= 10


def test_a_view_without_flamed_surface_still_has_no_hot_spot() -> None:
    m = load_config(None).mission
    delta = sighting_delta_K(m, _plot())
    assert delta is not None
    assert not _measure("seed0_strong_w00_missed", delta).any()


def test_heat_far_from_the_aim_is_another_burns() -> None:
    """Seed 2 w14 (the run after the threshold fix): an earlier burn's heat at the close-up's
    edge, 14 cm from the sighting's, pulled the measured hot spot off — a 13.6 cm "miss", not
    trusted, and the weed dwelled uncorrected (lethal 0.52). Only the heat that comes within a
    trusted miss of the planned footprint counts now."""
    from flamectl.geometry.camera import PinholeCamera
    from flamectl.mission.verification import near_regions

    # a close-up camera 0.4 m above flat soil, looking straight down
    cam = PinholeCamera(
        np.array([[400.0, 0, 160], [0, 400.0, 120], [0, 0, 1]]), np.zeros(5), 320, 240
    )
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = 0.4
    depth = np.full((240, 320), 0.4)
    v, u = np.mgrid[0:240, 0:320]
    x, y = (u - 160) / 400.0 * 0.4, -(v - 120) / 400.0 * 0.4
    sighting = np.hypot(x - 0.01, y) < 0.025  # the sighting's heat, 1 cm off the aim
    earlier = np.hypot(x + 0.12, y + 0.08) < 0.02  # an earlier burn's, 14 cm off
    hot = sighting | earlier
    got = near_regions(hot, depth, cam, T, np.array([0.0, 0.0]), 0.08)
    assert np.array_equal(got, sighting)
    # a miss up to the trusted shift still counts (its nearest heat within reach)
    far = np.hypot(x - 0.09, y) < 0.025
    assert near_regions(far, depth, cam, T, np.array([0.0, 0.0]), 0.08).sum() == far.sum()
