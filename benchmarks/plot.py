"""run-plot on the simulator: time, stops, walk and gas per weed; planning time for 200 weeds.

Usage: ``python benchmarks/plot.py [--seeds 0,1,2] [--wind light|strong] [--weeds N] [--rows R]
[--length M] [--out DIR] [--plan-only] [--stages] [--profile] [--from PLOTDIR...]``

For each seed it treats the default plot (2 rows × 6 m, 15 weeds; several minutes of CPU each) and
prints one line: weeds detected/treated, time per weed (mission clock, survey and walking
included), stops per weed, walk per weed, gas and propane per weed, and the simulator's truth
(weeds killed, crop plants heated, mean precision and offset), then where the time per weed went
(survey, walking, the stops' flame estimates, the weeds' stages); ``--stages`` adds the time
per weed of every stage (from one ``stage`` event to the next). ``--profile`` measures the time on
the simulator's clock by phase (survey, walking, parking burn, close-up, sighting, dwell,
verification, ...) and activity (ignition trial, confirmed flame, arm moves, walking, frame
waits; :mod:`plot_profile`), prints it per weed and keeps it beside the plot folder
(``PLOTDIR.profile.json``, printed again by ``--from``). ``--from`` only reads finished
plot folders; ``--config`` runs with another config. The planning benchmark (set cover + tour for a 200-weed, 2 × 30 m plot) always runs and
must stay under 1 s wall.
"""

from __future__ import annotations

import argparse
import itertools
import json
import re
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from flamectl.config.loader import load_config  # noqa: E402
from flamectl.config.schema import PlotConfig  # noqa: E402
from flamectl.hardware.sim.plot_field import plot_plants  # noqa: E402
from flamectl.mission.plot_plan import Reach, plan_stops  # noqa: E402

sys.path.insert(0, str(REPO / "benchmarks"))
from plot_profile import TimeProfile, profile_lines  # noqa: E402


def planning_s(n: int = 200, seed: int = 1) -> tuple[float, int]:
    pc = PlotConfig.for_simulator(2, 30.0, n)
    plants = plot_plants(np.random.default_rng(seed), pc)
    weeds = {p.id: np.array([p.x, p.y]) for p in plants if p.kind == "weed"}
    obst = [(np.array([p.x, p.y]), p.radius_m) for p in plants]
    t = time.perf_counter()
    stops, _ = plan_stops(weeds, obst, pc.rows, Reach((0.3, 0.0)), (0.0, 0.0, 0.0))
    return time.perf_counter() - t, len(stops)


def _events(path: Path) -> list[dict[str, Any]]:
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()]


def split(root: Path) -> dict[str, float]:
    """Where the plot's mission time went (s): the survey, walking (a walk stage to its arrival,
    the stow before it included), the stops' flame estimates and the weeds' stages (less their
    walking), from the plot folder's event logs."""
    out = {"survey": 0.0, "walking": 0.0, "estimate": 0.0, "weeds": 0.0}
    for f in sorted(root.glob("*/events.jsonl")):
        ev = _events(f)
        if not ev:
            continue
        walk = sum(
            b["t"] - a["t"]
            for a, b in itertools.pairwise(ev)
            if a["event"] == "stage" and str(a.get("detail", "")).startswith("walking")
        )
        total = ev[-1]["t"] - ev[0]["t"]
        kind = f.parent.name.split("-")[0]
        key = {"survey": "survey", "stop": "estimate", "weed": "weeds"}.get(kind)
        if key is None:
            continue
        if key == "survey":
            out["survey"] += total  # its walking is the survey
        else:
            out["walking"] += walk
            out[key] += total - walk
    return out


def _stage_key(kind: str, e: dict[str, Any]) -> str:
    d = re.sub(r"[\d.]+ (m|s)\b|\d+ pairs", "", str(e.get("detail", "")))
    d = re.sub(r"stop \d+", "stop", d)
    return f"{kind} {e.get('name')}: {' '.join(d.split())}"


def stages(root: Path) -> dict[str, float]:
    """Mission time (s) per stage (``unit-kind name: detail``, numbers dropped) over the plot's
    units: from each ``stage`` event to the next (the unit's last event ends the last one)."""
    out: dict[str, float] = {}
    for f in sorted(root.glob("*/events.jsonl")):
        ev = _events(f)
        kind = f.parent.name.split("-")[0]
        if not ev:
            continue
        if kind == "survey":
            out["survey"] = out.get("survey", 0.0) + ev[-1]["t"] - ev[0]["t"]
            continue
        st = [e for e in ev if e["event"] == "stage"] + [ev[-1]]
        for a, b in itertools.pairwise(st):
            k = _stage_key(kind, a)
            out[k] = out.get(k, 0.0) + b["t"] - a["t"]
    return out


def stage_lines(root: Path, r: dict[str, Any]) -> list[str]:
    n = max(int(r.get("weeds_treated") or 0), 1)
    return [f"            {k:<44} {v / n:5.2f} s/weed" for k, v in sorted(stages(root).items())]


def split_line(root: Path, r: dict[str, Any]) -> str:
    n = max(int(r.get("weeds_treated") or 0), 1)
    sp = split(root)
    return "            per weed: " + "  ".join(f"{k} {v / n:5.1f} s" for k, v in sp.items())


def line(name: str, r: dict[str, Any]) -> str:
    n = max(int(r.get("weeds_treated") or 0), 1)
    tr = r.get("truth") or {}
    mp, mo = tr.get("mean_precision"), tr.get("mean_center_offset_cm")
    return (
        f"{name:>10}  {r.get('weeds_detected', 0):>3} det {r.get('weeds_treated', 0):>3} trt"
        f"  {r.get('time_per_weed_s') or float('nan'):6.1f} s/weed"
        f"  {(r.get('stops') or 0) / n:4.2f} stops/weed  {(r.get('walk_m') or 0) / n:5.2f} m/weed"
        f"  {(r.get('gas_open_s') or 0) / n:5.2f} s gas/weed {(r.get('propane_g') or 0) / n:5.2f} g/weed"
        f"  killed {tr.get('weeds_killed', '?')}/{tr.get('weeds_total', '?')}"
        f"  crops heated {tr.get('crop_plants_heated', '?')}"
        f"  precision {'—' if mp is None else f'{100 * mp:.1f}%'}"
        f"  offset {'—' if mo is None else f'{mo:.2f} cm'}  [{r.get('status')}]"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--wind", choices=["light", "strong"], default="light")
    ap.add_argument("--weeds", type=int, default=15)
    ap.add_argument("--rows", type=int, default=2)
    ap.add_argument("--length", type=float, default=6.0)
    ap.add_argument("--out", default="plots-bench")
    ap.add_argument("--plan-only", action="store_true")
    ap.add_argument("--from", dest="read", nargs="*", default=None)
    ap.add_argument("--stages", action="store_true", help="time per weed of every stage too")
    ap.add_argument("--profile", action="store_true", help="time by phase and activity")
    ap.add_argument("--config", default=None, help="a config file (default: configs/default.yaml)")
    a = ap.parse_args()
    dt, n_stops = planning_s()
    print(f"planning a 200-weed plot: {dt:.3f} s wall, {n_stops} stops (limit 1 s)")
    ok = dt < 1.0
    if a.plan_only:
        return 0 if ok else 1
    if a.read is not None:
        for p in a.read:
            r = json.loads((Path(p) / "result.json").read_text())
            print(line(Path(p).name, r))
            print(split_line(Path(p), r))
            if a.stages:
                print("\n".join(stage_lines(Path(p), r)))
            prof = Path(p).with_name(Path(p).name + ".profile.json")
            if prof.exists():
                rec = json.loads(prof.read_text())
                print("\n".join(profile_lines(rec, int(r.get("weeds_treated") or 0))))
        return 0 if ok else 1
    from flamectl.hardware.registry import open_robot
    from flamectl.mission.plot import PlotStopped, run_plot
    from flamectl.mission.runner import apply_overrides

    for s in (int(x) for x in a.seeds.split(",")):
        cfg = apply_overrides(load_config(a.config), seed=s, wind=a.wind)
        pc = PlotConfig.for_simulator(a.rows, a.length, a.weeds)
        tp = TimeProfile() if a.profile else None

        def opener(c: Any, seed: int, tp: TimeProfile | None = tp) -> Any:
            robot = open_robot(c, seed=seed)
            return robot if tp is None else tp.attach(robot)

        status = tp.status if tp is not None else None
        try:
            res = run_plot(cfg, plot=pc, out=Path(a.out), on_status=status, open_robot=opener)
            r, root = res.result, res.root
        except PlotStopped as err:
            root = Path(str(err.root))
            r = json.loads((root / "result.json").read_text())
        print(line(f"seed {s}", r), flush=True)
        print(split_line(root, r), flush=True)
        if a.stages:
            print("\n".join(stage_lines(root, r)), flush=True)
        if tp is not None:
            tp.save(root.with_name(root.name + ".profile.json"))
            n = int(r.get("weeds_treated") or 0)
            print("\n".join(profile_lines(tp.to_record(), n)), flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
