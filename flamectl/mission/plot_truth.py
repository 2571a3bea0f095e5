"""Ground truth of a simulated plot (scoring only; the mission never reads it back).

The **lethal dose** (our definition): a canopy cell whose surface is heated ``LETHAL_EXCESS_K``
(30 K) or more above the soil by flaming, measured right after the burn (the simulator's flaming
heat cools with a 45 s time constant, so this is close to the peak). A weed is *killed* when at
least ``KILL_FRACTION`` (60 %) of its canopy area got the dose; a crop plant is *heated* when any
of its canopy area got it (``crop_hot_cm2``: that area).

Records go to the plot folder's ``truth.jsonl`` after every stop's parking burn and every weed
(one line each, fsync'd, so a resumed plot keeps the scores of the weeds treated before the stop:
a resumed simulator starts a new world whose heat map is cold); :func:`finish_truth` aggregates
them into result.json's ``truth`` block. Per-weed precision and offset are Table II's, on the
dwell's heat (:func:`flamectl.mission.truth.score_truth`'s ``dwell_*`` keys).
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from flamectl.mission.trialdir import TrialDir
from flamectl.mission.truth import score_truth

LETHAL_EXCESS_K = 30.0
KILL_FRACTION = 0.6


def _canopy_mask(poly_xy: np.ndarray, origin: np.ndarray, cell: float, shape: Any) -> np.ndarray:
    pts = np.round((np.asarray(poly_xy) - origin) / cell).astype(np.int32)
    m = np.zeros(shape[:2], dtype=np.uint8)
    cv2.fillPoly(m, [pts], 1)
    return m.astype(bool)


def crop_heat(robot: Any) -> dict[str, float]:
    """Crop id → canopy area (cm²) at the lethal dose now (only crops that have some)."""
    truth = robot.sim.truth
    heat, origin, cell = truth.heat_map()
    hot = heat >= LETHAL_EXCESS_K
    out: dict[str, float] = {}
    if not hot.any():
        return out
    for p in truth.crops():
        m = _canopy_mask(p.polygon(), origin, cell, heat.shape)
        n = int((m & hot).sum())
        if n:
            out[p.id] = round(n * cell * cell * 1e4, 1)
    return out


def weed_truth(robot: Any, td: TrialDir, w: Any) -> dict[str, Any]:
    """The treated weed's truth: which true plant, its lethal-dose coverage, Table II figures."""
    truth = robot.sim.truth
    out: dict[str, Any] = {"weed": w.id}
    tr = score_truth(robot, td) or {}
    out.update({k: tr[k] for k in tr if not k.startswith("hot_center")})
    true_id = tr.get("weed_id")
    if true_id is not None:
        plant = truth.plant(true_id)
        heat, origin, cell = truth.heat_map()
        m = _canopy_mask(plant.polygon(), origin, cell, heat.shape)
        cov = float((heat[m] >= LETHAL_EXCESS_K).mean()) if m.any() else 0.0
        out["lethal_coverage"] = round(cov, 4)
        out["killed"] = bool(plant.kind == "weed" and cov >= KILL_FRACTION)
    return out


def map_truth(robot: Any, weeds: list[Any]) -> dict[str, Any]:
    """Map weed id → the true plant nearest to it (id, kind, distance cm), odom as of now."""
    truth = robot.sim.truth
    plants = truth.plants()
    out: dict[str, Any] = {}
    if not weeds or not plants:
        return out
    xyz = np.array([[w.xy[0], w.xy[1], 0.0] for w in weeds], dtype=np.float64)
    world = truth.to_world(xyz, "odom")
    for w, p in zip(weeds, world, strict=True):
        best = min(plants, key=lambda q: float(np.hypot(q.x - p[0], q.y - p[1])))
        d = float(np.hypot(best.x - p[0], best.y - p[1]))
        out[w.id] = {"true_id": best.id, "kind": best.kind, "dist_cm": round(d * 100, 2)}
    return out


def finish_truth(robot: Any, pd: Any) -> dict[str, Any]:
    """result.json's ``truth`` block from ``truth.jsonl`` (see the module docstring)."""
    truth = robot.sim.truth
    recs = pd.truth_records()
    weeds_total = [p.id for p in truth.weeds()]
    matched: set[str] = set()
    for r in recs:
        for v in (r.get("map") or {}).values():
            if v.get("kind") == "weed" and v.get("dist_cm", 1e9) <= 8.0:
                matched.add(v["true_id"])
    killed: set[str] = set()
    crop_hot: dict[str, float] = {}
    per_weed: dict[str, dict[str, Any]] = {}
    for r in recs:
        for cid, a in (r.get("crop_hot_cm2") or {}).items():
            crop_hot[cid] = max(crop_hot.get(cid, 0.0), float(a))
        if "weed" in r:
            if r.get("killed"):
                killed.add(str(r.get("weed_id")))
            per_weed[str(r["weed"])] = {
                "true_id": r.get("weed_id"),
                "precision": r.get("dwell_precision_bbox"),
                "center_offset_cm": r.get("dwell_center_offset_cm"),
                "lethal_coverage": r.get("lethal_coverage"),
                "killed": bool(r.get("killed")),
                "localisation_error_cm": r.get("localisation_error_cm"),
            }
    # found: matched by the map at the survey, or located by a weed's close-up (the survey's
    # odom drifts from the world as the base walks; the close-up's match is fresher)
    matched |= {str(v["true_id"]) for v in per_weed.values() if v["true_id"] is not None}
    prec = [v["precision"] for v in per_weed.values() if v["precision"] is not None]
    offs = [v["center_offset_cm"] for v in per_weed.values() if v["center_offset_cm"] is not None]
    return {
        "lethal_excess_K": LETHAL_EXCESS_K,
        "kill_fraction": KILL_FRACTION,
        "weeds_total": len(weeds_total),
        "weeds_killed": len(killed & set(weeds_total)),
        "weeds_killed_ids": sorted(killed & set(weeds_total)),
        "weeds_missed": sorted(set(weeds_total) - matched),
        # world x, y (= odom at the start, for the report's map)
        "weeds_missed_xy": [
            [round(p.x, 4), round(p.y, 4)] for p in truth.weeds() if p.id not in matched
        ],
        "crop_plants_heated": len(crop_hot),
        "crop_plants_heated_ids": sorted(crop_hot),
        "crop_hot_cm2": round(sum(crop_hot.values()), 1),
        "mean_precision": round(float(np.mean(prec)), 4) if prec else None,
        "mean_center_offset_cm": round(float(np.mean(offs)), 3) if offs else None,
        "per_weed": per_weed,
    }
