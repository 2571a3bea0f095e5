"""No inferred crop where the survey saw the spot clear (issue 14, seed 0 w04 of the default plot,
light wind): row 0 has a gap (no crop at x ≈ 1.15 in the world); the map inferred one there from
the row's spacing, moved it along the row until it touched the weed w04 beside the gap, and w04
was skipped ``too close to crop`` — its nearest true crop 11 cm off its canopy. The survey's
views saw that spot whole; a crop there would have been mapped. The map's plants are the
recorded ones of that run (plot.json, odom)."""

from __future__ import annotations

from shapely.geometry import Point, box

from flamectl.config.schema import PlotConfig
from flamectl.mission.plot_map import MapPlant, infer_row_gaps, seen_clear

# seed 0's mapped (seen) crops of row 0 near the gap, and the weed beside it
CROPS = [
    MapPlant("c05", "crop", (1.6138, -0.7348), 0.1813, 0.1106, 1),
    MapPlant("c06", "crop", (2.034, -0.8063), 0.1741, 0.0311, 1),
    MapPlant("c10", "crop", (2.9753, -0.7314), 0.2429, 0.0978, 1),
    MapPlant("c12", "crop", (3.413, -0.7553), 0.2083, 0.0972, 1),
]
W04 = MapPlant("w04", "weed", (1.386, -0.7477), 0.0623, 0.0495, 2)


def _plot() -> PlotConfig:
    return PlotConfig.for_simulator(2, 6.0, 15)


def _near_w04(crops: list[MapPlant]) -> list[MapPlant]:
    return [p for p in crops if abs(p.xy[0] - 1.25) < 0.15 and p.xy[1] < 0]


def test_the_spot_a_view_saw_clear_gets_no_inferred_crop() -> None:
    plot = _plot()
    # as before (no views' record): a crop inferred in the gap, touching w04
    before = _near_w04(infer_row_gaps([*CROPS, W04], plot))
    assert len(before) == 1
    # a survey view that saw the row there, x 0.95 .. 1.55 (clear of its border and the torch)
    view = box(0.95, -0.95, 1.55, -0.55)
    assert seen_clear([view], before[0].xy, before[0].radius_m)
    assert _near_w04(infer_row_gaps([*CROPS, W04], plot, [view])) == []


def test_a_spot_no_single_view_saw_whole_keeps_its_inferred_crop() -> None:
    plot = _plot()
    # two views each ending in the middle of the gap: a crop there at each one's border would
    # have been left out of both
    halves = [box(0.9, -0.95, 1.22, -0.55), box(1.22, -0.95, 1.6, -0.55)]
    got = _near_w04(infer_row_gaps([*CROPS, W04], plot, halves))
    assert len(got) == 1
    assert not seen_clear(halves, got[0].xy, got[0].radius_m)
    # nor a view that saw only a sliver of it
    assert not seen_clear([Point(got[0].xy).buffer(0.5 * got[0].radius_m)], got[0].xy, 0.11)


def test_a_view_sees_the_soil_not_under_a_plant() -> None:
    import numpy as np

    from flamectl.geometry.camera import PinholeCamera
    from flamectl.mission.plot_survey import seen_ground

    # a camera 1 m above flat soil looking straight down (odom z up; camera z down)
    cam = PinholeCamera(
        np.array([[400.0, 0, 160], [0, 400.0, 120], [0, 0, 1]]), np.zeros(5), 320, 240
    )
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = 1.0
    depth = np.ones((240, 240 + 80))
    # a plant 20 cm tall, 10 cm in radius, at the image centre: its leaves nearer the camera
    v, u = np.mgrid[0:240, 0:320]
    x, y = (u - 160) / 400.0, (v - 120) / 400.0
    plant = np.hypot(x - 0.1, y) < 0.1 * 0.8
    depth[plant] = 0.8
    seen = seen_ground(depth, cam, T, np.zeros((240, 320), dtype=bool), 0.0)
    assert seen_clear([seen], (-0.15, 0.0), 0.05)  # bare soil in view
    assert not seen_clear([seen], (0.1, 0.0), 0.08)  # under the plant's leaves: not seen
    # the torch in view hides its part of the image
    blocked = np.zeros((240, 320), dtype=bool)
    blocked[:, :120] = True
    assert not seen_clear([seen_ground(depth, cam, T, blocked, 0.0)], (-0.15, 0.0), 0.05)
