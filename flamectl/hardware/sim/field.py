"""The simulated field: a flat ground plane (world z = 0) with soil, weeds and crop plants.

Maps on a regular grid over the field (world x, y; ``res_m`` per cell, cell (0, 0) centred at
``origin``): soil temperature (sun-warmed, a little patchy), the *heat excess* left by flaming (it
decays slowly back to the soil temperature), plant heights, and an RGB albedo texture (finer grid).

Plants (:class:`Plant`) have species-like shapes (leaf count, leaf shape, size): ``sunflower``
(broad ovate leaves), ``ragweed`` (deeply lobed), ``melon`` (round, vine-like), ``grass``
(thin blades); crops are ``cotton`` in rows. Their footprints are polygons in world x, y
(:meth:`Plant.polygon`) so scoring can use true extents.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from flamectl.hardware.sim.flame import FlameState

Array = NDArray[np.float64]

WEED_SPECIES = ("sunflower", "ragweed", "melon", "grass")
CROP_SPECIES = ("cotton",)

_LEAVES = {
    "sunflower": (5, 0.45),
    "ragweed": (6, 0.30),
    "melon": (4, 0.75),
    "grass": (9, 0.10),
    "cotton": (5, 0.6),
}
_GREEN = {
    "sunflower": (40, 140, 60),
    "ragweed": (50, 125, 45),
    "melon": (55, 150, 80),
    "grass": (60, 160, 110),
    "cotton": (35, 115, 40),
}  # BGR


@dataclass(frozen=True)
class Plant:
    """A weed or crop plant.

    ``x``, ``y``: stem position in the world frame (m); ``radius_m``: canopy radius; ``height_m``;
    ``kind``: ``weed`` or ``crop``; ``species``; ``angle_rad``: rotation of the leaf pattern.
    """

    id: str
    kind: str
    species: str
    x: float
    y: float
    radius_m: float
    height_m: float
    angle_rad: float
    n_leaves: int

    @property
    def position(self) -> Array:
        return np.array([self.x, self.y, 0.0])

    def polygon(self, n: int = 120) -> Array:
        """Outline of the canopy seen from above, world (x, y), shape (n, 2)."""
        a = np.linspace(0, 2 * np.pi, n, endpoint=False)
        leaves, width = _LEAVES.get(self.species, (5, 0.5))
        # a rosette: r(θ) = R·(lobe profile)^width; leaf tips at multiples of 2π/leaves
        lobe = np.abs(np.cos(0.5 * leaves * (a - self.angle_rad)))
        r = self.radius_m * (0.18 + 0.82 * lobe ** (1.0 / max(width, 0.05)))
        if self.species == "ragweed":
            r *= 1.0 - 0.18 * np.abs(np.sin(3 * leaves * (a - self.angle_rad)))
        return np.column_stack([self.x + r * np.cos(a), self.y + r * np.sin(a)])

    def bbox(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the canopy, world metres."""
        p = self.polygon()
        return (
            float(p[:, 0].min()),
            float(p[:, 1].min()),
            float(p[:, 0].max()),
            float(p[:, 1].max()),
        )


@dataclass
class Field:
    """Ground maps and plants. Build with :meth:`generate`."""

    origin: Array  # world (x, y) of cell (0, 0)'s centre
    res_m: float
    soil_K: NDArray[np.float32]  # (H, W)
    heat_K: NDArray[np.float32]  # (H, W) excess left by flaming
    height_m: NDArray[np.float32]  # (H, W) plant height
    plant_id: NDArray[np.int16]  # (H, W) index into plants, -1 for soil
    albedo_bgr: NDArray[np.uint8]  # (Ht, Wt, 3) at tex_res_m, plants drawn in
    soil_bgr: NDArray[np.uint8]  # (Ht, Wt, 3) the bare soil (what shows under a canopy's edge)
    tex_res_m: float
    plants: list[Plant]
    ambient_K: float
    cool_tau_s: float = 45.0
    heat_rate_per_s: float = 0.55
    heat_cap_K: float = 95.0
    _last_cool_t: float = field(default=0.0, repr=False)

    @property
    def max_height_m(self) -> float:
        return float(max((p.height_m for p in self.plants), default=0.0)) + 0.01

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.soil_K.shape[0]), int(self.soil_K.shape[1]))

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) covered by the maps, world metres."""
        H, W = self.shape
        x0, y0 = self.origin - 0.5 * self.res_m
        return float(x0), float(y0), float(x0 + W * self.res_m), float(y0 + H * self.res_m)

    # ------------------------------------------------------------------ construction
    @classmethod
    def generate(
        cls,
        rng: np.random.Generator,
        *,
        size_m: tuple[float, float] = (8.0, 6.0),
        origin_m: tuple[float, float] = (-1.5, -3.0),
        ambient_K: float = 295.15,
        soil_excess_K: float = 4.0,
        n_weeds: int = 8,
        crop_rows_y_m: tuple[float, ...] = (-0.75, 0.75),
        crop_spacing_m: float = 0.45,
        weeds_region: tuple[float, float, float, float] = (0.6, -1.4, 5.5, 1.4),
        res_m: float = 0.01,
        tex_res_m: float = 0.004,
    ) -> Field:
        W = round(size_m[0] / res_m)
        H = round(size_m[1] / res_m)
        # soil temperature: sun-warmed with low-frequency patches (moisture, shade)
        noise = (
            _smooth_noise(rng, (H, W), scale_px=40) * 1.0
            + _smooth_noise(rng, (H, W), scale_px=6) * 0.3
        )
        soil = (ambient_K + soil_excess_K + noise).astype(np.float32)
        # plants
        plants: list[Plant] = []
        for i, y in enumerate(crop_rows_y_m):
            xs = np.arange(origin_m[0] + 0.3, origin_m[0] + size_m[0] - 0.3, crop_spacing_m)
            for j, x in enumerate(xs):
                if rng.random() < 0.1:
                    continue  # a gap in the row
                plants.append(
                    Plant(
                        f"crop-{i}-{j}",
                        "crop",
                        "cotton",
                        float(x + rng.normal(0, 0.03)),
                        float(y + rng.normal(0, 0.02)),
                        float(rng.uniform(0.08, 0.13)),
                        float(rng.uniform(0.15, 0.28)),
                        float(rng.uniform(0, 2 * np.pi)),
                        5,
                    )
                )
        xmin, ymin, xmax, ymax = weeds_region
        tries = 0
        k = 0
        while k < n_weeds and tries < 1000:
            tries += 1
            x, y = rng.uniform(xmin, xmax), rng.uniform(ymin, ymax)
            species = str(rng.choice(WEED_SPECIES))
            r = float(rng.uniform(0.04, 0.10))
            if any(np.hypot(p.x - x, p.y - y) < p.radius_m + r + 0.05 for p in plants):
                continue
            leaves = _LEAVES[species][0] + int(rng.integers(-1, 2))
            plants.append(
                Plant(
                    f"weed-{k}",
                    "weed",
                    species,
                    float(x),
                    float(y),
                    r,
                    float(rng.uniform(0.03, 0.15)),
                    float(rng.uniform(0, 2 * np.pi)),
                    max(3, leaves),
                )
            )
            k += 1
        return cls.from_plants(
            rng,
            plants,
            soil,
            noise,
            size_m=size_m,
            origin_m=origin_m,
            ambient_K=ambient_K,
            res_m=res_m,
            tex_res_m=tex_res_m,
        )

    @classmethod
    def with_plants(
        cls,
        rng: np.random.Generator,
        plants: list[Plant],
        *,
        size_m: tuple[float, float],
        origin_m: tuple[float, float],
        ambient_K: float = 295.15,
        soil_excess_K: float = 4.0,
        res_m: float = 0.01,
        tex_res_m: float = 0.004,
    ) -> Field:
        """A field with the given plants (a plot layout, :mod:`.plot_field`): the soil drawn from
        ``rng`` as :meth:`generate` draws it, then the plants rasterised."""
        W = round(size_m[0] / res_m)
        H = round(size_m[1] / res_m)
        noise = (
            _smooth_noise(rng, (H, W), scale_px=40) * 1.0
            + _smooth_noise(rng, (H, W), scale_px=6) * 0.3
        )
        soil = (ambient_K + soil_excess_K + noise).astype(np.float32)
        return cls.from_plants(
            rng,
            plants,
            soil,
            noise,
            size_m=size_m,
            origin_m=origin_m,
            ambient_K=ambient_K,
            res_m=res_m,
            tex_res_m=tex_res_m,
        )

    @classmethod
    def from_plants(
        cls,
        rng: np.random.Generator,
        plants: list[Plant],
        soil: NDArray[np.float32],
        noise: NDArray[np.float32],
        *,
        size_m: tuple[float, float],
        origin_m: tuple[float, float],
        ambient_K: float,
        res_m: float,
        tex_res_m: float,
    ) -> Field:
        """Rasterise ``plants`` over the soil temperature ``soil`` (its patch ``noise``): ids,
        heights, the albedo texture (drawn from ``rng``)."""
        W = round(size_m[0] / res_m)
        H = round(size_m[1] / res_m)
        origin = np.array(origin_m, dtype=np.float64) + 0.5 * res_m
        # rasterise plants: ids, heights, albedo (soil texture first)
        Ht, Wt = round(size_m[1] / tex_res_m), round(size_m[0] / tex_res_m)
        base = np.array([55, 82, 112], dtype=np.float32)  # BGR dry brown soil
        tex = base[None, None, :] * (
            1.0 + 0.22 * _smooth_noise(rng, (Ht, Wt), scale_px=30)[..., None]
        )
        tex *= 1.0 + 0.12 * rng.standard_normal((Ht, Wt, 1), dtype=np.float32)
        albedo = np.clip(tex, 0, 255).astype(np.uint8)
        soil_tex = albedo.copy()
        pid = np.full((H, W), -1, np.int16)
        height = np.zeros((H, W), np.float32)
        tex_origin = np.array(origin_m, dtype=np.float64)
        for idx, p in enumerate(plants):
            poly = p.polygon()
            cells = np.round((poly - origin) / res_m).astype(np.int32)
            c0, r0 = np.maximum(cells.min(axis=0) - 1, 0)
            c1, r1 = np.minimum(cells.max(axis=0) + 2, [W, H])
            if c1 <= c0 or r1 <= r0:
                continue
            mask = np.zeros((r1 - r0, c1 - c0), np.uint8)
            cv2.fillPoly(mask, [cells - [c0, r0]], 1)
            sub = mask > 0
            pid[r0:r1, c0:c1][sub] = idx
            hv = height[r0:r1, c0:c1]
            hv[sub] = np.maximum(hv[sub], p.height_m)
            tpoly = np.round(((poly - tex_origin) / tex_res_m) * 16).astype(np.int32)
            col = np.array(_GREEN[p.species], dtype=np.float64) * rng.uniform(0.85, 1.15)
            cv2.fillPoly(albedo, [tpoly], tuple(float(c) for c in col), cv2.LINE_AA, shift=4)
            # veins / leaf shading: a darker core
            core = np.round(
                ((p.polygon() - [p.x, p.y]) * 0.35 + [p.x, p.y] - tex_origin) / tex_res_m * 16
            ).astype(np.int32)
            cv2.fillPoly(albedo, [core], tuple(float(c) * 0.8 for c in col), cv2.LINE_AA, shift=4)
        # leaves transpire: a little cooler than the soil
        soil = np.where(pid >= 0, soil - 3.0 + 0.5 * noise, soil).astype(np.float32)
        return cls(
            origin=origin,
            res_m=res_m,
            soil_K=soil,
            heat_K=np.zeros((H, W), np.float32),
            height_m=height,
            plant_id=pid,
            albedo_bgr=albedo,
            soil_bgr=soil_tex,
            tex_res_m=tex_res_m,
            plants=plants,
            ambient_K=ambient_K,
        )

    # ------------------------------------------------------------------ queries
    def cell_of(self, x: Array, y: Array) -> tuple[Array, Array]:
        """Fractional (col, row) grid coordinates of world points."""
        return (np.asarray(x) - self.origin[0]) / self.res_m, (
            np.asarray(y) - self.origin[1]
        ) / self.res_m

    def temperature_map(self) -> NDArray[np.float32]:
        """Ground surface temperature (soil + flaming heat), Kelvin, shape (H, W)."""
        return self.soil_K + self.heat_K

    def sample(
        self, grid: NDArray[np.float32], x: Array, y: Array, outside: float
    ) -> NDArray[np.float32]:
        """Bilinear lookup of a grid at world (x, y) (any shape), ``outside`` off the map."""
        cx, cy = self.cell_of(x, y)
        return remap_points(grid, cx, cy, outside)

    def ground_temperature(self, x: Array, y: Array) -> NDArray[np.float32]:
        far = self.ambient_K + 5.0
        return self.sample(self.temperature_map(), x, y, far)

    def plant_height(self, x: Array, y: Array) -> NDArray[np.float32]:
        return self.sample(self.height_m, x, y, 0.0)

    def hot_mask(self, threshold_K: float) -> NDArray[np.bool_]:
        """Cells whose surface is hotter than ``threshold_K`` (e.g. soil + 15 K after flaming)."""
        return np.asarray(self.temperature_map() > threshold_K)

    # ------------------------------------------------------------------ dynamics
    def cool(self, t: float) -> None:
        """Let the flaming heat decay (exponentially, ``cool_tau_s``) up to time ``t``."""
        dt = t - self._last_cool_t
        if dt <= 0:
            return
        self._last_cool_t = t
        if self.heat_K.any():
            self.heat_K *= np.float32(np.exp(-dt / self.cool_tau_s))
            self.heat_K[self.heat_K < 0.01] = 0.0

    def deposit(self, flame: FlameState, dt: float) -> None:
        """Heat the ground and plants where the flame's gas touches them, for ``dt`` seconds.

        The surface temperature relaxes toward the gas temperature at the surface at
        ``heat_rate_per_s``, limited to ``heat_cap_K`` above the soil (moisture boils off)."""
        reach = 3.5 * np.maximum(flame.sigma_a, flame.sigma_b)
        top = self.max_height_m
        low = (flame.centers[:, 2] - reach < top) & (flame.excess_K > 5.0)
        if not np.any(low) or dt <= 0:
            return
        c = flame.centers[low]
        r = reach[low]
        x0, y0 = np.min(c[:, :2] - r[:, None], axis=0)
        x1, y1 = np.max(c[:, :2] + r[:, None], axis=0)
        H, W = self.shape
        (c0, r0), (c1, r1) = self.cell_of(x0, y0), self.cell_of(x1, y1)
        c0, r0 = max(int(np.floor(c0)), 0), max(int(np.floor(r0)), 0)
        c1, r1 = min(int(np.ceil(c1)) + 1, W), min(int(np.ceil(r1)) + 1, H)
        if c1 <= c0 or r1 <= r0:
            return
        cols = self.origin[0] + self.res_m * np.arange(c0, c1)
        rows = self.origin[1] + self.res_m * np.arange(r0, r1)
        X, Y = np.meshgrid(cols, rows)
        Z = self.height_m[r0:r1, c0:c1].astype(np.float64)
        pts = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
        gas = flame.excess_at(pts).reshape(X.shape)  # excess over ambient at the surface
        surf = self.soil_K[r0:r1, c0:c1] - self.ambient_K + self.heat_K[r0:r1, c0:c1]
        target = np.minimum(gas, self.heat_cap_K + (self.soil_K[r0:r1, c0:c1] - self.ambient_K))
        rate = 1.0 - np.exp(-self.heat_rate_per_s * dt * np.clip(gas / 300.0, 0.0, 2.0))
        add = np.maximum(target - surf, 0.0) * rate
        self.heat_K[r0:r1, c0:c1] += add.astype(np.float32)


def remap_points(grid: NDArray[Any], cx: Any, cy: Any, outside: Any) -> NDArray[Any]:
    """Bilinear lookup of ``grid`` at fractional (col, row) coordinates of any shape (cv2.remap,
    whose maps must stay below 32767 rows: the points are laid out 1024 per row)."""
    mx = np.asarray(cx, dtype=np.float32)
    my = np.asarray(cy, dtype=np.float32)
    shp = mx.shape
    n = mx.size
    w = 1024
    rows = max(1, -(-n // w))
    fx = np.full(rows * w, -1e6, np.float32)
    fy = np.full(rows * w, -1e6, np.float32)
    fx[:n] = mx.ravel()
    fy[:n] = my.ravel()
    out = cv2.remap(
        grid,
        fx.reshape(rows, w),
        fy.reshape(rows, w),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=outside,
    )
    out = np.asarray(out)
    if out.ndim == 3:
        return out.reshape(rows * w, -1)[:n].reshape(*shp, out.shape[-1])
    return out.reshape(-1)[:n].reshape(shp)


def _smooth_noise(
    rng: np.random.Generator, shape: tuple[int, int], scale_px: float
) -> NDArray[np.float32]:
    """Zero-mean, unit-ish std smooth noise."""
    H, W = shape
    h, w = max(2, int(H / scale_px) + 2), max(2, int(W / scale_px) + 2)
    small = rng.standard_normal((h, w)).astype(np.float32)
    big = cv2.resize(small, (W, H), interpolation=cv2.INTER_CUBIC)
    s = float(big[::7, ::7].std()) or 1.0
    return np.asarray(big / s, dtype=np.float32)
