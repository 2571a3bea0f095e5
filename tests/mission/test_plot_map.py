"""The plot's weed map (:mod:`flamectl.mission.plot_map`): the two causes of weeds lost between the
survey and the dwell that issue 14's measurements found.

- A thin grass weed (4.5 cm true radius) seen by two survey views, measured 2.0 cm from 1.4 m and
  3.0 cm from 1.1 m (seed 2's weed-6): the views' median fell under ``min_target_radius_m`` and
  the map called it ``other`` (never flamed, missed). Its size now comes from the nearest view.
- A crop inferred from the row's spacing (a gap the survey did not see) was placed on top of an
  in-row weed the survey did see (seed 0's w00): the weed was then skipped ``too close to crop``.
  An inferred crop is never placed where a plant was seen.
"""

from __future__ import annotations

import numpy as np

from flamectl.config.schema import MissionConfig, PlotConfig
from flamectl.mission.detect import Detection
from flamectl.mission.localize import PlantLocation
from flamectl.mission.plot_map import MapPlant, infer_row_gaps, merge_views


def _seen(x: float, y: float, top_z: float, r: float, depth: float) -> PlantLocation:
    return PlantLocation(
        Detection((0.0, 0.0, 10.0, 10.0), 0.5, "weed"),
        np.array([x, y, top_z]),
        r,
        depth,
        np.zeros((0, 2)),
    )


def _plot() -> PlotConfig:
    return PlotConfig.for_simulator(2, 6.0, 15)


def test_a_thin_weed_is_sized_by_its_nearest_view_and_mapped_a_weed() -> None:
    # seed 2's weed-6 as the two survey views located it (odom x, y, top z, radius, depth)
    views = [_seen(1.626, 0.171, 0.111, 0.0197, 1.426), _seen(1.623, 0.169, 0.113, 0.0297, 1.076)]
    m = merge_views(views, 0.0, _plot(), MissionConfig())
    assert [p.kind for p in m.plants] == ["weed"]
    assert m.plants[0].radius_m >= MissionConfig().min_target_radius_m


def test_the_median_still_sizes_a_plant_whose_near_view_saw_it_smaller() -> None:
    # (a crop's keep-out never shrinks by taking the nearest view)
    views = [_seen(2.0, -0.75, 0.25, 0.11, 1.4), _seen(2.0, -0.75, 0.25, 0.10, 1.0)]
    m = merge_views(views, 0.0, _plot(), MissionConfig())
    assert m.plants[0].kind == "crop" and m.plants[0].radius_m >= 0.105


def _crop(x: float, y: float = -0.75) -> MapPlant:
    return MapPlant("", "crop", (x, y), 0.26, 0.11, 1)


def test_no_inferred_crop_is_placed_on_a_detected_weed() -> None:
    plot = _plot().model_copy(update={"crop_spacing_m": 0.45})
    crops = [_crop(1.6), _crop(2.5)]  # a gap at 2.05 (one missing plant), the row's ends beyond
    base = infer_row_gaps(crops, plot)
    xs = sorted(round(p.xy[0], 3) for p in base if abs(p.xy[1] + 0.75) < 0.01)
    assert 2.05 in xs and 1.15 in xs and 0.7 in xs
    # a weed seen where the row's spacing puts the missing crop at 1.15 (seed 0's w00: 6 cm off)
    weed = MapPlant("w00", "weed", (1.21, -0.69), 0.055, 0.05, 1)
    got = infer_row_gaps([*crops, weed], plot)
    for p in got:
        d = float(np.hypot(p.xy[0] - weed.xy[0], p.xy[1] - weed.xy[1]))
        # never covering the weed's centre, never overlapping its canopy
        assert d >= p.radius_m + weed.radius_m - 1e-6, (p, d)
    # the other gaps keep their inferred crops
    xs2 = sorted(round(p.xy[0], 3) for p in got)
    assert 2.05 in xs2 and 0.7 in xs2


def test_an_inferred_crop_beside_a_weed_moves_along_the_row_to_touch_it_only() -> None:
    plot = _plot().model_copy(update={"crop_spacing_m": 0.45})
    crops = [_crop(1.6), _crop(2.5)]
    # the weed's canopy overlaps the inferred crop at 2.05, its centre outside it
    weed = MapPlant("w01", "weed", (2.19, -0.75), 0.05, 0.04, 2)
    got = [p for p in infer_row_gaps([*crops, weed], plot) if 1.7 < p.xy[0] < 2.4]
    assert len(got) == 1
    c = got[0]
    d = float(np.hypot(c.xy[0] - weed.xy[0], c.xy[1] - weed.xy[1]))
    assert abs(d - (c.radius_m + weed.radius_m)) < 1e-6
    assert c.xy[0] < 2.05  # moved away from the weed


def test_a_grass_the_far_views_measure_small_is_still_a_weed() -> None:
    # a 6 cm grass in the corridor, measured 2.48 cm by eight survey views at 1.1–1.8 m (the
    # detector's opening erased its blades there): before, under min_target_radius_m, ``other``
    views = [_seen(1.394, 0.005, 0.064, 0.0248, 1.1 + 0.1 * k) for k in range(8)]
    m = merge_views(views, 0.0, _plot(), MissionConfig())
    assert [p.kind for p in m.plants] == ["weed"]
    # a speck is still no weed
    speck = [_seen(6.34, -0.39, 0.047, 0.0129, 1.2)]
    assert [p.kind for p in merge_views(speck, 0.0, _plot(), MissionConfig()).plants] == ["other"]
