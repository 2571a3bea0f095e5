"""Manipulation planning: the nozzle pose whose predicted flame footprint is centred on the weed.

The flame is a tube (``center`` (N, 3), ``radius`` (N,) in {H}: the fits.jsonl pair, so any model
works) estimated at a known nozzle orientation ``R_odom_nozzle``. Wind and buoyancy act in the
world frame, so the estimate holds for that orientation: the planner keeps it and searches the
nozzle *position* only (the paper's "combined position of the centre of the weed and the flame
surface"). For each candidate nozzle height the footprint on the horizontal target plane (the
plant's top, or the ground) is computed once with the nozzle at the origin, and the nozzle is then
placed so that the footprint's centroid lands on the weed centre. Two footprint models:
``section`` (the tube's cross-section with the plane,
:func:`flamectl.flame.footprint.horizontal_section`) and ``heat`` (default,
:func:`flamectl.flame.footprint.heat_footprint`: the part of the flame that the ground stops is
spread over it); both live with the flame model in :mod:`flamectl.flame.footprint`. Heights are scored by

    coverage (share of the weed disk inside the footprint)
    − spill_weight · spill (share of the footprint outside the weed's box, less a margin)
    − neighbour_weight · share of the footprint on neighbouring plants (with a margin),

and the best one that is IK-feasible (within joint limits, with a margin, passing the torch
interlocks) and keeps the nozzle at least ``min_nozzle_height_m`` above the ground wins.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from flamectl.errors import FlamectlError
from flamectl.flame.footprint import (
    Footprint,
    extend_tube,
    heat_footprint,
    horizontal_section,
    penetration,
)
from flamectl.flame.tube import Tube
from flamectl.geometry.transforms import compose, invert, transform_from_rt

Array = NDArray[np.float64]
IkFn = Callable[[Array, Array | None], Array | None]
"""``ik(T_arm_ee, q_seed) -> q | None`` (the :class:`flamectl.hardware.interfaces.Arm` method)."""


class AimError(FlamectlError):
    """No feasible flaming pose (out of reach, too low, every candidate on a neighbour)."""


# -- geometry ------------------------------------------------------------------------------
def nozzle_rotation(azimuth_rad: float, tilt_rad: float, roll_rad: float = 0.0) -> Array:
    """``R_odom_nozzle`` (3, 3): +Z_H tilted ``tilt_rad`` from straight down toward ``azimuth_rad``.

    With roll 0, +Y_H is horizontal (to the left of the pointing direction) and +X_H completes the
    frame; ``roll_rad`` turns the nozzle about its own axis.
    """
    ca, sa = np.cos(azimuth_rad), np.sin(azimuth_rad)
    fwd = np.array([ca, sa, 0.0])
    z = np.sin(tilt_rad) * fwd + np.cos(tilt_rad) * np.array([0.0, 0.0, -1.0])
    y = np.array([-sa, ca, 0.0])
    x = np.cross(y, z)
    R0 = np.column_stack([x, y, z])
    cr, sr = np.cos(roll_rad), np.sin(roll_rad)
    Rz = np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]])
    return np.asarray(R0 @ Rz, dtype=np.float64)


def nominal_tube(length_m: float, r0_m: float = 0.008, r1_m: float = 0.03, n: int = 16) -> Tube:
    """A straight flame along +Z_H (planning before the torch is lit): radius r0 → r1 → round tip."""
    s = np.linspace(0.0, length_m, n)
    u = s / length_m
    r = r0_m + (r1_m - r0_m) * np.sin(np.pi * np.minimum(u, 0.999) * 0.75) / np.sin(0.75 * np.pi)
    r = np.where(u > 0.85, r * np.sqrt(np.clip((1 - u) / 0.15, 0.05, 1.0)), r)
    return Tube(np.column_stack([np.zeros(n), np.zeros(n), s]), r)


def mean_tube(tubes: Sequence[Tube]) -> Tube:
    """Point-wise median of tubes with the same number of samples (a robust mean flame)."""
    if not tubes:
        msg = "mean_tube: no tubes"
        raise ValueError(msg)
    n = tubes[0].center.shape[0]
    same = [t for t in tubes if t.center.shape[0] == n]
    C = np.median(np.stack([t.center for t in same]), axis=0)
    r = np.median(np.stack([t.radius for t in same]), axis=0)
    return Tube(C, r)


# -- the target ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Neighbour:
    """A plant to keep the flame off: centre (x, y) in odom and radius (m)."""

    xy: tuple[float, float]
    radius_m: float


@dataclass(frozen=True)
class AimTarget:
    """The weed: centre (x, y, z) in odom (z = the target plane), extent radius, neighbours, ground.

    ``region``: the convex outline (odom x, y, counter-clockwise or not) the flamed area should stay
    inside — the weed's detected bounding box carried onto the target plane; None: the disk of
    ``radius_m``. ``margin_m``: how far inside it the predicted footprint should stay (the heat
    spreads a little beyond the flame's isotherm; aiming is not perfect).
    """

    center: tuple[float, float, float]
    radius_m: float
    ground_z: float
    neighbours: tuple[Neighbour, ...] = ()
    region: tuple[tuple[float, float], ...] | None = None
    margin_m: float = 0.0


@dataclass(frozen=True)
class AimScore:
    coverage: float
    spill: float
    neighbour: float
    score: float


def score_footprint(
    fp: Footprint,
    offset_xy: Array,
    target: AimTarget,
    *,
    spill_weight: float = 4.0,
    neighbour_weight: float = 20.0,
    neighbour_margin_m: float = 0.03,
    coverage_radius_frac: float = 1.0,
) -> AimScore:
    """Score a footprint placed at nozzle (x, y) = ``offset_xy`` against the target."""
    if fp.empty:
        return AimScore(0.0, 1.0, 0.0, -1e9)
    P = fp.points + np.asarray(offset_xy, dtype=np.float64)[:2]
    c = np.asarray(target.center[:2])
    rw = max(target.radius_m * coverage_radius_frac, 1e-3)
    d = np.linalg.norm(P - c, axis=1)
    in_weed = d <= rw
    covered_area = float(np.count_nonzero(in_weed)) * fp.cell_m**2
    coverage = min(covered_area / (np.pi * rw * rw), 1.0)
    if target.region is not None:
        inside = polygon_depth(P, np.asarray(target.region, dtype=np.float64)) >= target.margin_m
    else:
        inside = d <= rw - target.margin_m
    spill = 1.0 - float(np.count_nonzero(inside)) / P.shape[0]
    on_nb = np.zeros(P.shape[0], dtype=bool)
    for nb in target.neighbours:
        on_nb |= np.linalg.norm(P - np.asarray(nb.xy), axis=1) <= nb.radius_m + neighbour_margin_m
    nbs = float(np.count_nonzero(on_nb)) / P.shape[0]
    return AimScore(coverage, spill, nbs, coverage - spill_weight * spill - neighbour_weight * nbs)


def polygon_depth(points: Array, polygon: Array) -> Array:
    """Signed distance (m) of points (N, 2) inside a convex polygon (K, 2): > 0 inside."""
    poly = np.asarray(polygon, dtype=np.float64)
    area2 = float(
        np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    )
    if area2 < 0:
        poly = poly[::-1]
    P = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    depth = np.full(P.shape[0], np.inf)
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        e = b - a
        n = np.array([-e[1], e[0]]) / max(float(np.linalg.norm(e)), 1e-12)  # inward for CCW
        depth = np.minimum(depth, (P - a) @ n)
    return depth


# -- the plan ------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class AimPlan:
    """A flaming pose.

    ``T_odom_nozzle``, ``T_arm_ee`` (4, 4); ``q`` (6,) joint angles; ``height_m`` nozzle height above
    the ground; ``footprint_center`` (2,) predicted footprint centroid in odom; ``margin_rad``
    smallest distance of a joint to its limit.
    """

    T_odom_nozzle: Array
    T_arm_ee: Array
    q: Array
    height_m: float
    footprint_center: Array
    footprint_area_m2: float
    score: AimScore
    margin_rad: float
    candidates: int = field(default=0)

    def to_record(self) -> dict[str, object]:
        return {
            "nozzle_odom": [round(float(v), 5) for v in self.T_odom_nozzle[:3, 3]],
            "nozzle_dir_odom": [round(float(v), 5) for v in self.T_odom_nozzle[:3, 2]],
            "height_m": round(self.height_m, 4),
            "q": [round(float(v), 5) for v in self.q],
            "footprint_center_odom": [round(float(v), 5) for v in self.footprint_center],
            "footprint_area_cm2": round(self.footprint_area_m2 * 1e4, 2),
            "coverage": round(self.score.coverage, 4),
            "spill": round(self.score.spill, 4),
            "neighbour_overlap": round(self.score.neighbour, 4),
            "joint_margin_deg": round(float(np.degrees(self.margin_rad)), 2),
        }


@dataclass(frozen=True)
class ArmModel:
    """What the planner needs of the arm: its IK, limits, where its base is, the nozzle mount."""

    ik: IkFn
    lower_rad: Array
    upper_rad: Array
    T_odom_arm: Array
    T_ee_nozzle: Array
    min_margin_rad: float = float(np.radians(3.0))
    check: Callable[[Array], bool] | None = None
    """``check(T_arm_ee)``: extra acceptance of a flange pose (e.g. the torch interlocks)."""

    def solve(
        self, T_odom_nozzle: Array, q_seed: Array | None
    ) -> tuple[Array, Array, float] | None:
        """(q, T_arm_ee, margin) reaching the nozzle pose with a joint margin, or None."""
        T_arm_ee = compose(invert(self.T_odom_arm), T_odom_nozzle, invert(self.T_ee_nozzle))
        if self.check is not None and not self.check(T_arm_ee):
            return None
        q = self.ik(T_arm_ee, q_seed)
        if q is None:
            return None
        q = np.asarray(q, dtype=np.float64)
        margin = float(np.min(np.minimum(q - self.lower_rad, self.upper_rad - q)))
        if margin < self.min_margin_rad:
            return None
        return q, T_arm_ee, margin


def plan_aim(
    tube: Tube,
    R_odom_nozzle: Array,
    target: AimTarget,
    arm: ArmModel,
    *,
    min_nozzle_height_m: float,
    max_nozzle_height_m: float = 0.6,
    height_step_m: float = 0.005,
    q_seed: Array | None = None,
    max_ik: int = 6,
    cell_m: float = 0.003,
    spill_weight: float = 4.0,
    model: str = "heat",
    extension: float = 0.0,
    min_penetration_m: float = 0.0,
    max_tip_reach_m: float | None = None,
) -> AimPlan:
    """The best IK-feasible nozzle position for the flame ``tube`` at orientation ``R_odom_nozzle``.

    The lowest reachable nozzle height above the weed (for this orientation) is found first by
    bisection on IK feasibility, so that the scored heights are all reachable; then the best
    ``max_ik`` candidates are solved in score order.

    ``max_tip_reach_m`` (the paper's "approach the weed centre with the flame tip"): only heights
    where the flame — continued by ``extension`` as its hot gas is — ends at the target plane are
    scored: its lowest point at least ``min_penetration_m`` and at most ``max_tip_reach_m`` below it
    (a depth, not a path length, so that a wind-bent flame is not left grazing the weed). A flame
    pushed deeper into the ground spreads over it far beyond its cross-section (a wall jet), which
    no footprint model predicts well. If no reachable height satisfies the band, every height is
    scored (a short flame from the highest reachable pose is better than none). Raises :class:`AimError` if no reachable height
    gives a footprint, or none of the candidates is reachable.
    """
    R = np.asarray(R_odom_nozzle, dtype=np.float64)
    h_lo = _lowest_height(
        tube, R, target, arm, min_nozzle_height_m, max_nozzle_height_m, q_seed, extension
    )

    def score(
        penetration_m: float, tip_reach_m: float | None
    ) -> list[tuple[float, float, Array, Footprint, AimScore]]:
        return _score_heights(
            tube,
            R,
            target,
            h_lo,
            max_nozzle_height_m,
            height_step_m,
            cell_m,
            spill_weight,
            model,
            extension,
            penetration_m,
            tip_reach_m,
        )

    cands = score(min_penetration_m, max_tip_reach_m)
    if not cands and max_tip_reach_m is not None:
        cands = score(0.0, None)  # no height puts the tip in the band: the old search
    if not cands:
        msg = (
            f"aim: the flame does not reach the target plane from any nozzle height in "
            f"[{min_nozzle_height_m:.2f}, {max_nozzle_height_m:.2f}] m above the ground"
        )
        raise AimError(msg)
    cands.sort(key=lambda c: -c[0])
    return _first_reachable(cands, R, target, arm, q_seed, max_ik)


def _lowest_height(
    tube: Tube,
    R: Array,
    target: AimTarget,
    arm: ArmModel,
    min_nozzle_height_m: float,
    max_nozzle_height_m: float,
    q_seed: Array | None,
    extension: float,
) -> float:
    """The lowest reachable nozzle height (m above the ground) above the weed, else above where
    the flame's tip is carried off (wind); AimError if neither is reachable."""
    h_lo = lowest_reachable_height(R, target, arm, min_nozzle_height_m, max_nozzle_height_m, q_seed)
    if h_lo is None:
        # the nozzle is not above the weed but where the flame's tip is carried off (wind)
        C = extend_tube(tube, extension).center @ R.T
        tip_xy = C[int(np.argmin(C[:, 2])), :2]
        h_lo = lowest_reachable_height(
            R, target, arm, min_nozzle_height_m, max_nozzle_height_m, q_seed, offset_xy=-tip_xy
        )
    if h_lo is None:
        msg = f"aim: no nozzle height in [{min_nozzle_height_m:.2f}, {max_nozzle_height_m:.2f}] m is reachable above the weed"
        raise AimError(msg)
    return h_lo


def _first_reachable(
    cands: Sequence[tuple[float, float, Array, Footprint, AimScore]],
    R: Array,
    target: AimTarget,
    arm: ArmModel,
    q_seed: Array | None,
    max_ik: int,
) -> AimPlan:
    """The first of the ``max_ik`` best-scored candidates (best first) the arm reaches."""
    tried = 0
    for sc_val, h, xy, fp, sc in cands:
        if tried >= max_ik:
            break
        if sc_val < -1e8:
            break
        T = transform_from_rt(R, [xy[0], xy[1], target.ground_z + h])
        tried += 1
        sol = arm.solve(T, q_seed)
        if sol is None:
            continue
        q, T_arm_ee, margin = sol
        return AimPlan(T, T_arm_ee, q, h, xy + fp.centroid, fp.area_m2, sc, margin, len(cands))
    msg = f"aim: none of the {tried} best flaming poses is reachable within joint limits"
    raise AimError(msg)


def _score_heights(
    tube: Tube,
    R: Array,
    target: AimTarget,
    h_lo: float,
    h_hi: float,
    step: float,
    cell_m: float,
    spill_weight: float,
    model: str,
    extension: float,
    min_penetration_m: float,
    max_tip_reach_m: float | None,
) -> list[tuple[float, float, Array, Footprint, AimScore]]:
    """(score, height, nozzle xy, footprint, AimScore) for the nozzle heights ``h_lo..h_hi``."""
    cz = float(target.center[2])
    reach_tube = extend_tube(tube, extension) if max_tip_reach_m is not None else tube
    cands: list[tuple[float, float, Array, Footprint, AimScore]] = []
    h = h_lo
    while h <= h_hi + 1e-9:
        nozzle_z = target.ground_z + h
        if max_tip_reach_m is not None:
            # tip-aiming: how deep the (extended) flame's lowest point gets below the target plane
            depth = (cz - nozzle_z) - float(np.min((reach_tube.center @ R.T)[:, 2]))
            if depth < min_penetration_m or depth > max_tip_reach_m:
                h += step
                continue
        elif min_penetration_m > 0 and penetration(tube, R, cz - nozzle_z) < min_penetration_m:
            h += step
            continue
        if model == "heat":
            fp = heat_footprint(tube, R, cz - nozzle_z, cell_m, extension)
        else:
            fp = horizontal_section(tube, R, cz - nozzle_z, cell_m)
        if not fp.empty:
            xy = np.asarray(target.center[:2]) - fp.centroid
            sc = score_footprint(fp, xy, target, spill_weight=spill_weight)
            cands.append((sc.score, h, xy, fp, sc))
        h += step
    return cands


def lowest_reachable_height(
    R: Array,
    target: AimTarget,
    arm: ArmModel,
    lo_m: float,
    hi_m: float,
    q_seed: Array | None,
    tol_m: float = 0.01,
    offset_xy: Array | None = None,
) -> float | None:
    """The lowest nozzle height above the ground (at the weed's x, y, orientation ``R``) that the
    arm reaches, to ``tol_m`` (bisection; feasibility taken as monotone in height there).
    ``offset_xy``: test there instead, this far from the weed's (x, y)."""
    off = np.zeros(2) if offset_xy is None else np.asarray(offset_xy, dtype=np.float64)[:2]

    def ok(h: float) -> bool:
        x, y = target.center[0] + off[0], target.center[1] + off[1]
        T = transform_from_rt(R, [x, y, target.ground_z + h])
        return arm.solve(T, q_seed) is not None

    if ok(lo_m):
        return lo_m
    top = None
    for h in np.linspace(lo_m, hi_m, 5)[1:]:
        if ok(float(h)):
            top = float(h)
            break
    if top is None:
        return None
    bottom = top - (hi_m - lo_m) / 4
    while top - bottom > tol_m:
        mid = 0.5 * (top + bottom)
        if ok(mid):
            top = mid
        else:
            bottom = mid
    return top


def choose_orientation(
    tube: Tube,
    target: AimTarget,
    arm: ArmModel,
    *,
    azimuth_rad: float,
    min_nozzle_height_m: float,
    tilts_deg: Sequence[float] = (30.0, 20.0, 40.0, 10.0, 50.0, 0.0),
    rolls_deg: Sequence[float] = (0.0, 180.0, 90.0, -90.0),
    q_seed: Array | None = None,
    accept: Callable[[Array, AimPlan], bool] | None = None,
) -> tuple[Array, AimPlan]:
    """A nozzle orientation from which ``tube`` can be aimed at the target, and that aim.

    Tilts (from straight down toward ``azimuth_rad``: away from the robot) and rolls are tried in
    order; the first orientation whose aim is feasible (and passes ``accept(R, plan)``, e.g. a
    check that a park pose exists too) wins.
    """
    last: Exception | None = None
    for tilt in tilts_deg:
        for roll in rolls_deg:
            R = nozzle_rotation(azimuth_rad, np.radians(tilt), np.radians(roll))
            try:
                plan = plan_aim(
                    tube,
                    R,
                    target,
                    arm,
                    min_nozzle_height_m=min_nozzle_height_m,
                    q_seed=q_seed,
                    max_ik=2,
                )
            except AimError as err:
                last = err
                continue
            if accept is None or accept(R, plan):
                return R, plan
    msg = f"aim: no nozzle orientation can flame the weed ({last})"
    raise AimError(msg)


def raised(plan_T: Array, dz_m: float, back_xy: Array | None = None) -> Array:
    """A nozzle pose moved up by ``dz_m`` (and horizontally by ``back_xy``), same orientation."""
    T = np.asarray(plan_T, dtype=np.float64).copy()
    T[2, 3] += dz_m
    if back_xy is not None:
        T[:2, 3] += np.asarray(back_xy, dtype=np.float64)[:2]
    return T
