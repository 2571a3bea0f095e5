"""A large weed gets the lethal dose on enough of its canopy (issue 14): from a nozzle high above
the weed (the flame's tip reaching 4 cm past its top) one aim point's dwell heats a 20–40 cm²
footprint, and a grass of 11 cm radius standing alone in the corridor is not killed by it; the
dwell sized to the weed (:mod:`flamectl.mission.plot_dose`: its time and the flame tip's
height from the leaves the burner's measured lethal disk covers) kills it in truth, its aim
cleared by the crop keep-out before the gas opened, no crop heated, and the heat still on the weed (precision ≥ 0.95). (At 9 cm the branch
measured lethal coverage 0.27 after 3 s; after the merge with the nearer sighting views a 3 s
dwell reached 0.60 there, so the scene's weed is larger.)"""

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
R_WEED_M = 0.11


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
    # the dwell as before: dwell_s (3 s) at one aim point, the tip's band fixed
    return _run(tmp_path_factory.mktemp("dose1"), dose_max_dwell_s=3.0, dose_model="inset")


@pytest.fixture(scope="module", params=["inset", "measured"])
def sized(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Any:
    # the default ``inset`` model, and the opt-in ``measured`` one
    return _run(tmp_path_factory.mktemp("dose"), dose_model=request.param)


def test_one_aim_point_does_not_kill_the_large_weed(one_point: Any) -> None:
    # what the plot did before the dose was sized: the scene is one where it matters
    r = one_point.result
    row = r["weeds"][0]
    assert row["outcome"] == "treated", row
    pw = r["truth"]["per_weed"][row["weed"]]
    assert pw["lethal_coverage"] < KILL_FRACTION, pw
    assert row["burn_s"] < 3.5


def test_the_dose_sized_to_the_weed_kills_it_keeping_the_flame_off_the_crops(
    sized: Any, request: pytest.FixtureRequest
) -> None:
    r = sized.result
    row = r["weeds"][0]
    assert row["outcome"] == "treated", row
    pw = r["truth"]["per_weed"][row["weed"]]
    assert pw["killed"] is True and pw["lethal_coverage"] >= KILL_FRACTION, pw
    assert r["truth"]["crop_plants_heated"] == 0 and r["truth"]["crop_hot_cm2"] == 0
    evs = _events(sized.root / row["folder"])
    kinds = [e["event"] for e in evs]
    dose = next(e for e in evs if e["event"] == "dose_plan")
    assert dose["model"] == request.node.callspec.params["sized"]
    if dose["model"] == "measured":
        # the measured heating's lethal disk covers too few of the leaves at 3 s: a longer
        # dwell, the flame's tip within the aim's heights
        assert dose["first_frac"] < PlotConfig.model_fields["dose_lethal_cover"].default
        lo, hi = PlotConfig.model_fields["dose_standoff_m"].default
        std = next(e for e in evs if e["event"] == "dose_standoff")
        assert lo - 1e-9 <= std["standoff_m"] <= hi + 1e-9
    else:
        # the predicted leaves covered fall short of plot.dose_cover_frac at 3 s: a longer dwell
        assert dose["first_frac"] < PlotConfig.model_fields["dose_cover_frac"].default
    assert dose["dwell_s"] > 3.0
    burns = [e for e in evs if e["event"] == "burn_end"]
    assert burns[-1]["dwell_s"] == dose["dwell_s"] and row["burn_s"] > 3.5
    # the dwell's aim was checked by the crop keep-out (and clear) before its gas opened
    aim = max(i for i, k in enumerate(kinds) if k == "aim" and not evs[i].get("sighting"))
    gas = next(j for j in range(aim, len(kinds)) if kinds[j] == "gas_open")
    plans = [evs[j] for j in range(aim) if kinds[j] == "keepout_plan" and evs[j]["burn"] == "dwell"]
    assert plans and plans[-1]["ok"] is True and aim < gas
    # the truth scores the whole dwell for precision: the longer dwell stays on the weed
    assert pw["precision"] is not None and pw["precision"] >= 0.95, pw
