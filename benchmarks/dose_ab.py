"""Physics A/B of the plot's dose on lone simulated weeds (no robot, no perception): the ``inset``
model (the extended flame's tip 4 cm past the weed's top, the inset heat footprint's dwell) vs
the ``measured`` one (:func:`flamectl.mission.plot_dose.best_standoff_m`'s tip height and dwell).

Per weed (the plot's corridor sizes: radius 4-9 cm, height 3-12 cm, a random species), the flame
as estimated is the true visible flame (median of 2 s), the nozzle over the weed's centre off by
an aim error N(0, 0.9 cm) per axis (the plots' mean offset 1.1-1.3 cm), a 1 s sighting, 12 s of
cooling, the dwell; killed: 60 % of the canopy at 30 K; precision: the dwell's 15 K heat inside
the canopy's box (the plot truth's definitions). One JSON line per weed.

    python benchmarks/dose_ab.py light 300 312
"""

from __future__ import annotations

import json
import sys

import cv2
import numpy as np
import shapely
from shapely.geometry import MultiPoint, Polygon

from flamectl.config.schema import PlotConfig
from flamectl.flame.footprint import extend_tube, heat_footprint
from flamectl.flame.tube import Tube
from flamectl.hardware.sim.field import _LEAVES, WEED_SPECIES, Field, Plant
from flamectl.hardware.sim.flame import FlameModel, FlameSpec
from flamectl.mission import plot_dose as pd
from flamectl.mission.dose_model import tip_cos

PLOT = PlotConfig.for_simulator(2, 6.0, 15)
R_DOWN = np.diag([1.0, -1.0, -1.0])
EXT = 0.25  # mission.flame_extension


def _burn(f: Field, fm: FlameModel, T: np.ndarray, w: np.ndarray, t0: float, dur: float) -> float:
    t = t0
    while t < t0 + dur - 1e-9:
        t += 0.1
        f.deposit(fm.state(T, w, t, f.ambient_K), 0.1)
    return t


def _inset_dwell(tube: Tube, reach: float, s: float, poly: Polygon) -> float:
    fp = heat_footprint(tube, R_DOWN, -(reach + s), 0.003, EXT)
    if fp.empty:
        return PLOT.dose_max_dwell_s
    hull = MultiPoint([tuple(p) for p in fp.points]).convex_hull
    c = np.asarray(hull.centroid.coords[0])
    hull = shapely.affinity.translate(hull, -c[0], -c[1])
    t = 3.0
    while t < PLOT.dose_max_dwell_s - 1e-9:
        inset = hull.buffer(-PLOT.dose_inset_m * 3.0 / t)
        if float(inset.intersection(poly).area) / poly.area >= PLOT.dose_cover_frac:
            break
        t = min(t + 0.5, PLOT.dose_max_dwell_s)
    return t


def _measured(poly: Polygon, hw: float, cos: float) -> tuple[float, float]:
    weed = pd._Weed(poly, poly.area, shapely.envelope(poly), hw)
    best = None
    for s in np.arange(PLOT.dose_standoff_m[1], PLOT.dose_standoff_m[0] - 1e-9, -0.01):
        d, _ = pd._measured_dose(PLOT, weed, np.zeros(2), float(s), cos, PLOT.dose_max_dwell_s)
        clean = d.precision >= PLOT.dose_min_precision
        ok = clean and d.cover >= PLOT.dose_lethal_cover
        key = (ok, clean, -d.dwell_s if ok else d.cover)
        if best is None or key > best[0]:
            best = (key, float(s), d.dwell_s)
    assert best is not None
    return best[1], best[2]


def run(seed: int, wind_kind: str) -> dict[str, object]:
    rng = np.random.default_rng(seed)
    sp = str(rng.choice(WEED_SPECIES))
    r, hw = float(rng.uniform(0.04, 0.09)), float(rng.uniform(0.03, 0.12))
    lo, hi = (0.3, 1.0) if wind_kind == "light" else (2.5, 4.5)
    ws, wa = float(rng.uniform(lo, hi)), float(rng.uniform(0, 2 * np.pi))
    w = np.array([ws * np.cos(wa), ws * np.sin(wa), 0.0])
    err = rng.normal(0, 0.009, 2)
    fm = FlameModel(FlameSpec(), np.random.default_rng(seed + 5000))
    plant = Plant("w", "weed", sp, 0.0, 0.0, r, hw, float(rng.uniform(0, 6.28)), _LEAVES[sp][0])
    poly = Polygon(plant.polygon())
    T0 = np.eye(4)
    T0[:3, :3] = R_DOWN
    T0[:3, 3] = [0, 0, 1.0]
    trs = [fm.state(T0, w, t, 295.15).truth() for t in np.arange(0, 2, 0.23)]
    n = min(len(t.center) for t in trs)
    CH = np.median([t.center[:n] for t in trs], axis=0)
    tube = Tube(CH, np.median([t.radius[:n] for t in trs], axis=0))
    C = CH @ R_DOWN.T
    reach = -float(C[:, 2].min())
    ext_v = float(C[:, 2].min() - (extend_tube(tube, EXT).center @ R_DOWN.T)[:, 2].min())
    s_base = ext_v - 0.04
    s_new, t_new = _measured(poly, hw, tip_cos(C))
    out: dict[str, object] = {
        "seed": seed,
        "wind": round(ws, 2),
        "sp": sp,
        "r": round(r, 3),
        "hw": round(hw, 3),
        "err_cm": round(100 * float(np.hypot(*err)), 2),
    }
    for name, s, t in (
        ("base", s_base, _inset_dwell(tube, reach, s_base, poly)),
        ("new", s_new, t_new),
    ):
        T = T0.copy()
        T[2, 3] = hw + reach + s
        # the mean flame's centre line over the weed's centre at its top, off by the aim error
        Cm = np.mean([fm.state(T, w, tt, 295.15).centers for tt in np.arange(0, 2, 0.23)], axis=0)
        k = (
            int(np.argmin(np.abs(Cm[:, 2] - hw)))
            if Cm[:, 2].min() < hw
            else int(np.argmin(Cm[:, 2]))
        )
        T[:2, 3] += -Cm[k, :2] + err
        fields = [
            Field.with_plants(
                np.random.default_rng(seed), [plant], size_m=(1.0, 1.0), origin_m=(-0.5, -0.5)
            )
            for _ in range(2)
        ]
        fk, fp = fields
        tt = _burn(fk, fm, T, w, 0.0, 1.0)  # the sighting
        fk.cool(tt + 12.0)
        _burn(fk, fm, T, w, tt + 12.0, t)  # the dwell
        _burn(fp, fm, T, w, 20.0, t)  # the dwell alone, for precision
        pts = np.round((plant.polygon() - fk.origin) / fk.res_m).astype(np.int32)
        m = np.zeros(fk.shape, np.uint8)
        cv2.fillPoly(m, [pts], 1)
        cov = float((fk.heat_K[m.astype(bool)] >= 30).mean())
        H, W = fp.shape
        XX, YY = np.meshgrid(
            fp.origin[0] + np.arange(W) * fp.res_m, fp.origin[1] + np.arange(H) * fp.res_m
        )
        x0, y0, x1, y1 = plant.bbox()
        hot = fp.heat_K > 15
        inb = (x0 <= XX) & (x1 >= XX) & (y0 <= YY) & (y1 >= YY)
        prec = float(inb[hot].mean()) if hot.any() else float("nan")
        out[name] = {
            "s": round(s, 3),
            "t": t,
            "cov": round(cov, 3),
            "kill": cov >= 0.6,
            "prec": round(prec, 3),
        }
    return out


if __name__ == "__main__":
    kind = sys.argv[1]
    for sd in range(int(sys.argv[2]), int(sys.argv[3])):
        print(json.dumps(run(sd, kind)), flush=True)
