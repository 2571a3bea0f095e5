"""The burner's measured ground heating (:mod:`flamectl.mission.dose_model`): the tables are the
simulator's flame heating a flat surface (re-measured here for a flame the tables did not
include), and they say what drives a weed's lethal cover — the visible tip's height above the
surface, the dwell and the wind."""

from __future__ import annotations

import importlib.util
import itertools
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from flamectl.config.schema import PlotConfig
from flamectl.mission.dose_model import (
    DWELL_S,
    STANDOFF_M,
    hot_area_m2,
    lethal_area_m2,
    tip_cos,
    tip_standoff_m,
)
from flamectl.mission.plot_dose import measured_applies


def _bench() -> ModuleType:
    path = Path(__file__).resolve().parents[2] / "benchmarks" / "dose_table.py"
    spec = importlib.util.spec_from_file_location("dose_table", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize(("wind", "cos"), [(0.8, 0.9), (3.0, 0.5)])
def test_the_table_holds_a_flame_it_was_not_measured_on(wind: float, cos: float) -> None:
    # flame seed 7 is in neither table; at a standoff the aim takes (the tip 2 cm above the surface). The
    # flames' reach scatters by ~1-2 cm (flicker, wind): its areas lie within the table's 2 cm
    # higher and lower
    rows = _bench().measure(wind, 7, (0.02,))
    for r in rows:
        s = float(r["s"])
        for t in (2.0, 3.0, 4.5, 9.0):
            for key, area in (("L", lethal_area_m2), ("H", hot_area_m2)):
                got = float(r[f"{key}{t}"])
                lo, hi = area(s + 0.02, t, cos) * 1e4, area(s - 0.02, t, cos) * 1e4
                assert lo - 5.0 <= got <= hi + 5.0, (wind, s, t, key, lo, got, hi)


def test_lethal_cover_falls_with_the_tips_height_and_grows_with_the_dwell() -> None:
    for cos in (0.9, 0.5):
        for t in DWELL_S:
            a = [lethal_area_m2(float(s), float(t), cos) for s in STANDOFF_M]
            assert all(x >= y for x, y in itertools.pairwise(a)), (cos, t, a)
        for s in STANDOFF_M:
            a = [lethal_area_m2(float(s), float(t), cos) for t in DWELL_S]
            assert all(x <= y for x, y in itertools.pairwise(a)), (cos, s, a)
            # the hot spot (15 K) is never smaller than the lethal (30 K) area
            assert all(
                hot_area_m2(float(s), float(t), cos) >= lethal_area_m2(float(s), float(t), cos)
                for t in DWELL_S
            )
    # 3 s with the visible tip at the surface vs 4 cm above it vs 8 cm: 104, 54, 0 cm² (light)
    assert lethal_area_m2(0.0, 3.0) == pytest.approx(104e-4)
    assert lethal_area_m2(0.04, 3.0) < 0.6 * lethal_area_m2(0.0, 3.0)
    assert lethal_area_m2(0.08, 3.0) == 0.0 and lethal_area_m2(0.08, 9.0) > 0.0
    # a strong wind's bent flame leaves less past its tip: 2 vs 28 cm² 6 cm below it after 3 s
    assert lethal_area_m2(0.06, 3.0, 0.5) < 0.2 * lethal_area_m2(0.06, 3.0, 0.9)
    # interpolated between the tables; a shorter dwell than the table's in proportion
    mid = lethal_area_m2(0.05, 5.0, 0.7)
    assert lethal_area_m2(0.05, 5.0, 0.5) <= mid <= lethal_area_m2(0.05, 5.0, 0.9)
    assert lethal_area_m2(0.0, 0.5) == pytest.approx(0.5 * lethal_area_m2(0.0, 1.0))
    assert lethal_area_m2(0.2, 9.0) == 0.0 and lethal_area_m2(0.0, 0.0) == 0.0


def test_the_tips_height_and_direction_from_the_estimated_flame() -> None:
    # a straight flame 0.3 m down, the nozzle 0.4 m above a weed top at z = 0.05
    straight = np.column_stack([np.zeros(7), np.zeros(7), -np.linspace(0.0, 0.3, 7)])
    assert tip_standoff_m(straight, 0.45, 0.05) == pytest.approx(0.10)
    assert tip_cos(straight) == pytest.approx(1.0)
    # bent: the last part runs 45 degrees off vertical
    bent = straight.copy()
    bent[5:, 0] = [0.05, 0.10]
    bent[5:, 2] = [-0.25, -0.30]
    assert tip_cos(bent) == pytest.approx(np.cos(np.radians(45.0)), abs=1e-6)


def test_a_flame_bent_by_a_strong_wind_takes_the_inset_model() -> None:
    plot = PlotConfig.for_simulator(2, 6.0, 15).model_copy(update={"dose_model": "measured"})
    s = np.linspace(0.0, 0.3, 7)
    for deg, measured in ((0.0, True), (30.0, True), (60.0, False), (80.0, False)):
        a = np.radians(deg) * s / 0.3  # the bend grows along the flame to ``deg`` at its tip
        C = np.column_stack(
            [np.cumsum(np.sin(a)) * 0.05, np.zeros(7), -np.cumsum(np.cos(a)) * 0.05]
        )
        assert measured_applies(plot, C) is measured, deg
    straight = np.column_stack([np.zeros(7), np.zeros(7), -s])
    assert measured_applies(plot, straight)
    assert not measured_applies(plot.model_copy(update={"dose_model": "inset"}), straight)
