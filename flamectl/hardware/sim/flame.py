"""The simulator's propane-torch flame: physics, its 3-D temperature field, and ground truth.

Model (our own; deliberately *not* the paper's circular arc with circular sections, and kept apart
from the estimator's flame model in :mod:`flamectl.flame` on purpose — no shared code — so that the
simulator does not share the estimator's assumptions):

- **Centre line.** A momentum jet leaving the nozzle along {H} +Z at ``exit_speed_mps`` whose speed
  decays as ``U(s) = U0·s0/(s0 + s)`` (round-jet entrainment; ``s`` is the path length). Its local
  direction is that of the superposed velocities ``U(s)·d0 + v_b(s)·up + v_w(s)``: a buoyant rise
  velocity ``v_b = c_b·sqrt(g·s·ΔT/T)`` against gravity that grows along the plume, and the wind
  ``v_w = w·(1 - exp(-s/s_w))`` that the plume picks up as it entrains air. The curvature therefore
  grows along the flame (a hook, not an arc). Where the plume reaches the ground it spreads along it.
- **Turbulence / flicker.** Travelling lateral waves (5–16 Hz at ~9 Hz frame rate: every frame sees a
  new shape) whose amplitude grows as ``(s/L)^1.5`` and with the wind; the flame length flickers by a
  few percent; downstream puffs modulate the temperature (the tip breaks up).
- **Cross-section.** Gaussian temperature profile, elliptical (eccentricity grows downstream and with
  crosswind — the kidney-shaped section of a jet in crossflow), its major axis turning along ``s``;
  the width grows linearly (jet spreading) and faster after ground impact.
- **Temperature along the flame.** A cooler premixed cone at the nozzle, a hot core ~1450 K at a third
  of the length, then a smooth fall-off to ambient past the tip.

The flame is represented by ``N`` overlapping anisotropic 3-D Gaussians ("blobs") along the centre
line; their sum is the excess-temperature field ``T(X) - T_ambient``. The renderer integrates them
analytically along pixel rays; heat deposition samples them at the ground.

Ground truth (:class:`FlameTruth`): the centre line and the threshold radius in {H} and an occupancy
test ``inside(points_in_nozzle)`` = ``T(X) > threshold_K``. :func:`compare_fit` scores a fitted tube
(``center``/``radius`` as in ``fits.jsonl``) against it in 3-D.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.geometry.transforms import invert, transform_points

Array = NDArray[np.float64]

G = 9.81
DEFAULT_THRESHOLD_K = 373.15


@dataclass(frozen=True)
class FlameSpec:
    """Physical constants of the torch flame (all tunable from ``sim:`` in the config)."""

    length_m: float = 0.40
    """Visible length at full gas in still air (where the axis temperature falls to ~420 K)."""
    exit_speed_mps: float = 18.0
    virtual_origin_m: float = 0.03
    core_excess_K: float = 1150.0
    sigma0_m: float = 0.0065
    spread: float = 0.075
    buoyancy: float = 0.38
    wind_pickup_m: float = 0.22
    wind_coupling: float = 0.8
    turbulence_m: float = 0.010
    flicker: float = 0.06
    absorption_per_m: float = 3.2
    n_blobs: int = 48


def _smoothstep(x: Array) -> Array:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _unit(v: Array) -> Array:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


@dataclass(frozen=True, eq=False)
class FlameState:
    """The flame at one instant, in the world frame (z up, ground at z = 0).

    Blob k: centre ``centers[k]``, unit axes ``axis_t`` (along the flame), ``axis_a``, ``axis_b``
    (cross-section), standard deviations ``sigma_t``, ``sigma_a``, ``sigma_b`` (m), chain weight
    ``weight`` (so the sum along the axis is ~1) and peak excess temperature ``excess_K``. The
    field is ``T(X) = ambient_K + Σ_k weight_k·excess_k·exp(-½ q_k(X))``.
    """

    centers: Array
    s: Array
    axis_t: Array
    axis_a: Array
    axis_b: Array
    sigma_t: Array
    sigma_a: Array
    sigma_b: Array
    weight: Array
    excess_K: Array
    absorption_per_m: Array
    ambient_K: float
    T_world_nozzle: Array
    length_m: float

    @property
    def n(self) -> int:
        return int(self.centers.shape[0])

    def precision_matrices(self, scale: float = 1.0) -> Array:
        """Inverse covariances ``A_k`` (N, 3, 3) of the blobs (cross-section σ scaled by ``scale``)."""
        t, a, b = self.axis_t, self.axis_a, self.axis_b
        st = 1.0 / self.sigma_t**2
        sa = 1.0 / (self.sigma_a * scale) ** 2
        sb = 1.0 / (self.sigma_b * scale) ** 2
        return (
            st[:, None, None] * t[:, :, None] * t[:, None, :]
            + sa[:, None, None] * a[:, :, None] * a[:, None, :]
            + sb[:, None, None] * b[:, :, None] * b[:, None, :]
        )

    def excess_at(self, points_world: ArrayLike, chunk: int = 40000) -> Array:
        """Excess temperature (K above ambient) of the gas at world points (P, 3)."""
        P = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
        amp = self.weight * self.excess_K
        out = np.zeros(P.shape[0])
        # only blobs whose 4-sigma box can reach a point matter
        reach = 4.0 * np.maximum(self.sigma_t, np.maximum(self.sigma_a, self.sigma_b))
        for i0 in range(0, P.shape[0], chunk):
            X = P[i0 : i0 + chunk]
            lo, hi = X.min(axis=0), X.max(axis=0)
            near = np.all(
                (self.centers + reach[:, None] >= lo) & (self.centers - reach[:, None] <= hi),
                axis=1,
            )
            acc = np.zeros(X.shape[0])
            for k in np.flatnonzero(near):
                pr = (X - self.centers[k]) @ np.column_stack(
                    [self.axis_t[k], self.axis_a[k], self.axis_b[k]]
                )
                q = (
                    (pr[:, 0] / self.sigma_t[k]) ** 2
                    + (pr[:, 1] / self.sigma_a[k]) ** 2
                    + (pr[:, 2] / self.sigma_b[k]) ** 2
                )
                acc += amp[k] * np.exp(-0.5 * np.minimum(q, 60.0))
            out[i0 : i0 + chunk] = acc
        return out

    def temperature_at(self, points_world: ArrayLike) -> Array:
        return self.ambient_K + self.excess_at(points_world)

    def truth(
        self, threshold_K: float = DEFAULT_THRESHOLD_K, background_K: float | None = None
    ) -> FlameTruth:
        """The flame in the (true) nozzle frame, as ground truth for scoring fits.

        The flame is the volume a thermal camera sees above ``threshold_K`` (the paper's Def. 1
        thresholds *measured* temperature): at each cross-section, the offset from the centre line at
        which a side-on line of sight through the section reads ``threshold_K`` (the renderer's
        two-layer radiative transfer in front of a ``background_K`` scene, default ambient + 4 K),
        along both axes of the elliptic section. Where even the axis reads below the threshold the
        flame has ended."""
        from flamectl.hardware.sim.render import LAYERS, band_radiance

        T_nozzle_world = invert(self.T_world_nozzle)
        bg = band_radiance(np.array(self.ambient_K + 4.0 if background_K is None else background_K))
        thr = band_radiance(np.array(threshold_K))
        rho = np.linspace(0.0, 1.0, 201)  # offsets in units of 4σ of the section's axis
        radii = []
        for along, across in ((self.sigma_a, self.sigma_b), (self.sigma_b, self.sigma_a)):
            # a line of sight across the section (direction of `across`) at offset ρ along `along`
            off = rho[None, :] * 4.0 * along[:, None]  # (N, R)
            tau = np.zeros_like(off)
            lum = np.zeros_like(off)
            for scale, frac, share in LAYERS:
                t = (share * self.absorption_per_m / scale * np.sqrt(2 * np.pi) * across)[
                    :, None
                ] * np.exp(-0.5 * (off / (scale * along[:, None])) ** 2)
                tau += t
                lum += t * band_radiance(self.ambient_K + frac * self.excess_K)[:, None]
            with np.errstate(divide="ignore", invalid="ignore"):
                L = bg * np.exp(-tau) + np.where(tau > 1e-12, lum / tau, 0.0) * -np.expm1(-tau)
            above = thr < L
            # outermost offset still above the threshold (the section is monotonic in the offset)
            n_above = np.sum(np.cumprod(above, axis=1), axis=1)
            r = (np.maximum(n_above - 1, 0) + 0.5) / (rho.size - 1) * 4.0 * along
            radii.append(np.where(n_above > 0, r, 0.0))
        ra, rb = radii
        hot = np.flatnonzero((ra > 1e-4) & (rb > 1e-4))
        last = min(int(hot[-1]) + 1 if hot.size else 1, self.n - 1)
        sl = slice(0, last + 1)
        R = T_nozzle_world[:3, :3]
        ra, rb = ra[sl].copy(), rb[sl].copy()
        ra[-1] = rb[-1] = 0.0
        return FlameTruth(
            center=transform_points(T_nozzle_world, self.centers[sl]),
            radius=np.sqrt(ra * rb),
            s=self.s[sl].copy(),
            threshold_K=float(threshold_K),
            state=self,
            radius_a=ra,
            radius_b=rb,
            axis_a=self.axis_a[sl] @ R.T,
            axis_b=self.axis_b[sl] @ R.T,
        )


@dataclass(frozen=True, eq=False)
class FlameTruth:
    """The true flame in the true nozzle frame {H}.

    ``center`` (N, 3): centre polyline from the nozzle (m, {H}); ``radius_a``, ``radius_b`` (N,):
    semi-axes of the elliptic section (along ``axis_a``, ``axis_b`` (N, 3), unit, {H}) of the
    volume seen above ``threshold_K``; ``radius`` (N,): the equivalent circle ``sqrt(ra·rb)``;
    ``s`` (N,): path length. :meth:`inside` tests points against the elliptic tube;
    :meth:`temperature` is the gas temperature field.
    """

    center: Array
    radius: Array
    s: Array
    threshold_K: float
    state: FlameState = field(repr=False)
    radius_a: Array | None = None
    radius_b: Array | None = None
    axis_a: Array | None = None
    axis_b: Array | None = None

    @property
    def length_m(self) -> float:
        """Length of the centre polyline."""
        return float(np.sum(np.linalg.norm(np.diff(self.center, axis=0), axis=1)))

    @property
    def tip(self) -> Array:
        return np.asarray(self.center[-1])

    def temperature(self, points_in_nozzle: ArrayLike) -> Array:
        """Gas temperature (K) at points (P, 3) in {H}."""
        P = transform_points(
            self.state.T_world_nozzle, np.asarray(points_in_nozzle, dtype=np.float64)
        )
        return self.state.temperature_at(P.reshape(-1, 3))

    def inside(self, points_in_nozzle: ArrayLike) -> NDArray[np.bool_]:
        """Whether each point (P, 3) in {H} lies in the flame (the elliptic tube, ahead of the nozzle)."""
        P = np.asarray(points_in_nozzle, dtype=np.float64).reshape(-1, 3)
        if (
            self.radius_a is None
            or self.axis_a is None
            or self.radius_b is None
            or self.axis_b is None
        ):
            return tube_inside(P, self.center, self.radius)
        C = self.center
        out = np.zeros(P.shape[0], dtype=bool)
        n_seg = C.shape[0] - 1
        for i in range(n_seg):
            a, b = C[i], C[i + 1]
            ab = b - a
            L2 = float(ab @ ab)
            rmax = max(
                self.radius_a[i], self.radius_b[i], self.radius_a[i + 1], self.radius_b[i + 1]
            )
            if L2 < 1e-16 or rmax <= 0:
                continue
            lo, hi = np.minimum(a, b) - rmax, np.maximum(a, b) + rmax
            idx = np.flatnonzero(np.all((lo <= P) & (hi >= P), axis=1) & ~out)
            if idx.size == 0:
                continue
            D = P[idx] - a
            t = D @ ab / L2
            # the segment's slab; the joints between segments are covered by both neighbours
            ok = (t >= (0.0 if i == 0 else -0.25)) & (t <= (1.0 if i == n_seg - 1 else 1.25))
            tc = np.clip(t, 0.0, 1.0)
            perp = D - tc[:, None] * ab
            ea = (1 - tc)[:, None] * self.axis_a[i] + tc[:, None] * self.axis_a[i + 1]
            eb = (1 - tc)[:, None] * self.axis_b[i] + tc[:, None] * self.axis_b[i + 1]
            ra = (1 - tc) * self.radius_a[i] + tc * self.radius_a[i + 1]
            rb = (1 - tc) * self.radius_b[i] + tc * self.radius_b[i + 1]
            with np.errstate(divide="ignore", invalid="ignore"):
                q = (np.sum(perp * ea, axis=1) / ra) ** 2 + (np.sum(perp * eb, axis=1) / rb) ** 2
            hit = ok & (ra > 0) & (rb > 0) & (q <= 1.0)
            out[idx[hit]] = True
        return out & (P[:, 2] >= 0.0)

    def bounds(self, margin_m: float = 0.03) -> tuple[Array, Array]:
        rr = self.radius_a if self.radius_a is not None else self.radius
        r = float(np.max(rr)) if rr.size else 0.0
        return self.center.min(axis=0) - r - margin_m, self.center.max(axis=0) + r + margin_m


def _round_cone_sdf(P: Array, a: Array, b: Array, ra: float, rb: float) -> Array:
    """Signed distance of points (P, 3) to the convex hull of balls (a, ra) and (b, rb)."""
    ba = b - a
    l2 = float(ba @ ba)
    rr = ra - rb
    a2 = l2 - rr * rr
    pa = P - a
    y = pa @ ba
    z = y - l2
    x2 = np.sum((pa * l2 - y[:, None] * ba) ** 2, axis=1)
    y2 = y * y * l2
    z2 = z * z * l2
    k = np.sign(rr) * rr * rr * x2
    il2 = 1.0 / l2
    d_side = (np.sqrt(np.maximum(x2 * a2 * il2, 0.0)) + y * rr) * il2 - ra
    d_b = np.sqrt(x2 + z2) * il2 - rb
    d_a = np.sqrt(x2 + y2) * il2 - ra
    return np.where(np.sign(z) * a2 * z2 > k, d_b, np.where(np.sign(y) * a2 * y2 < k, d_a, d_side))


def tube_inside(points: ArrayLike, center: ArrayLike, radius: ArrayLike) -> NDArray[np.bool_]:
    """Occupancy of the capture spec's tube: the union of round cones (convex hulls of consecutive
    balls) along the polyline, the first one cut flat by the plane through ``center[0]``
    perpendicular to the first segment. Points (P, 3), centre (N, 3), radii (N,), one frame."""
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    C = np.asarray(center, dtype=np.float64).reshape(-1, 3)
    R = np.asarray(radius, dtype=np.float64).reshape(-1)
    if C.shape[0] == 1:
        return np.asarray(np.linalg.norm(P - C[0], axis=1) <= R[0])
    inside = np.zeros(P.shape[0], dtype=bool)
    for i in range(C.shape[0] - 1):
        a, b = C[i], C[i + 1]
        if float(np.linalg.norm(b - a)) < 1e-12:
            continue
        r = max(float(R[i]), float(R[i + 1]))
        lo, hi = np.minimum(a, b) - r, np.maximum(a, b) + r
        idx = np.flatnonzero(np.all((lo <= P) & (hi >= P), axis=1) & ~inside)
        if idx.size == 0:
            continue
        Q = P[idx]
        ins = _round_cone_sdf(Q, a, b, float(R[i]), float(R[i + 1])) <= 0.0
        if i == 0:
            ins &= (Q - a) @ (b - a) >= 0.0
        inside[idx[ins]] = True
    return inside


@dataclass(frozen=True, eq=False)
class TubeTruth:
    """A true flame given as a tube (``center`` (N, 3), ``radius`` (N,), {H}) — e.g. the
    ``sim_truth`` record ``flamectl capture`` stores with each simulated frame. Same interface as
    :class:`FlameTruth` for :func:`compare_fit` (its occupancy is the tube's, not the isotherm's)."""

    center: Array
    radius: Array

    @classmethod
    def from_record(cls, rec: dict[str, Any]) -> TubeTruth:
        return cls(
            np.asarray(rec["center"], dtype=np.float64), np.asarray(rec["radius"], dtype=np.float64)
        )

    def inside(self, points_in_nozzle: ArrayLike) -> NDArray[np.bool_]:
        return tube_inside(points_in_nozzle, self.center, self.radius)

    def bounds(self, margin_m: float = 0.03) -> tuple[Array, Array]:
        r = float(np.max(self.radius)) if self.radius.size else 0.0
        return self.center.min(axis=0) - r - margin_m, self.center.max(axis=0) + r + margin_m


def compare_fit(
    truth: FlameTruth | TubeTruth,
    center: ArrayLike,
    radius: ArrayLike,
    *,
    T_truth_fit: ArrayLike | None = None,
    voxel_m: float = 0.005,
) -> dict[str, float]:
    """3-D agreement of a fitted tube with the true flame.

    ``center`` (N, 3) and ``radius`` (N,) as in ``fits.jsonl`` (the fit's nozzle frame);
    ``T_truth_fit`` maps them into the true nozzle frame (default identity: the believed {H} is the
    physical nozzle). Returns ``iou3d`` (voxel IoU of the fitted tube with the true threshold
    isotherm), ``center_rms_m`` (RMS distance of the true centre line's points to the fitted centre
    polyline), ``tip_error_m`` (distance between the tips), ``midpoint_error_m`` (distance between
    the points halfway along each centre line) and ``length_error_m`` (fitted minus true length).
    """
    C = np.asarray(center, dtype=np.float64).reshape(-1, 3)
    R = np.asarray(radius, dtype=np.float64).reshape(-1)
    if T_truth_fit is not None:
        C = transform_points(np.asarray(T_truth_fit, dtype=np.float64), C)
    lo_t, hi_t = truth.bounds()
    rmax = float(np.max(R)) if R.size else 0.0
    lo = np.minimum(lo_t, C.min(axis=0) - rmax - 0.01)
    hi = np.maximum(hi_t, C.max(axis=0) + rmax + 0.01)
    axes = [np.arange(lo[i], hi[i] + voxel_m, voxel_m) for i in range(3)]
    n = np.prod([len(a) for a in axes])
    if n > 3_000_000:  # keep it bounded: coarsen
        f = (n / 3_000_000) ** (1 / 3)
        axes = [np.arange(lo[i], hi[i] + voxel_m * f, voxel_m * f) for i in range(3)]
    X = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    # cheap pre-filter: only points near either centre line can be inside either volume
    fit_in = tube_inside(X, C, R)
    true_in = truth.inside(X)
    inter = np.count_nonzero(true_in & fit_in)
    union = np.count_nonzero(true_in | fit_in)
    dists = _dist_to_polyline(truth.center, C)
    mid_t = _point_at_fraction(truth.center, 0.5)
    mid_f = _point_at_fraction(C, 0.5)
    return {
        "iou3d": float(inter / union) if union else 0.0,
        "center_rms_m": float(np.sqrt(np.mean(dists**2))),
        "tip_error_m": float(np.linalg.norm(C[-1] - truth.center[-1])),
        "midpoint_error_m": float(np.linalg.norm(mid_t - mid_f)),
        "length_error_m": float(_polyline_length(C) - _polyline_length(truth.center)),
    }


def _polyline_length(C: Array) -> float:
    return float(np.sum(np.linalg.norm(np.diff(C, axis=0), axis=1)))


def _point_at_fraction(C: Array, f: float) -> Array:
    seg = np.linalg.norm(np.diff(C, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = f * cum[-1]
    return np.array([np.interp(s, cum, C[:, i]) for i in range(3)])


def _dist_to_polyline(P: Array, C: Array) -> Array:
    best = np.full(P.shape[0], np.inf)
    for a, b in itertools.pairwise(C):
        ab = b - a
        L2 = float(ab @ ab)
        t = np.clip(((P - a) @ ab) / L2, 0.0, 1.0) if L2 > 0 else np.zeros(P.shape[0])
        d = np.linalg.norm(P - (a + t[:, None] * ab), axis=1)
        best = np.minimum(best, d)
    return best


class FlameModel:
    """Computes :class:`FlameState` from the nozzle pose, the wind and the time. Deterministic given
    the generator it was built with (random phases are drawn once)."""

    def __init__(self, spec: FlameSpec, rng: np.random.Generator) -> None:
        self.spec = spec
        n_w = 5
        # lateral waves: wavelengths 0.12..0.4 m, convected at 1.5..3 m/s -> 5..16 Hz
        self._k = 2 * np.pi / rng.uniform(0.12, 0.40, size=n_w)
        self._c = rng.uniform(1.5, 3.0, size=n_w)
        self._amp = rng.uniform(0.5, 1.0, size=n_w)
        self._amp /= np.sqrt(np.sum(self._amp**2))
        self._ph1 = rng.uniform(0, 2 * np.pi, size=n_w)
        self._ph2 = rng.uniform(0, 2 * np.pi, size=n_w)
        # puffs (temperature modulation), flicker of the length, section twist
        self._pk = 2 * np.pi / rng.uniform(0.08, 0.2, size=4)
        self._pc = rng.uniform(1.5, 3.0, size=4)
        self._pph = rng.uniform(0, 2 * np.pi, size=4)
        self._fl_f = np.array([11.3, 6.1, 2.3]) * rng.uniform(0.85, 1.15, size=3)
        self._fl_ph = rng.uniform(0, 2 * np.pi, size=3)
        self._twist_ph = float(rng.uniform(0, 2 * np.pi))

    def length_factor(self, t: float) -> float:
        a = self.spec.flicker * np.array([1.0, 0.6, 0.4]) / 1.3
        return float(1.0 + np.sum(a * np.sin(2 * np.pi * self._fl_f * t + self._fl_ph)))

    def state(
        self,
        T_world_nozzle: ArrayLike,
        wind_world: ArrayLike,
        t: float,
        ambient_K: float,
        *,
        intensity: float = 1.0,
        fuel: float = 1.0,
        ground_z: float = 0.0,
    ) -> FlameState:
        """The flame at time ``t`` for a nozzle at ``T_world_nozzle`` (4, 4) in wind ``wind_world``
        (3,) m/s. ``intensity`` in [0, 1] ramps the flame during ignition and extinction."""
        sp = self.spec
        T = np.asarray(T_world_nozzle, dtype=np.float64)
        w = np.asarray(wind_world, dtype=np.float64).reshape(3)
        wspeed = float(np.linalg.norm(w))
        inten = float(np.clip(intensity, 0.0, 1.0))
        L = sp.length_m * np.sqrt(max(fuel, 0.05)) * (0.35 + 0.65 * inten)
        L *= self.length_factor(t) / (1.0 + 0.05 * wspeed)
        N = sp.n_blobs
        S = 1.45 * L
        s = np.linspace(0.0, S, N)
        ds = s[1] - s[0]
        u = s / L
        p0 = T[:3, 3]
        d0 = T[:3, 2] / np.linalg.norm(T[:3, 2])
        up = np.array([0.0, 0.0, 1.0])

        excess_axis = (
            sp.core_excess_K
            * (0.5 + 0.5 * _smoothstep(u / 0.3))
            * np.exp(-((np.maximum(u - 0.3, 0.0) / 0.52) ** 2.3))
        )
        # velocities along the path (evaluated mid-segment)
        sm = s[:-1] + 0.5 * ds
        U = sp.exit_speed_mps * sp.virtual_origin_m / (sp.virtual_origin_m + sm)
        ex_m = np.interp(sm, s, excess_axis)
        vb = sp.buoyancy * np.sqrt(G * sm * np.clip(ex_m / ambient_K, 0.2, 4.0))
        vw = sp.wind_coupling * w[None, :] * (1.0 - np.exp(-sm / sp.wind_pickup_m))[:, None]
        vel = U[:, None] * d0[None, :] + vb[:, None] * up[None, :] + vw
        tang = _unit(vel)
        pts = np.empty((N, 3))
        pts[0] = p0
        pts[1:] = p0 + np.cumsum(tang * ds, axis=0)
        sigma = sp.sigma0_m + sp.spread * s
        # ground: the plume cannot go through it; it turns and spreads along the surface
        floor = ground_z + 0.6 * sigma
        hit = np.flatnonzero(pts[:, 2] < floor)
        impact = np.zeros(N)
        if hit.size:
            k0 = int(hit[0])
            for k in range(max(k0, 1), N):
                tk = tang[k - 1].copy()
                if pts[k - 1, 2] <= floor[k - 1] + 1e-9 and tk[2] < 0:
                    tk[2] = 0.0
                    tk = tk / max(np.linalg.norm(tk), 1e-9)
                pts[k] = pts[k - 1] + tk * ds
                pts[k, 2] = max(pts[k, 2], floor[k])
            impact[k0:] = np.linspace(0.0, 1.0, N - k0) * (s[-1] - s[k0]) / max(L, 1e-6)
            sigma = sigma * (1.0 + 1.8 * np.minimum(impact, 1.0))
        # turbulent lateral wander, growing downstream and with the wind
        t_dir = _unit(np.gradient(pts, axis=0))
        ref = np.where(np.abs(t_dir[:, 2:3]) > 0.95, np.array([[1.0, 0.0, 0.0]]), up[None, :])
        n1 = _unit(np.cross(t_dir, ref))
        n2 = _unit(np.cross(t_dir, n1))
        turb = sp.turbulence_m * (1.0 + 0.45 * wspeed)
        A = turb * np.minimum(u, 1.6) ** 1.5
        phase = self._k[None, :] * s[:, None] - self._k[None, :] * self._c[None, :] * t
        w1 = np.sum(self._amp * np.sin(phase + self._ph1), axis=1)
        w2 = np.sum(self._amp * np.sin(phase + self._ph2), axis=1)
        centers = pts + (A * w1)[:, None] * n1 + (A * w2)[:, None] * n2
        centers[:, 2] = np.maximum(centers[:, 2], floor * (impact > 0) + -1e9 * (impact <= 0))
        axis_t = _unit(np.gradient(centers, axis=0))
        # elliptic section: major axis across the crosswind, turning slowly along the flame
        w_perp = w[None, :] - np.sum(w[None, :] * axis_t, axis=1, keepdims=True) * axis_t
        wp = np.linalg.norm(w_perp, axis=1)
        base_a = np.where((wp > 0.05)[:, None], _unit(np.cross(axis_t, w_perp + 1e-12)), n1)
        base_b = _unit(np.cross(axis_t, base_a))
        twist = 0.5 * np.sin(2.2 * u + self._twist_ph + 1.3 * t)
        ca, sa = np.cos(twist)[:, None], np.sin(twist)[:, None]
        axis_a = ca * base_a + sa * base_b
        axis_b = _unit(np.cross(axis_t, axis_a))
        ecc = (
            0.10
            + (0.12 + 0.30 * min(wspeed / 3.0, 1.0)) * np.minimum(u, 1.2)
            + 0.5 * np.minimum(impact, 1.0)
        )
        sigma_a = sigma * (1.0 + ecc)
        sigma_b = sigma / (1.0 + 0.6 * ecc)
        sigma_t = np.maximum(1.05 * ds, 0.5 * sigma)
        weight = ds / (np.sqrt(2 * np.pi) * sigma_t)
        # downstream puffs: the tip breaks up into hotter and cooler parcels
        pphase = (
            self._pk[None, :] * s[:, None] - self._pk[None, :] * self._pc[None, :] * t + self._pph
        )
        puff = np.exp(
            (0.25 + 0.08 * wspeed)
            * np.minimum(u, 1.5) ** 1.5
            * np.sum(np.sin(pphase), axis=1)
            / 2.0
        )
        excess = excess_axis * puff * inten
        excess *= 1.0 / (1.0 + 0.4 * np.minimum(impact, 1.0))
        absorption = sp.absorption_per_m * np.sqrt(np.clip(excess / sp.core_excess_K, 0.0, 2.0))
        return FlameState(
            centers=centers,
            s=s,
            axis_t=axis_t,
            axis_a=axis_a,
            axis_b=axis_b,
            sigma_t=sigma_t,
            sigma_a=sigma_a,
            sigma_b=sigma_b,
            weight=weight,
            excess_K=excess,
            absorption_per_m=absorption,
            ambient_K=float(ambient_K),
            T_world_nozzle=T.copy(),
            length_m=float(L),
        )
