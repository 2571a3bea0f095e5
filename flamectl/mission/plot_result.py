"""result.json of a plot folder, computed from what the folder holds (every run of it, resumed or
not): the plot's ``events.jsonl`` (weeds' outcomes, the never-twice ``dwell_start``) and each
sub-folder's events (gas open time, the base's arrivals).

Fields: ``status`` (``ok`` | ``stopped``), ``reason``, ``weeds_detected`` (the map), ``weeds_treated``
(ids whose dwell started; a dwell cut short by a stop counts: it is never repeated),
``weeds_skipped`` / ``weeds_failed`` (id → reason), ``weeds_pending`` (not reached yet),
``crops_damaged`` (map crops a verified hot spot centre fell on: the mission's own check),
``time_s`` (mission clock, every run summed), ``time_per_weed_s`` (``time_s / weeds_treated``),
``gas_open_s``, ``propane_g`` (``gas_open_s × plot.burner_flow_g_s``), ``walk_m`` (the base's
path through every arrival), ``stops``, ``weeds`` (one row per weed), ``runs``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from flamectl.config.schema import PlotConfig
from flamectl.io.atomic import read_jsonl
from flamectl.mission.plot_log import PlotDir, read_plot_events


def _runs(events: list[dict[str, Any]]) -> list[list[dict[str, Any]]]:
    runs: list[list[dict[str, Any]]] = []
    for e in events:
        if e.get("event") in ("plot_start", "resumed") or not runs:
            runs.append([])
        runs[-1].append(e)
    return runs


def _unit_events(root: Path) -> list[tuple[str, list[dict[str, Any]]]]:
    """(folder name, events) of every sub-folder, in the order they were started."""
    out = []
    for d in sorted(p for p in root.iterdir() if p.is_dir() and (p / "events.jsonl").exists()):
        evs = read_jsonl(d / "events.jsonl")
        if evs:
            out.append((d.name, evs))
    out.sort(key=lambda x: float(x[1][0].get("wall", 0.0)))
    return out


def gas_open_s(evs: list[dict[str, Any]]) -> float:
    """Seconds between each gas_open and the next gas_closed (or the folder's last event)."""
    total, t_open = 0.0, None
    for e in evs:
        if e.get("event") == "gas_open" and t_open is None:
            t_open = float(e["t"])
        elif e.get("event") == "gas_closed" and t_open is not None:
            total += float(e["t"]) - t_open
            t_open = None
    if t_open is not None:
        total += float(evs[-1]["t"]) - t_open
    return total


def plot_result(pd: PlotDir, plot: PlotConfig, stop_reason: str | None) -> dict[str, Any]:
    events = read_plot_events(pd.root)
    head = pd.header
    weeds_map = [w["id"] for w in (head.get("map") or {}).get("weeds", [])]
    crops_map = (head.get("map") or {}).get("crops", [])
    stops = (head.get("plan") or {}).get("stops", [])
    stop_of = {w: s["index"] for s in stops for w in s["weeds"]}
    dwelled: dict[str, dict[str, Any]] = {}
    ended: dict[str, dict[str, Any]] = {}
    for e in events:
        if e.get("event") == "dwell_start":
            dwelled.setdefault(str(e["weed"]), e)
        elif e.get("event") == "weed_end":
            ended[str(e["weed"])] = e
    skipped: dict[str, Any] = {}
    failed: dict[str, Any] = {}
    for w, e in ended.items():
        if w in dwelled:
            continue
        (skipped if e.get("outcome") == "skipped" else failed)[w] = e.get("reason")
    time_s = 0.0
    for run in _runs(events):
        if len(run) >= 2:
            time_s += float(run[-1]["t"]) - float(run[0]["t"])
    units = _unit_events(pd.root)
    gas = sum(gas_open_s(evs) for _, evs in units)
    walk = _walk_m(events, units)
    damaged = _crops_damaged(ended, crops_map)
    rows = [_weed_row(w, stop_of, ended, dwelled) for w in weeds_map]
    n_treated = len(dwelled)
    prec = [r["precision"] for r in rows if r["precision"] is not None]
    offs = [r["center_offset_cm"] for r in rows if r["center_offset_cm"] is not None]
    return {
        "status": "ok" if stop_reason is None else "stopped",
        "reason": stop_reason,
        "weeds_detected": len(weeds_map),
        "weeds_treated": n_treated,
        "weeds_skipped": skipped,
        "weeds_failed": failed,
        "weeds_pending": [r["weed"] for r in rows if r["outcome"] == "pending"],
        "crops_damaged": len(damaged),
        "time_s": round(time_s, 2),
        "time_per_weed_s": round(time_s / n_treated, 2) if n_treated else None,
        "gas_open_s": round(gas, 2),
        "propane_g": round(gas * plot.burner_flow_g_s, 2),
        "walk_m": round(walk, 2),
        "stops": len(stops),
        "mean_precision": round(float(np.mean(prec)), 4) if prec else None,
        "mean_center_offset_cm": round(float(np.mean(offs)), 3) if offs else None,
        "runs": len(_runs(events)),
        "weeds": rows,
    }


def _walk_m(events: list[dict[str, Any]], units: list[tuple[str, list[dict[str, Any]]]]) -> float:
    """The base's path: from the start of each run through every arrival in that run's folders."""
    walk = 0.0
    run_walls = [float(r[0].get("wall", 0.0)) for r in _runs(events)]
    last: np.ndarray | None = None
    run_k = -1
    for _, evs in units:
        k = int(np.searchsorted(run_walls, float(evs[0].get("wall", 0.0)), side="right")) - 1
        if k != run_k:
            run_k, last = k, np.zeros(2)
        for e in evs:
            if e.get("event") == "base_arrived" and isinstance(e.get("pose"), dict):
                p = np.array([float(e["pose"]["x"]), float(e["pose"]["y"])])
                if last is not None:
                    walk += float(np.linalg.norm(p - last))
                last = p
    return walk


def _crops_damaged(ended: dict[str, dict[str, Any]], crops_map: list[dict[str, Any]]) -> set[Any]:
    """Map crops a verified hot spot centre fell on."""
    damaged = set()
    for e in ended.values():
        h = e.get("hotspot_center_odom")
        if h is None:
            continue
        for c in crops_map:
            if np.hypot(h[0] - c["xy"][0], h[1] - c["xy"][1]) <= c["radius_m"]:
                damaged.add(c["id"])
    return damaged


def _weed_row(
    w: str,
    stop_of: dict[str, Any],
    ended: dict[str, dict[str, Any]],
    dwelled: dict[str, dict[str, Any]],
) -> dict[str, Any]:
    """One row of ``weeds``: the weed's stop, outcome and measurements."""
    e = ended.get(w, {})
    if w in dwelled:
        outcome = "treated" if e.get("outcome") == "ok" else "interrupted"
    else:
        outcome = e.get("outcome") or "pending"
    return {
        "weed": w,
        "stop": stop_of.get(w),
        "outcome": outcome,
        "reason": e.get("reason") if outcome not in ("treated",) else None,
        "precision": e.get("precision"),
        "center_offset_cm": e.get("center_offset_cm"),
        "burn_s": e.get("burn_s"),
        "folder": e.get("folder") or dwelled.get(w, {}).get("folder"),
    }
