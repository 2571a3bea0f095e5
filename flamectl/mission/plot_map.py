"""The plot's weed map: every plant the survey located, merged across views by position, told
crop from weed by row membership (near a row line of ``plot.rows``), size (the nearest view's, or
the views' median if larger) and height, in odom.

A survey view looks from 1–1.8 m: the detector's opening (``open_px``) erases a grass's blades
that thin at that range, and its box shrinks to the dense centre (a 6 cm grass measured 2.5 cm in
eight views). So the map's size floor for a weed is ``plot.survey_min_radius_m``, below the
trial's ``min_target_radius_m``: the close-up, three times nearer, measures the weed it flames.

Records are plain JSON (``plot.json``'s ``map``) so that ``--resume`` rebuilds the same map without
surveying again; :func:`as_location` turns a map plant back into the
:class:`~.localize.PlantLocation` the stages take.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from shapely.geometry import LineString, Point, Polygon

from flamectl.config.schema import MissionConfig, PlotConfig
from flamectl.mission.detect import Detection
from flamectl.mission.keepout import Canopy
from flamectl.mission.localize import PlantLocation

Array = NDArray[np.float64]

MERGE_M = 0.06  # detections of one plant from several views lie this close


@dataclass(frozen=True)
class MapPlant:
    """One plant of the map: ``id``, ``kind`` (``weed``, ``crop``, ``other``: a plant that is no
    flaming target and not in a row), odom centre ``xy`` and top ``top_z`` (m), canopy radius,
    how many views saw it."""

    id: str
    kind: str
    xy: tuple[float, float]
    top_z: float
    radius_m: float
    views: int

    def to_record(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "kind": self.kind,
            "xy": [round(self.xy[0], 4), round(self.xy[1], 4)],
            "top_z": round(self.top_z, 4),
            "radius_m": round(self.radius_m, 4),
            "views": self.views,
        }

    @classmethod
    def from_record(cls, r: dict[str, Any]) -> MapPlant:
        return cls(
            str(r["id"]),
            str(r["kind"]),
            (float(r["xy"][0]), float(r["xy"][1])),
            float(r["top_z"]),
            float(r["radius_m"]),
            int(r.get("views", 1)),
        )


@dataclass(frozen=True)
class PlotMap:
    """The plants of the plot and the ground height (odom z, m)."""

    plants: tuple[MapPlant, ...]
    ground_z: float

    @property
    def weeds(self) -> list[MapPlant]:
        return [p for p in self.plants if p.kind == "weed"]

    @property
    def crops(self) -> list[MapPlant]:
        return [p for p in self.plants if p.kind == "crop"]

    def weed(self, weed_id: str) -> MapPlant:
        return next(p for p in self.plants if p.id == weed_id)

    def canopies(self) -> list[Canopy]:
        return [Canopy(p.xy, p.radius_m, p.top_z) for p in self.crops]

    def to_record(self) -> dict[str, Any]:
        return {
            "ground_z": round(self.ground_z, 4),
            "weeds": [p.to_record() for p in self.weeds],
            "crops": [p.to_record() for p in self.crops],
            "others": [p.to_record() for p in self.plants if p.kind == "other"],
        }

    @classmethod
    def from_record(cls, r: dict[str, Any]) -> PlotMap:
        recs = [*r.get("weeds", []), *r.get("crops", []), *r.get("others", [])]
        return cls(tuple(MapPlant.from_record(x) for x in recs), float(r.get("ground_z", 0.0)))


def merge_views(
    located: Sequence[PlantLocation],
    ground_z: float,
    plot: PlotConfig,
    mission: MissionConfig,
) -> PlotMap:
    """One map from the plants of every survey view (see the module docstring)."""
    groups: list[list[PlantLocation]] = []
    centres: list[Array] = []
    for p in located:
        xy = np.asarray(p.center_odom[:2], dtype=np.float64)
        merge = max(MERGE_M, 0.6 * p.radius_m)
        k = next(
            (i for i, c in enumerate(centres) if float(np.linalg.norm(c - xy)) < merge),
            None,
        )
        if k is None:
            groups.append([p])
            centres.append(xy)
        else:
            groups[k].append(p)
            centres[k] = np.mean([q.center_odom[:2] for q in groups[k]], axis=0)
    boundary = Polygon(plot.boundary)
    rows = [LineString(r) for r in plot.rows]
    out: list[MapPlant] = []
    for g, c in zip(groups, centres, strict=True):
        top = float(np.median([q.center_odom[2] for q in g]))
        # the size from the nearest view: it resolves the plant best (a far view's box of a thin
        # grass misses its blades: a 4.5 cm grass measured 2.0 cm at 1.4 m, 3.0 cm at 1.1 m)
        nearest = min(g, key=lambda q: q.depth_m)
        radius = max(float(np.median([q.radius_m for q in g])), float(nearest.radius_m))
        h = top - ground_z
        pt = Point(float(c[0]), float(c[1]))
        if not boundary.covers(pt):
            continue
        in_row = any(r.distance(pt) <= plot.row_halfwidth_m for r in rows)
        small = radius <= plot.weed_max_radius_m and h <= plot.weed_max_height_m
        if in_row and not small:
            kind = "crop"
        elif h > mission.max_target_height_m or radius < plot.survey_min_radius_m:
            kind = "crop" if in_row else "other"
        else:
            kind = "weed"
        out.append(MapPlant("", kind, (float(c[0]), float(c[1])), top, radius, len(g)))
    out += infer_row_gaps(out, plot)
    out.sort(key=lambda p: (p.kind, round(p.xy[0], 2), p.xy[1]))
    named: list[MapPlant] = []
    counts: dict[str, int] = {}
    for mp in out:
        n = counts.get(mp.kind, 0)
        counts[mp.kind] = n + 1
        prefix = {"weed": "w", "crop": "c", "other": "o"}[mp.kind]
        named.append(MapPlant(f"{prefix}{n:02d}", mp.kind, mp.xy, mp.top_z, mp.radius_m, mp.views))
    return PlotMap(tuple(named), ground_z)


def infer_row_gaps(plants: Sequence[MapPlant], plot: PlotConfig) -> list[MapPlant]:
    """Crops the survey did not see (at a view's border, behind the torch) where the row's
    regular spacing says one stands: between two mapped crops of a row further apart than 1.5
    spacings, and beyond the first and last toward the row's ends. Each is as large and as tall
    as the row's largest mapped crop (``views`` 0: inferred), for the keep-out only.

    The spacing is ``plot.crop_spacing_m``, else the smallest gap between the mapped crops."""
    out: list[MapPlant] = []
    for a, b in plot.rows:
        A, B = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        L = float(np.linalg.norm(B - A))
        if L < 1e-6:
            continue
        d = (B - A) / L
        line = LineString([a, b])
        mine = [
            p
            for p in plants
            if p.kind == "crop" and line.distance(Point(p.xy)) <= plot.row_halfwidth_m
        ]
        if len(mine) < 2:
            continue
        s = np.sort([float(np.dot(np.asarray(p.xy) - A, d)) for p in mine])
        gaps = np.diff(s)
        wide = gaps[gaps >= 0.15]  # (two detections of one plant are closer)
        if plot.crop_spacing_m is None and wide.size == 0:
            continue
        # every gap a whole multiple of the smallest (a missing plant), as :func:`in_rows` reads
        spacing = plot.crop_spacing_m or float(wide.min())
        r = max(p.radius_m for p in mine)
        top = max(p.top_z for p in mine)
        where: list[float] = []
        for s0, g in zip(s[:-1], gaps, strict=True):
            k = round(g / spacing) - 1
            if g > 1.5 * spacing and k >= 1:
                where += [s0 + g * (j + 1) / (k + 1) for j in range(k)]
        t = s[0] - spacing
        while t >= -0.5 * spacing:
            where.append(t)
            t -= spacing
        t = s[-1] + spacing
        while t <= L + 0.5 * spacing:
            where.append(t)
            t += spacing
        seen = [
            p for p in plants if p.kind != "crop" and line.distance(Point(p.xy)) <= r + p.radius_m
        ]
        for t in where:
            t_ok = _clear_of_seen(A, d, t, r, seen, 0.5 * spacing)
            if t_ok is None:
                continue
            xy = A + t_ok * d
            out.append(MapPlant("", "crop", (float(xy[0]), float(xy[1])), top, r, 0))
    return out


def _clear_of_seen(
    A: Array, d: Array, t: float, r: float, seen: Sequence[MapPlant], max_move_m: float
) -> float | None:
    """Where along the row (arc length from ``A``, m) an inferred crop of radius ``r`` at ``t``
    can stand without covering a plant the survey saw there: none if a seen plant's centre lies
    inside its canopy (the survey saw that spot, and a weed, not a crop); else moved along the row
    away from the seen canopies it overlaps until it only touches them (a crop there stands beside
    them, the nearest it can), none if that moves it more than ``max_move_m``."""
    t0 = t
    for _ in range(4):
        xy = A + t * d
        hit = None
        for p in seen:
            q = np.asarray(p.xy, dtype=np.float64)
            dist = float(np.linalg.norm(q - xy))
            if dist < r:
                return None
            if dist < r + p.radius_m - 1e-9:
                hit = (p, q)
                break
        if hit is None:
            return t
        p, q = hit
        # along the row, away from the seen plant, to where the two canopies touch
        along = float(np.dot(q - A, d))
        off = float(np.linalg.norm((q - A) - along * d))
        reach = float(np.sqrt(max((r + p.radius_m) ** 2 - off**2, 0.0)))
        t = along - reach if t <= along else along + reach
        if abs(t - t0) > max_move_m:
            return None
    return None


def as_location(p: MapPlant, pad_m: float = 0.0) -> PlantLocation:
    """A map plant as the stages take it (a box-less detection; ``pad_m`` added to the radius)."""
    r = p.radius_m + pad_m
    a = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    fp = np.column_stack([p.xy[0] + r * np.cos(a), p.xy[1] + r * np.sin(a)])
    return PlantLocation(
        Detection((0.0, 0.0, 1.0, 1.0), 1.0, p.kind),
        np.array([p.xy[0], p.xy[1], p.top_z], dtype=np.float64),
        r,
        0.0,
        fp,
    )
