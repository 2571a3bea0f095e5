"""A stop estimates its flame again when a weed's sighting missed by more than
``plot.resight_miss_m`` or the dwell's fitted flame shows a changed wind (:mod:`.plot_flame`), and
logs why (``flame_reestimate``) in the plot's events; the new estimate does not pool the stale
estimate's fits."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from plot_stop_fakes import Events, fake_stop_run

from flamectl.config.schema import PlotConfig
from flamectl.mission import plot_flame, plot_stop
from flamectl.mission.flame_estimate import FlameEstimate
from flamectl.mission.plot_flame import (
    StopFlame,
    check_wind,
    dwell_fit_tip,
    miss_reason,
    wind_reason,
)
from flamectl.mission.plot_plan import Stop

PLOT = PlotConfig.for_simulator(1, 2.0, 0)


def _bent(bend_xy: tuple[float, float], length_m: float = 0.35, n: int = 20) -> np.ndarray:
    """A flame from a nozzle pointing down (odom axes), its tip carried ``bend_xy`` (m) off,
    the bend growing with the square of the depth (as a plume picks up the wind)."""
    s = np.linspace(0.0, 1.0, n)
    C = np.zeros((n, 3))
    C[:, 2] = -length_m * s
    C[:, :2] = np.outer(s**2, bend_xy)
    return C


def test_a_large_sighting_miss_marks_the_estimate_stale() -> None:
    assert miss_reason([0.025, 0.025], PLOT) == "miss"  # 3.5 cm > 3 cm
    assert miss_reason([0.02, -0.01], PLOT) is None
    assert miss_reason(None, PLOT) is None


def test_a_changed_fitted_wind_marks_the_estimate_stale() -> None:
    pred = _bent((0.04, 0.0))
    # the same wind, the dwell's flame a little shorter (the ground stops it): no change
    same = _bent((0.04, 0.0))[15] + np.array([0.004, -0.003, 0.0])
    chk = check_wind(pred, same, 2, 0.004, PLOT)
    assert wind_reason(chk, PLOT) is None, chk
    # the wind turned: the flame blown the other way
    back = _bent((-0.03, 0.0))[15]
    chk = check_wind(pred, back, 2, 0.004, PLOT)
    assert chk.shift_m > chk.allowed_m and wind_reason(chk, PLOT) == "wind"
    # turned by 60° with a bend too short to move the tip past rewind_tip_m: the turn says so
    ang = np.radians(60.0)
    turned = _bent((0.022 * np.cos(ang), 0.022 * np.sin(ang)))[-1]
    chk = check_wind(_bent((0.022, 0.0)), turned, 2, 0.0, PLOT)
    assert chk.shift_m < chk.allowed_m and chk.turn_rad is not None
    assert wind_reason(chk, PLOT) == "wind"
    # a noisy estimate (its tip wanders 3 cm frame to frame) needs a bigger shift
    chk = check_wind(pred, _bent((0.0, 0.0))[15], 2, 0.03, PLOT)
    assert chk.allowed_m > 0.06 and wind_reason(chk, PLOT) is None


def _estimate(tag: str) -> FlameEstimate:
    return FlameEstimate(_bent((0.01, 0.0)), np.full(20, 0.01), (), tag)


@pytest.mark.parametrize("reason", ["miss", "wind"])
def test_a_stale_estimate_is_estimated_again_before_the_next_weed(
    monkeypatch: pytest.MonkeyPatch, reason: str
) -> None:
    plot_ev, stop_ev = Events(), Events()
    pooled: list[FlameEstimate | None] = []

    def fake_estimate(ctx: Any, stage: str, gz: float, near: Any, prev: Any) -> FlameEstimate:
        pooled.append(prev)
        return _estimate(f"estimate-{len(pooled)}")

    treated: list[tuple[str, str]] = []

    def fake_treat(run: Any, sf: StopFlame, pmap: Any, w: Any) -> None:
        assert sf.estimate is not None
        treated.append((w, sf.estimate.stage))
        if w == "w1":
            sf.mark(reason, weed=w)

    run = fake_stop_run(PLOT, plot_ev, stop_ev, lambda: 0.0)
    monkeypatch.setattr(plot_flame, "estimate_flame", fake_estimate)
    monkeypatch.setattr(plot_stop, "treat_weed", fake_treat)
    pmap = SimpleNamespace(plants=[], ground_z=0.0, weed=lambda w: w)
    old = _estimate("previous stop")
    stop = Stop(0, (0.0, 0.0, 0.0), ("w1", "w2", "w3"))
    plot_stop.treat_stop(run, stop, pmap, ["w1", "w2", "w3"], old)  # type: ignore[arg-type]
    # the stop's first estimate pools the previous stop's fits; the re-estimate does not
    assert pooled == [old, None]
    assert treated == [("w1", "estimate-1"), ("w2", "estimate-2"), ("w3", "estimate-2")]
    why = [e for e in plot_ev.rows if e["event"] == "flame_reestimate"]
    assert len(why) == 1 and why[0]["reason"] == reason and why[0]["next_weed"] == "w2"
    assert [e["reason"] for e in stop_ev.rows if e["event"] == "flame_reestimate"] == [reason]


def test_only_a_plausible_dwell_fit_measures_the_wind() -> None:
    good = {"stage": "aim_fit", "tip_nozzle": [0.01, 0.02, 0.3], "n_ok": 2, "mean_iou": 0.6}
    good["length_m"] = 0.33
    got = dwell_fit_tip([good], 0.45, 0.5)
    assert got is not None and got[1] == 2
    np.testing.assert_allclose(got[0], [0.01, 0.02, 0.3])
    # the flame spread on the ground fits badly (a low IoU, an implausible length): no measurement
    assert dwell_fit_tip([{**good, "mean_iou": 0.36}], 0.45, 0.5) is None
    assert dwell_fit_tip([{**good, "length_m": 0.95}], 0.45, 0.5) is None
    assert dwell_fit_tip([{**good, "stage": "flame_fit"}], 0.45, 0.5) is None


def test_a_parking_burn_keeps_further_off_crops_the_more_the_wind_carries_the_flame() -> None:
    from flamectl.mission.plot_flame import park_plants
    from flamectl.mission.plot_map import MapPlant, PlotMap

    crop = MapPlant("c00", "crop", (0.3, 0.0), 0.25, 0.1, 1)
    weed = MapPlant("w00", "weed", (0.0, 0.3), 0.05, 0.05, 1)
    far = MapPlant("c01", "crop", (3.0, 0.0), 0.25, 0.1, 1)
    pmap = PlotMap((crop, weed, far), 0.0)
    calm = _estimate("calm")  # tip carried 1 cm
    blown = FlameEstimate(_bent((0.0, 0.12)), np.full(20, 0.01), (), "blown")
    r_calm = {p.center_odom[0]: p.radius_m for p in park_plants(pmap, (0.0, 0.0), PLOT, calm)}
    r_blown = {p.center_odom[0]: p.radius_m for p in park_plants(pmap, (0.0, 0.0), PLOT, blown)}
    assert set(r_calm) == {0.3, 0.0}  # the far crop is not near this parking pose
    # a weed only padded; a crop by the margin and the flame's sideways carry as well
    assert np.isclose(r_calm[0.0], 0.08) and np.isclose(r_blown[0.0], 0.08)
    assert np.isclose(r_calm[0.3], 0.1 + 0.03 + 0.05 + 0.01)
    assert np.isclose(r_blown[0.3], 0.1 + 0.03 + 0.05 + 0.12)
    # where no parking pose keeps that, the margin only — never less (the margin holds for every burn)
    lv1 = park_plants(pmap, (0.0, 0.0), PLOT, blown, level=1)[0].radius_m
    assert np.isclose(lv1, 0.1 + 0.03 + 0.05)
    with pytest.raises(IndexError):
        park_plants(pmap, (0.0, 0.0), PLOT, blown, level=2)


def test_the_parking_keepout_relaxes_only_where_no_parking_pose_keeps_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from flamectl.mission.context import StageError
    from flamectl.mission.plot_map import MapPlant, PlotMap

    pmap = PlotMap((MapPlant("c00", "crop", (0.3, 0.0), 0.25, 0.1, 1),), 0.0)
    radii: list[float] = []

    def fake_estimate(ctx: Any, stage: str, gz: float, near: Any, prev: Any) -> FlameEstimate:
        radii.append(near[0].radius_m)
        if len(radii) < 2:
            raise StageError("flame_fit: no safe parking pose where the thermal cameras see it")
        return _estimate("fitted")

    ev = Events()
    monkeypatch.setattr(plot_flame, "estimate_flame", fake_estimate)
    ctx = SimpleNamespace(ev=ev)
    got = plot_flame.park_and_estimate(ctx, pmap, (0.0, 0.0), PLOT, None, None)  # type: ignore[arg-type]
    assert got.stage == "fitted"
    assert radii[0] > radii[1] == pytest.approx(0.1 + 0.03 + PLOT.crop_margin_m)
    assert [e["level"] for e in ev.rows if e["event"] == "park_keepout_relaxed"] == [1]
    # no pose keeps even the margin: no parking burn (the StageError), the margin is not given up
    radii.clear()

    def never(ctx: Any, stage: str, gz: float, near: Any, prev: Any) -> FlameEstimate:
        radii.append(near[0].radius_m)
        raise StageError("flame_fit: no safe parking pose where the thermal cameras see it")

    monkeypatch.setattr(plot_flame, "estimate_flame", never)
    with pytest.raises(StageError, match="no safe parking pose"):
        plot_flame.park_and_estimate(ctx, pmap, (0.0, 0.0), PLOT, None, None)  # type: ignore[arg-type]
    assert min(radii) >= 0.1 + 0.03 + PLOT.crop_margin_m - 1e-9
    # a fit that fails is not retried with a smaller keep-out (no second burn for it)
    radii.clear()

    def failing_fit(*a: Any) -> FlameEstimate:
        radii.append(0.0)
        raise StageError("flame_fit: 16 pairs, none fitted")

    monkeypatch.setattr(plot_flame, "estimate_flame", failing_fit)
    with pytest.raises(StageError, match="none fitted"):
        plot_flame.park_and_estimate(ctx, pmap, (0.0, 0.0), PLOT, None, None)  # type: ignore[arg-type]
    assert len(radii) == 1


def test_the_plots_first_estimate_keeps_the_crop_margin_too(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The estimate before the first stop is a parking burn like any other: crops kept off by the
    margin and the carry (it once passed a plain 3 cm pad)."""
    from flamectl.mission import plot as plot_mod
    from flamectl.mission.plot_map import MapPlant, PlotMap

    pmap = PlotMap((MapPlant("c00", "crop", (0.3, 0.0), 0.25, 0.1, 1),), 0.0)
    radii: list[float] = []

    def fake_estimate(ctx: Any, stage: str, gz: float, near: Any, prev: Any) -> FlameEstimate:
        radii.append(near[0].radius_m)
        return _estimate("first")

    monkeypatch.setattr(plot_flame, "estimate_flame", fake_estimate)
    ctx = SimpleNamespace(ev=Events(), robot=SimpleNamespace(base=SimpleNamespace(pose=_origin)))
    run = SimpleNamespace(
        plot=PLOT, status=lambda **kw: None, unit=lambda name, fn: {"status": "ok", **fn(ctx)}
    )
    got = plot_mod._first_estimate(run, pmap)  # type: ignore[arg-type]
    assert got is not None and got.stage == "first"
    assert radii and min(radii) >= 0.1 + 0.03 + PLOT.crop_margin_m - 1e-9


def _origin() -> Any:
    return SimpleNamespace(x=0.0, y=0.0, yaw=0.0)
