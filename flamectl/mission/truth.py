"""Ground-truth scoring of a finished trial, when the robot is simulated and offers the truth.

Runs after the mission, reads only the trial folder's result and ``robot.sim.truth`` (the
simulator's :class:`flamectl.hardware.sim.world.SimTruth`), and never changes the mission's
decisions: its output goes into result.json under ``"truth"`` (extra keys):

- ``weed_id``, ``weed_kind``, ``weed_species``, ``weed_radius_m``: the true plant nearest to the
  located weed centre (``kind`` ``crop`` means a crop plant was flamed);
- ``localisation_error_cm``: located weed centre vs the true stem position, horizontally;
- ``hot_area_cm2``, ``hot_center_world``: the heated ground (more than ``excess_K`` above the
  soil) and its centroid;
- ``center_offset_cm``: true weed position ↔ true hot-spot centroid;
- ``precision_bbox``: share of the heated area inside the true weed's axis-aligned bounding box
  (world x, y), ``precision_canopy``: inside its canopy outline;
- ``coverage``: share of the canopy that got heated; ``neighbour_hot_cm2``: heated area on other
  plants;
- ``dwell_*``: the same figures for the heat added from the flaming dwell's gas opening on
  (:meth:`~flamectl.hardware.sim.world.SimTruth.heat_since`), without the parking and sighting burns'
  heat, which the keys above include.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from flamectl.mission.trialdir import TrialDir


def score_truth(robot: Any, td: TrialDir, excess_K: float = 15.0) -> dict[str, Any] | None:
    """The truth block for result.json, or None if the robot offers no truth."""
    world = getattr(robot, "sim", None)
    truth = getattr(world, "truth", None)
    if truth is None:
        return None
    res = td.result
    wc = res.get("weed_center_odom")
    if wc is None:
        return None
    w_world = truth.to_world(np.asarray([wc], dtype=np.float64), "odom")[0]
    plants = truth.plants()
    if not plants:
        return None
    weed = min(plants, key=lambda p: float(np.hypot(p.x - w_world[0], p.y - w_world[1])))
    out: dict[str, Any] = {
        "weed_id": weed.id,
        "weed_kind": weed.kind,
        "weed_species": weed.species,
        "weed_radius_m": round(weed.radius_m, 4),
        "localisation_error_cm": round(
            float(np.hypot(weed.x - w_world[0], weed.y - w_world[1])) * 100, 2
        ),
    }
    heat, origin, cell = truth.heat_map()
    out.update(_score_heat(heat, origin, cell, weed, plants, excess_K))
    t_dwell = _dwell_start(td)
    if t_dwell is not None and hasattr(truth, "heat_since"):
        dwell = _score_heat(truth.heat_since(t_dwell), origin, cell, weed, plants, excess_K)
        out.update({f"dwell_{k}": v for k, v in dwell.items()})
    return out


def _dwell_start(td: TrialDir) -> float | None:
    """Time (s) the gas opened for the flaming dwell: the first ``gas_open`` after the last
    ``aim`` event that is not a sighting (None if the trial did not get there)."""
    evs = list(getattr(td.events, "records", []))
    last_aim = None
    for i, e in enumerate(evs):
        if e.get("event") == "aim" and not e.get("sighting"):
            last_aim = i
    if last_aim is None:
        return None
    for e in evs[last_aim:]:
        if e.get("event") == "gas_open":
            return float(e["t"])
    return None


def _score_heat(
    heat: np.ndarray, origin: np.ndarray, cell: float, weed: Any, plants: list[Any], excess_K: float
) -> dict[str, Any]:
    """Hot area, centroid and its offset from the weed, precision and coverage of a heat map."""
    out: dict[str, Any] = {}
    hot = heat > excess_K
    n_hot = int(hot.sum())
    out["hot_area_cm2"] = round(n_hot * cell * cell * 1e4, 1)
    if n_hot == 0:
        return out
    rows, cols = np.nonzero(hot)
    X = origin[0] + cols * cell
    Y = origin[1] + rows * cell
    cx, cy = float(X.mean()), float(Y.mean())
    out["hot_center_world"] = [round(cx, 4), round(cy, 4)]
    out["center_offset_cm"] = round(float(np.hypot(cx - weed.x, cy - weed.y)) * 100, 2)
    x0, y0, x1, y1 = weed.bbox()
    in_box = (x0 <= X) & (x1 >= X) & (y0 <= Y) & (y1 >= Y)
    out["precision_bbox"] = round(float(in_box.mean()), 4)
    # canopy outline rasterised on the heat grid
    canopy = _polygon_mask(weed.polygon(), origin, cell, heat.shape)
    out["precision_canopy"] = round(float(canopy[hot].mean()), 4)
    out["coverage"] = round(float(hot[canopy].mean()) if canopy.any() else 0.0, 4)
    others = np.zeros(heat.shape, dtype=bool)
    for p in plants:
        if p is not weed and abs(p.x - cx) < 0.5 and abs(p.y - cy) < 0.5:
            others |= _polygon_mask(p.polygon(), origin, cell, heat.shape)
    out["neighbour_hot_cm2"] = round(float((hot & others).sum()) * cell * cell * 1e4, 1)
    return out


def _polygon_mask(
    poly_xy: np.ndarray, origin: np.ndarray, cell: float, shape: tuple[int, ...]
) -> np.ndarray:
    pts = np.round((np.asarray(poly_xy) - origin) / cell).astype(np.int32)
    m = np.zeros(shape[:2], dtype=np.uint8)
    cv2.fillPoly(m, [pts], 1)
    return m.astype(bool)
