"""A hand-placed plot with a weed whose canopy touches a crop's: the crop keep-out predicted
before the walk (:mod:`flamectl.mission.plot_keepout_plan`) skips it ``too close to crop``: it
gets no walk, no close-up and no burn of its own, the plot reports it skipped with that reason,
and the corridor weed of the same plot is flamed as before. (On main the weed was walked to and
skipped at its close-up: seed 0 light's w04, 17.4 s of its plot's 399.5 s.)"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flamectl.config.loader import load_config
from flamectl.config.schema import PlotConfig
from flamectl.hardware.sim.plot_field import plot_plants
from flamectl.mission.plot import TOO_CLOSE, run_plot

pytestmark = pytest.mark.slow

SEED = 5


def _events(path: Path) -> list[dict[str, Any]]:
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()]


@pytest.fixture(scope="module")
def plot_touching(tmp_path_factory: pytest.TempPathFactory) -> Any:
    base = PlotConfig.for_simulator(2, 1.6, 0)
    rng = np.random.default_rng(np.random.SeedSequence(SEED).spawn(10)[0])  # the world's field
    crops = sorted(
        (
            p
            for p in plot_plants(rng, base.model_copy(update={"sim_weed_xyr": ()}))
            if p.kind == "crop"
        ),
        key=lambda p: p.x,
    )
    row0 = [c for c in crops if c.y < 0]
    crop = row0[len(row0) // 2]
    r_w = 0.045
    touching = (crop.x, crop.y + crop.radius_m + r_w, r_w)  # canopy edge on canopy edge
    corridor = (crop.x + 0.5, 0.25, 0.045)
    pc = base.model_copy(update={"sim_weed_xyr": (touching, corridor)})
    config = load_config(None)
    config = config.model_copy(
        update={"sim": config.sim.model_copy(update={"seed": SEED}), "plot": pc}
    )
    return run_plot(config, plot=pc, out=tmp_path_factory.mktemp("plottouch")), touching


def test_a_weed_touching_a_crop_is_skipped_before_the_walk(plot_touching: Any) -> None:
    res, touching = plot_touching
    r = res.result
    assert r["status"] == "ok", r
    head = json.loads((res.root / "plot.json").read_text())
    weeds = {w["id"]: w for w in head["map"]["weeds"]}
    near = min(weeds, key=lambda k: np.hypot(*(np.asarray(weeds[k]["xy"]) - touching[:2])))
    assert r["weeds_skipped"].get(near) == TOO_CLOSE, r["weeds_skipped"]
    ev = _events(res.root / "events.jsonl")
    end = next(e for e in ev if e["event"] == "weed_end" and e["weed"] == near)
    assert end["judged"] == "before the walk" and end["gap_m"] < end["required_m"]
    assert not any(e["event"] == "dwell_start" and e["weed"] == near for e in ev)
    # no unit of its own: no walk, no close-up, no burn for it
    assert not (res.root / f"weed-{near}").exists()
    unit = _events(res.root / end["folder"] / "events.jsonl")
    assert not any(e["event"] in ("gas_open", "base_arrived") for e in unit)
    assert any(e["event"] == "keepout_predicted" and e["weed"] == near for e in unit)
    # the corridor weed: flamed, and no crop heated
    assert r["weeds_treated"] == 1, r
    assert r["truth"]["crop_plants_heated"] == 0
