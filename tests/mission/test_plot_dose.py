"""A large weed gets the lethal dose on enough of its canopy (issue 14): from a nozzle high above
the weed (the flame's tip reaching 4 cm past its top) one aim point's dwell heats a 20–40 cm²
footprint, and a grass of 9 cm radius standing alone in the corridor was not killed by it
(lethal coverage 0.27); the dwell sized to the weed (:mod:`flamectl.mission.plot_dose`: further
aim points covering its leaves) kills it in truth, each aim point cleared by the crop keep-out
before its gas opened, and no crop heated."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest

from flamectl.config.loader import load_config
from flamectl.config.schema import PlotConfig
from flamectl.hardware.sim.plot_field import plot_plants
from flamectl.mission.plot import run_plot
from flamectl.mission.plot_truth import KILL_FRACTION

pytestmark = pytest.mark.slow

SEED = 7
R_WEED_M = 0.09


def _plot() -> PlotConfig:
    base = PlotConfig.for_simulator(2, 1.6, 0)
    rng = np.random.default_rng(np.random.SeedSequence(SEED).spawn(10)[0])
    crops = list(plot_plants(rng, base.model_copy(update={"sim_weed_xyr": ()})))
    # in the corridor between the rows, at mid-length: far from every crop
    weed = (1.4, 0.0, R_WEED_M)
    assert min(np.hypot(c.x - 1.4, c.y) - c.radius_m - R_WEED_M for c in crops) > 0.3
    return base.model_copy(update={"sim_weed_xyr": (weed,)})


def _run(tmp: Any, **plot_update: Any) -> Any:
    pc = _plot().model_copy(update={"aim_max_tip_reach_m": 0.04, **plot_update})
    config = load_config(None)
    # (the person check off: it is not what this test is about, and its false alarms on a
    # sunny plot are another issue's)
    safety = config.safety.model_copy(
        update={"person_check": False, "unsafe_ok": ("person_check",)}
    )
    config = config.model_copy(
        update={"sim": config.sim.model_copy(update={"seed": SEED}), "plot": pc, "safety": safety}
    )
    return run_plot(config, plot=pc, out=tmp)


def _events(folder: Any) -> list[dict[str, Any]]:
    return [json.loads(ln) for ln in (folder / "events.jsonl").read_text().splitlines() if ln]


@pytest.fixture(scope="module")
def one_point(tmp_path_factory: pytest.TempPathFactory) -> Any:
    return _run(tmp_path_factory.mktemp("dose1"), dose_max_points=1)


@pytest.fixture(scope="module")
def sized(tmp_path_factory: pytest.TempPathFactory) -> Any:
    return _run(tmp_path_factory.mktemp("dose"), dose_max_points=4)


def test_one_aim_point_does_not_kill_the_large_weed(one_point: Any) -> None:
    # what the plot did before the dose was sized: the scene is one where it matters
    r = one_point.result
    row = r["weeds"][0]
    assert row["outcome"] == "treated", row
    pw = r["truth"]["per_weed"][row["weed"]]
    assert pw["lethal_coverage"] < KILL_FRACTION, pw


def test_the_dose_sized_to_the_weed_kills_it_keeping_every_aim_point_off_the_crops(
    sized: Any,
) -> None:
    r = sized.result
    row = r["weeds"][0]
    assert row["outcome"] == "treated", row
    pw = r["truth"]["per_weed"][row["weed"]]
    assert pw["killed"] is True and pw["lethal_coverage"] >= KILL_FRACTION, pw
    assert r["truth"]["crop_plants_heated"] == 0
    evs = _events(sized.root / row["folder"])
    kinds = [e["event"] for e in evs]
    dose = next(e for e in evs if e["event"] == "dose_plan")
    assert dose["points"] >= 2 and dose["covered_frac"] > dose["first_frac"]
    # every further aim point: checked by the keep-out (and clear) before its gas opened
    points = [i for i, k in enumerate(kinds) if k == "aim_point"]
    assert len(points) == dose["points"] - 1
    for i in points:
        gas = next(j for j in range(i, len(kinds)) if kinds[j] == "gas_open")
        assert i < gas
        checks = [
            evs[j] for j in range(i) if kinds[j] == "keepout" and evs[j]["burn"] == "dwell_point"
        ]
        assert checks and all(c["ok"] for c in checks[-len(points) :])
    # the truth scores the whole dwell (every aim point's heat) for precision
    assert pw["precision"] is not None
