"""The simulated raised-bed plot of ``flamectl run-plot``: cotton rows along the config's row lines
(``plot.rows``) and weeds of the simulator's species and sizes, most scattered in the corridors
between the rows, some (``sim_in_row_fraction``) inside a row 5–15 cm (canopy edge to canopy edge)
from a crop plant. A single row has a corridor on each side.

The field (:class:`~.field.Field`) covers the plot's boundary and the robot's start at the world
origin with a margin. Its random draws come from their own generator, so the single-weed trial's
field (:meth:`Field.generate`) is unchanged.
"""

from __future__ import annotations

import numpy as np

from flamectl.config.schema import PlotConfig, SimConfig
from flamectl.hardware.sim.field import _LEAVES, WEED_SPECIES, Field, Plant

_MARGIN_M = 1.5  # field beyond the boundary (the robot stands and looks there)
_CORRIDOR_GAP_M = 0.15  # corridor weeds: at least this far (canopy edges) from any crop
_IN_ROW_GAP_M = (0.05, 0.15)


def corridor_bands(plot: PlotConfig) -> list[tuple[float, float]]:
    """(y_min, y_max) of the strips where corridor weeds grow (rows run along x)."""
    ys = sorted(0.5 * (a[1] + b[1]) for a, b in plot.rows)
    if len(ys) >= 2:
        return [(ys[k], ys[k + 1]) for k in range(len(ys) - 1)]
    y = ys[0] if ys else 0.0
    return [(y - 0.75, y), (y, y + 0.75)]


def plot_plants(rng: np.random.Generator, plot: PlotConfig) -> list[Plant]:
    """Crops along each row, then ``sim_weeds`` weeds (see the module docstring)."""
    plants: list[Plant] = []
    for i, (a, b) in enumerate(plot.rows):
        ax, ay = a
        bx, by = b
        L = float(np.hypot(bx - ax, by - ay))
        for j, s in enumerate(np.arange(0.1, L - 0.05, plot.sim_crop_spacing_m)):
            if rng.random() < 0.08:
                continue  # a gap in the row
            f = s / L
            plants.append(
                Plant(
                    f"crop-{i}-{j}",
                    "crop",
                    "cotton",
                    float(ax + f * (bx - ax) + rng.normal(0, 0.02)),
                    float(ay + f * (by - ay) + rng.normal(0, 0.015)),
                    float(rng.uniform(0.08, 0.12)),
                    float(rng.uniform(0.17, 0.28)),
                    float(rng.uniform(0, 2 * np.pi)),
                    5,
                )
            )
    crops = list(plants)
    if plot.sim_weed_xyr is not None:
        # hand-placed weeds (tests, reproducing a scene): the crops' draws are the same as without
        for k, (x, y, r) in enumerate(plot.sim_weed_xyr):
            species = str(rng.choice(WEED_SPECIES))
            plants.append(
                Plant(
                    f"weed-{k}",
                    "weed",
                    species,
                    float(x),
                    float(y),
                    float(r),
                    float(rng.uniform(0.03, 0.09)),
                    float(rng.uniform(0, 2 * np.pi)),
                    _LEAVES[species][0],
                )
            )
        return plants
    xs = [p[0] for p in plot.boundary]
    x_lo, x_hi = min(xs) + 0.2, max(xs) - 0.2
    bands = corridor_bands(plot)
    n_in_row = round(plot.sim_in_row_fraction * plot.sim_weeds) if crops else 0
    k = 0
    tries = 0
    while k < plot.sim_weeds and tries < 20000:
        tries += 1
        species = str(rng.choice(WEED_SPECIES))
        in_row = k < n_in_row
        if in_row:
            # young weeds in the row: small, low, beside a crop plant
            r = float(rng.uniform(0.035, 0.06))
            h = float(rng.uniform(0.03, 0.09))
            crop = crops[int(rng.integers(len(crops)))]
            gap = float(rng.uniform(*_IN_ROW_GAP_M))
            ang = float(rng.choice([0.0, np.pi])) + float(rng.normal(0, 0.35))
            d = crop.radius_m + gap + r
            x, y = crop.x + d * np.cos(ang), crop.y + d * np.sin(ang)
            near_gap = min(np.hypot(p.x - x, p.y - y) - p.radius_m - r for p in crops)
            if near_gap < _IN_ROW_GAP_M[0] - 1e-9:
                continue
        else:
            r = float(rng.uniform(0.04, 0.09))
            h = float(rng.uniform(0.03, 0.12))
            y0, y1 = bands[int(rng.integers(len(bands)))]
            x, y = rng.uniform(x_lo, x_hi), rng.uniform(y0, y1)
            if any(np.hypot(p.x - x, p.y - y) < p.radius_m + r + _CORRIDOR_GAP_M for p in crops):
                continue
        if any(np.hypot(p.x - x, p.y - y) < p.radius_m + r + 0.12 for p in plants[len(crops) :]):
            continue  # weeds apart enough to be flamed one by one
        leaves = _LEAVES[species][0] + int(rng.integers(-1, 2))
        plants.append(
            Plant(
                f"weed-{k}",
                "weed",
                species,
                float(x),
                float(y),
                r,
                h,
                float(rng.uniform(0, 2 * np.pi)),
                max(3, leaves),
            )
        )
        k += 1
    return plants


def plot_field(rng: np.random.Generator, sc: SimConfig, plot: PlotConfig) -> Field:
    """The plot's field: plants from :func:`plot_plants`, the soil and texture as usual."""
    plants = plot_plants(rng, plot)
    bx = [p[0] for p in plot.boundary] + [0.0]
    by = [p[1] for p in plot.boundary] + [0.0]
    x0, y0 = min(bx) - _MARGIN_M, min(by) - _MARGIN_M
    size = (round(max(bx) - x0 + _MARGIN_M, 2), round(max(by) - y0 + _MARGIN_M, 2))
    return Field.with_plants(
        rng,
        plants,
        size_m=size,
        origin_m=(x0, y0),
        ambient_K=sc.ambient_K,
        soil_excess_K=sc.soil_excess_K,
    )
