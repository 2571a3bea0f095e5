"""No blind dwell (issue 14, seed 2's w03): a sighting burn that left no hot spot on the weed — and
the one after the flame's re-estimate, or none when no parking burn was possible there — says the
predicted flame the crop keep-out checked does not land where predicted. Before, the plot dwelled
3 s on it anyway (every such dwell on the default plots left its weed alive, and w03's heat landed
out of the camera's view); now the weed fails ``unsighted`` without a dwell."""

from __future__ import annotations

from flamectl.config.schema import PlotConfig
from flamectl.mission.plot_weed import NO_HOT_SPOT, unsighted


def _plot(**kw: object) -> PlotConfig:
    return PlotConfig.for_simulator(2, 6.0, 15).model_copy(update=kw)


def test_no_dwell_after_a_sighting_that_left_no_hot_spot() -> None:
    why = unsighted(
        {"event": "sighting", "corrected": False, "reason": "no hot spot"}, False, _plot()
    )
    assert why is not None and why.startswith(NO_HOT_SPOT)


def test_a_sighted_flame_dwells() -> None:
    ok = {"event": "sighting", "corrected": True, "miss_m": [0.01, 0.0]}
    assert unsighted(ok, True, _plot()) is None
    # a hot spot close enough not to correct: the flame lands where predicted
    assert (
        unsighted({"event": "sighting", "corrected": False, "miss_m": [0.0, 0.0]}, False, _plot())
        is None
    )
    # no sighting at all (sighting_s = 0): the trial's behaviour
    assert unsighted({}, False, _plot()) is None


def test_the_blind_dwell_can_be_asked_for() -> None:
    last = {"event": "sighting", "corrected": False, "reason": "no hot spot"}
    assert unsighted(last, False, _plot(dwell_unsighted=True)) is None
