"""The dose's predicted lethal footprint allows for the sighted aim's error (issue 14): on the
default plot (seed 2, light wind) 3 s dwells whose planned footprint covered 0.36–0.51 of the
leaves landed 1–3 cm off their plan and left 0.16–0.59 of the canopy at the lethal dose (weeds
alive). :func:`~flamectl.mission.plot_dose.lethal_inset_m` now insets the footprint by
``plot.dose_aim_error_m`` too: the coverage it predicts holds wherever within that error the
footprint lands, so the dwell is lengthened where the planned one would not be sure to kill."""

from __future__ import annotations

import numpy as np
from shapely.geometry import Point

from flamectl.config.schema import PlotConfig
from flamectl.mission.plot_dose import lethal_inset_m


def _plot(**kw: object) -> PlotConfig:
    return PlotConfig.for_simulator(2, 6.0, 15).model_copy(update=kw)


def test_the_inset_holds_the_aim_error() -> None:
    plot = _plot()
    assert plot.dose_aim_error_m > 0
    base = lethal_inset_m(plot.model_copy(update={"dose_aim_error_m": 0.0}), 3.0, 3.0)
    assert lethal_inset_m(plot, 3.0, 3.0) == base + plot.dose_aim_error_m
    # a longer dwell heats nearer the edge, but the aim's error stays
    assert lethal_inset_m(plot, 9.0, 3.0) > plot.dose_aim_error_m


def test_the_predicted_cover_holds_wherever_the_flame_lands_within_the_error() -> None:
    plot = _plot()
    err = plot.dose_aim_error_m
    # a weed of 6 cm radius (its leaves: the disk), a footprint of 3.4 cm radius on its centre
    leaves = Point(0.0, 0.0).buffer(0.06, 64)
    hull = Point(0.0, 0.0).buffer(0.034, 64)

    def cover(fp: object) -> float:
        return float(fp.intersection(leaves).area / leaves.area)  # type: ignore[attr-defined]

    predicted = cover(hull.buffer(-lethal_inset_m(plot, 3.0, 3.0)))
    landed = []
    for a in np.radians(np.arange(0.0, 360.0, 45.0)):
        d = err * np.array([np.cos(a), np.sin(a)])
        moved = Point(float(d[0]), float(d[1])).buffer(0.034, 64)
        # the cells truly lethal: the landed footprint's inset for the dwell's time; on the leaves
        # the prediction counted
        lethal = moved.buffer(
            -lethal_inset_m(plot.model_copy(update={"dose_aim_error_m": 0.0}), 3.0, 3.0)
        )
        planned = hull.buffer(-lethal_inset_m(plot, 3.0, 3.0))
        landed.append(float(lethal.intersection(planned).area) / float(planned.area))
    # every cell the prediction counted is lethal wherever the footprint lands within the error
    assert min(landed) > 0.999
    assert predicted < cover(
        hull.buffer(-lethal_inset_m(plot.model_copy(update={"dose_aim_error_m": 0.0}), 3.0, 3.0))
    )
