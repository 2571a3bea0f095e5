"""Measure the torch's ground heating on the simulator's flame: the tables of
:mod:`flamectl.mission.dose_model`.

A nozzle pointing down over a flat, plant-free surface, its visible tip (the flame's true 373 K
volume, the median of 2 s of frames) ``s`` above it; the surface heated by
:meth:`~flamectl.hardware.sim.field.Field.deposit` every 0.1 s as the simulator does; after each
dwell the area at the lethal dose (30 K over the soil) and the hot area (15 K) is counted (1 cm
cells). One line per (wind, flame seed, s), then the median tables per wind class.

    python benchmarks/dose_table.py --light 0,0.6,1.0 --strong 2.5,3.5 --seeds 3,4

(The tables in dose_model.py: light winds 0 (seed 3), 0.6 (seeds 4, 5), 1.0 (seed 4); strong
2.5 (seeds 3, 4), 3.5 (seed 4); ~15 s of CPU per line.)
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence

import numpy as np

from flamectl.hardware.sim.field import Field
from flamectl.hardware.sim.flame import FlameModel, FlameSpec
from flamectl.mission.dose_model import DWELL_S, STANDOFF_M

R_DOWN = np.diag([1.0, -1.0, -1.0])
AMBIENT_K = 295.15


def measure(
    wind_mps: float, seed: int, standoffs_m: Sequence[float] = tuple(STANDOFF_M)
) -> list[dict[str, object]]:
    """The lines of one flame (wind along azimuth ``seed`` rad), one per standoff (m)."""
    fm = FlameModel(FlameSpec(), np.random.default_rng(1000 + seed))
    wv = np.array([wind_mps * np.cos(seed), wind_mps * np.sin(seed), 0.0])
    T = np.eye(4)
    T[:3, :3] = R_DOWN
    T[:3, 3] = [0.0, 0.0, 1.0]
    truths = [fm.state(T, wv, t, AMBIENT_K).truth() for t in np.arange(0.0, 2.0, 0.23)]
    reach = float(np.median([tr.center[:, 2].max() for tr in truths]))
    rows: list[dict[str, object]] = []
    for s in standoffs_m:
        f = Field.with_plants(
            np.random.default_rng(seed), [], size_m=(1.2, 1.2), origin_m=(-0.6, -0.6)
        )
        T[:3, 3] = [0.0, 0.0, reach + float(s)]
        row: dict[str, object] = {"wind": wind_mps, "seed": seed, "s": round(float(s), 3)}
        t, ti = 0.0, 0
        while ti < len(DWELL_S):
            t += 0.1
            f.deposit(fm.state(T, wv, t, AMBIENT_K), 0.1)
            if t >= DWELL_S[ti] - 1e-9:
                cell_cm2 = (f.res_m * 100) ** 2
                row[f"L{DWELL_S[ti]}"] = float((f.heat_K >= 30.0).sum()) * cell_cm2
                row[f"H{DWELL_S[ti]}"] = float((f.heat_K > 15.0).sum()) * cell_cm2
                ti += 1
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def table(rows: list[dict[str, object]], key: str) -> list[list[float]]:
    out = []
    for s in STANDOFF_M:
        mine = [r for r in rows if abs(float(r["s"]) - float(s)) < 1e-6]  # type: ignore[arg-type]
        out.append([round(float(np.median([r[f"{key}{t}"] for r in mine])), 1) for t in DWELL_S])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--light", default="0,0.6,1.0")
    ap.add_argument("--strong", default="2.5,3.5")
    ap.add_argument("--seeds", default="3,4")
    a = ap.parse_args()
    seeds = [int(v) for v in a.seeds.split(",")]
    for name, winds in (("LIGHT", a.light), ("STRONG", a.strong)):
        rows = [r for w in winds.split(",") for sd in seeds for r in measure(float(w), sd)]
        for key, what in (("L", "LETHAL"), ("H", "HOT")):
            print(f"_{what}_{name}_CM2 = {table(rows, key)}")


if __name__ == "__main__":
    main()
