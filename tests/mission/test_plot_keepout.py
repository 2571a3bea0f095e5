"""A weed planted 5 cm (canopy edge to canopy edge) from a crop plant, on a hand-placed plot: it
is skipped ``too close to crop`` or flamed with the flame turned away — never with the crop heated
(issue 14's acceptance test). On this plot the default aim (nozzle down, footprint centred on the
weed) comes 4.8 cm from the crop, short of the 5 cm margin plus the flame's spread: before the
turned-away search (:mod:`flamectl.mission.plot_aim`) the weed was skipped; now its flame is moved
off the crop, the weed killed and the crop left unheated (in truth)."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest

from flamectl.config.loader import load_config
from flamectl.config.schema import PlotConfig
from flamectl.hardware.sim.plot_field import plot_plants
from flamectl.mission.plot import TOO_CLOSE, run_plot
from flamectl.mission.plot_truth import LETHAL_EXCESS_K

pytestmark = pytest.mark.slow

SEED = 5


def _crops(pc: PlotConfig) -> list:
    # the world's field generator is the first of its seed's ten streams (SimWorld); the crops
    # are drawn before any weed, so they stand where they will in the run
    rng = np.random.default_rng(np.random.SeedSequence(SEED).spawn(10)[0])
    return [p for p in plot_plants(rng, pc) if p.kind == "crop"]


@pytest.fixture(scope="module")
def plot_5cm(tmp_path_factory: pytest.TempPathFactory) -> Any:
    base = PlotConfig.for_simulator(2, 1.6, 0)
    crops = sorted(_crops(base.model_copy(update={"sim_weed_xyr": ()})), key=lambda p: p.x)
    row0 = [c for c in crops if c.y < 0]
    crop = row0[len(row0) // 2]
    r_w = 0.045
    # into the corridor (+y), 5 cm of soil between the canopies
    d = crop.radius_m + 0.05 + r_w
    weed = (crop.x, crop.y + d, r_w)
    others = [c for c in crops if c is not crop]
    assert min(np.hypot(c.x - weed[0], c.y - weed[1]) - c.radius_m - r_w for c in others) > 0.05
    pc = base.model_copy(update={"sim_weed_xyr": (weed,)})
    config = load_config(None)
    # the default person check: its cam0 corner false stop was the lit flame's edge (issue 14)
    config = config.model_copy(
        update={
            "sim": config.sim.model_copy(update={"seed": SEED}),
            "plot": pc,
        }
    )
    return run_plot(config, plot=pc, out=tmp_path_factory.mktemp("plot5cm"))


def test_a_weed_5cm_from_a_crop_is_skipped_or_flamed_away_never_heating_it(plot_5cm: Any) -> None:
    res = plot_5cm
    r = res.result
    assert r["status"] == "ok"
    assert r["weeds_detected"] >= 1
    truth = r["truth"]
    # never with the crop heated: no crop canopy at the lethal dose, the flame's neighbour crop
    # included
    assert truth["crop_plants_heated"] == 0, truth["crop_plants_heated_ids"]
    assert truth["lethal_excess_K"] == LETHAL_EXCESS_K
    row = next(w for w in r["weeds"])
    if row["outcome"] == "skipped":
        assert row["reason"] == TOO_CLOSE or row["reason"].startswith(TOO_CLOSE)
    else:
        assert row["outcome"] == "treated"
    # every burn of the plot was checked against the crops first (sighting and dwell)
    for f in res.root.glob("weed-*"):
        evs = [json.loads(ln) for ln in (f / "events.jsonl").read_text().splitlines() if ln]
        kinds = [e["event"] for e in evs]
        if "gas_open" in kinds:
            assert "keepout" in kinds[: kinds.index("gas_open")]


def _events(folder: Any) -> list[dict[str, Any]]:
    return [json.loads(ln) for ln in (folder / "events.jsonl").read_text().splitlines() if ln]


def test_the_flame_is_turned_away_where_the_default_aim_would_touch_the_crop(
    plot_5cm: Any,
) -> None:
    r = plot_5cm.result
    row = r["weeds"][0]
    assert row["outcome"] == "treated", row  # not skipped: the turned-away aim clears the crop
    evs = _events(plot_5cm.root / row["folder"])
    kinds = [e["event"] for e in evs]
    # the default aim, first: it would come closer to the crop than the margin and the spread
    first = next(e for e in evs if e["event"] == "keepout")
    assert first["ok"] is False and first["tilt_deg"] == 0.0 and "shift_m" not in first
    assert first["gap_m"] < first["required_m"]
    # the plan each burn used cleared the crop, and was chosen before its gas opened
    opens = [i for i, k in enumerate(kinds) if k == "gas_open"]
    plans = [i for i, k in enumerate(kinds) if k == "keepout_plan"]
    assert len(opens) >= 2 and len(plans) >= 2
    for i in opens[:2]:
        chosen = [evs[j] for j in plans if j < i][-1]
        assert chosen["ok"] is True and chosen["gap_m"] >= chosen["required_m"]
        # turned away: the footprint moved off the crop, or the torch tilted
        assert "shift_m" in chosen or chosen["tilt_deg"] > 0, chosen
    # truth: the weed got the lethal dose on most of its canopy, no crop any of it
    pw = r["truth"]["per_weed"][row["weed"]]
    assert pw["killed"] is True, pw
    assert r["truth"]["crop_plants_heated"] == 0
    assert r["truth"]["crop_hot_cm2"] == 0
