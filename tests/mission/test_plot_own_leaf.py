"""A close-up neighbour that is the weed's own leaf tip is no crop (issue 14, seed 1 w13 of the
default plot, light wind): the close-up detector split the weed (4.1 cm radius) into its body and
a 3 mm leaf tip at its edge; in the row band that tip was taken for a crop, and the weed was
skipped ``too close to crop`` with the nearest true crop 13 cm away. The recorded close-up
detections are the stage input here."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from flamectl.config.schema import PlotConfig
from flamectl.mission.plot_weed import _row_neighbours, own_leaf


def _det(xyz: tuple[float, float, float], r: float) -> SimpleNamespace:
    return SimpleNamespace(center_odom=np.array(xyz), radius_m=r)


# seed 1 w13's weed_located event: the weed and its one neighbour (a "weed" 9x9 px, score 0.29)
WEED = _det((5.90735, -0.64514, 0.06351), 0.0414)
TIP = _det((5.93715, -0.67896, 0.06337), 0.0032)


def _plot() -> PlotConfig:
    return PlotConfig.for_simulator(2, 6.0, 15)


def test_a_leaf_tip_at_the_weeds_edge_is_no_crop() -> None:
    plot = _plot()
    assert own_leaf(WEED, TIP, plot)
    cu = SimpleNamespace(weed=WEED, neighbours=[TIP])
    # the tip stands in the row band: before, it became a crop canopy for the keep-out
    assert _row_neighbours(plot, cu) == []


def test_a_plant_beside_the_weed_in_the_row_stays_a_crop() -> None:
    plot = _plot()
    # as large as the survey measures, touching the weed: a crop for the keep-out
    big = _det((5.97, -0.68, 0.2), plot.survey_min_radius_m + 0.01)
    # a small detection away from the weed's canopy: not its leaf
    far = _det((5.99, -0.70, 0.06), 0.004)
    assert not own_leaf(WEED, big, plot)
    assert not own_leaf(WEED, far, plot)
    cu = SimpleNamespace(weed=WEED, neighbours=[TIP, big, far])
    got = _row_neighbours(plot, cu)
    assert [c.xy for c in got] == [(5.97, -0.68), (5.99, -0.70)]
