"""A stop whose flame is still trusted takes no parking burn (issue 14, time per weed): the plot's
last estimate serves the next stop while no weed found it stale and it is at most
``plot.reuse_estimate_s`` old (:func:`flamectl.mission.plot_stop.reuse_reason`); a stale or an old
one is estimated again at the stop. (On main every stop but the first took a parking burn: 2.5 s
of arm moves and a 3 s burn, 5.5-13 s with a shifted parking pose, at 7 of 8 stops of seed 0.)"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from plot_stop_fakes import Events, fake_stop_run

from flamectl.config.schema import PlotConfig
from flamectl.mission import plot_flame, plot_stop
from flamectl.mission.flame_estimate import FlameEstimate
from flamectl.mission.plot_flame import StopFlame
from flamectl.mission.plot_plan import Stop
from flamectl.mission.plot_stop import reuse_reason, treat_stop

# reuse is opt-in (plot.reuse_estimate_s: 0 by default); these tests turn it on, first with
# the age and staleness rules alone (the confirmation's rules: their own test below)
PLOT = PlotConfig.for_simulator(1, 2.0, 0).model_copy(
    update={"reuse_estimate_s": 60.0, "reuse_confirmed_only": False}
)


def test_by_default_every_stop_takes_its_own_parking_burn() -> None:
    default = PlotConfig.for_simulator(1, 2.0, 0)
    assert default.reuse_estimate_s == 0.0
    sf = StopFlame(_estimate("a"), taken_t=100.0)
    assert reuse_reason(sf, 101.0, default) is None


def _estimate(tag: str) -> FlameEstimate:
    C = np.zeros((20, 3))
    C[:, 2] = -np.linspace(0.0, 0.35, 20)
    return FlameEstimate(C, np.full(20, 0.01), (), tag)


def test_a_trusted_recent_estimate_serves_the_next_stop() -> None:
    sf = StopFlame(_estimate("a"), taken_t=100.0)
    assert PLOT.reuse_estimate_s > 0
    why = reuse_reason(sf, 100.0 + PLOT.reuse_estimate_s - 1.0, PLOT)
    assert why is not None and "no weed found it stale" in why
    # too old: the stop estimates again (the mean wind drifts)
    assert reuse_reason(sf, 100.0 + PLOT.reuse_estimate_s + 1.0, PLOT) is None
    # stale: a weed's sighting missed (or its dwell saw a changed wind)
    sf.mark("miss", weed="w1")
    assert reuse_reason(sf, 101.0, PLOT) is None
    assert reuse_reason(sf, 101.0, PLOT, near_first=True) is None
    # no estimate, or no time for it: nothing to reuse (but near the first stop, as before)
    assert reuse_reason(StopFlame(None), 0.0, PLOT) is None
    assert reuse_reason(StopFlame(_estimate("b")), 0.0, PLOT) is None
    assert reuse_reason(StopFlame(_estimate("b")), 0.0, PLOT, near_first=True) is not None
    # off in the config: every stop takes its own parking burn
    off = PLOT.model_copy(update={"reuse_estimate_s": 0.0})
    assert reuse_reason(StopFlame(_estimate("c"), taken_t=100.0), 101.0, off) is None


def _fakes(monkeypatch: pytest.MonkeyPatch, now: list[float]) -> tuple[Any, list[str], Events]:
    plot_ev, stop_ev = Events(), Events()
    burns: list[str] = []

    def fake_estimate(ctx: Any, stage: str, gz: float, near: Any, prev: Any) -> FlameEstimate:
        burns.append(stage)
        now[0] += 6.0  # the parking burn's mission time
        return _estimate(f"burn-{len(burns)}")

    def fake_treat(run: Any, sf: StopFlame, pmap: Any, w: Any) -> None:
        assert sf.estimate is not None
        now[0] += 20.0
        if w == "stale":
            sf.mark("miss", weed=w)

    run = fake_stop_run(PLOT, plot_ev, stop_ev, lambda: now[0])
    monkeypatch.setattr(plot_flame, "estimate_flame", fake_estimate)
    monkeypatch.setattr(plot_stop, "treat_weed", fake_treat)
    return run, burns, plot_ev


def test_a_reused_stop_takes_no_parking_burn_and_a_stale_one_estimates_again(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    now = [50.0]
    run, burns, plot_ev = _fakes(monkeypatch, now)
    pmap = SimpleNamespace(plants=[], ground_z=0.0, weed=lambda w: w)
    # stop 0 estimates (nothing to reuse); its flame is taken at t = 56
    sf = treat_stop(run, Stop(0, (0.0, 0.0, 0.0), ("w1",)), pmap, ["w1"], None)  # type: ignore[arg-type]
    assert len(burns) == 1 and sf.taken_t == 56.0 and sf.estimate is not None
    # stop 1: 20 s later, trusted — walked to, no parking burn, the same estimate and its time
    why = reuse_reason(sf, now[0], PLOT)
    assert why is not None
    first = sf.estimate
    sf = treat_stop(
        run, Stop(1, (1.0, 0.0, 0.0), ("stale",)), pmap, ["stale"], first, why, sf.taken_t
    )  # type: ignore[arg-type]
    assert len(burns) == 1 and sf.estimate is first and sf.taken_t == 56.0
    reused = [e for e in plot_ev.rows if e["event"] == "flame_reused"]
    assert [e["stop"] for e in reused] == [1] and reused[0]["reason"] == why
    # its weed found it stale: stop 2 takes a parking burn of its own
    assert sf.stale == "miss" and reuse_reason(sf, now[0], PLOT) is None
    sf = treat_stop(
        run, Stop(2, (2.0, 0.0, 0.0), ("w3",)), pmap, ["w3"], sf.estimate, False, sf.taken_t
    )  # type: ignore[arg-type]
    assert len(burns) == 2 and sf.estimate is not first and sf.taken_t == now[0] - 20.0


def test_a_reused_estimate_was_confirmed_by_the_last_sighting_and_faces_the_same_way() -> None:
    plot = PLOT.model_copy(update={"reuse_confirmed_only": True, "reuse_max_turn_deg": 45.0})
    sf = StopFlame(_estimate("a"), taken_t=100.0, taken_yaw=0.1)
    # not confirmed (no sighting yet, or its heat landed off the plan, or none): a parking burn
    assert reuse_reason(sf, 110.0, plot, yaw=0.1) is None
    sf.confirmed = True
    why = reuse_reason(sf, 110.0, plot, yaw=0.1 + np.radians(40.0))
    assert why is not None and "confirmed" in why and "40 deg" in why
    # the body turned further (across the wrap-around too): the camera-borne errors turned too
    assert reuse_reason(sf, 110.0, plot, yaw=0.1 + np.radians(50.0)) is None
    assert reuse_reason(sf, 110.0, plot, yaw=0.1 - np.radians(50.0) + 2 * np.pi) is None
    assert reuse_reason(sf, 110.0, plot, yaw=0.1 - np.radians(40.0) + 2 * np.pi) is not None
    # the yaw unknown on either side: no reuse; the age and staleness rules still hold
    assert reuse_reason(sf, 110.0, plot, yaw=None) is None
    assert (
        reuse_reason(StopFlame(_estimate("b"), taken_t=100.0, confirmed=True), 110.0, plot, yaw=0)
        is None
    )
    assert reuse_reason(sf, 100.0 + plot.reuse_estimate_s + 1.0, plot, yaw=0.1) is None
    sf.mark("miss", weed="w1")
    assert reuse_reason(sf, 110.0, plot, yaw=0.1) is None
    # near the first stop the survey's estimate serves as before (no weed has sighted with it)
    fresh = StopFlame(_estimate("c"), taken_t=100.0, taken_yaw=3.0)
    assert reuse_reason(fresh, 101.0, plot, near_first=True, yaw=0.0) is not None
