"""Base stops of a plot: a set cover of the weeds by the arm's reachable footprints, then a tour.

A base pose (odom x, y, yaw) *reaches* a weed when the weed lies in the arm's flaming sector seen
from it: ``reach_m`` ± ``reach_band_m`` from the arm base, within ``bearing_rad`` of straight
ahead (the approach stage then corrects the pose to the weed's sweet spot). Candidate poses stand
on the walk lines (corridor centre lines between the rows) facing along them, plus four poses per
weed facing it; a candidate whose body footprint (:class:`~.plan_base.BodyShape`, as a shapely
rectangle) touches a plant is dropped. The greedy set cover picks the candidate reaching the most
weeds not yet covered (ties: the one whose weeds lie nearest the sweet-spot ring ``reach_m`` —
the arm reaches them from the stop without a step of the base — plus a tenth of the walk from the
last pick), and the tour orders the stops
from the robot's start: an open path from networkx's greedy TSP on the complete graph with a dummy
node that closes the cycle back to the start (``start`` ↔ dummy costs 0, every other ↔ dummy the
same large constant, so the cheapest cycle is the shortest open path from ``start``), improved by
2-opt; a leg costs its length or its turn, whichever takes longer.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import networkx as nx
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist
from shapely.geometry import Point, Polygon
from shapely.ops import unary_union

from flamectl.mission.plan_base import BodyShape

Array = NDArray[np.float64]

#: A turn on the spot costs like this many metres of walk per radian (Spot's 0.5 m/s over its
#: 0.8 rad/s yaw rate, hardware/sim/base.py; both at once when it turns while walking).
TURN_M_PER_RAD = 0.625
#: Among stops reaching as many weeds, metres of ring error traded for one metre of walk.
RING_PER_WALK = 0.1


@dataclass(frozen=True)
class Stop:
    """A base stop: ``pose`` (x, y, yaw) in odom (m, rad), the weed ids flamed from it."""

    index: int
    pose: tuple[float, float, float]
    weeds: tuple[str, ...]

    def to_record(self) -> dict[str, object]:
        return {
            "index": self.index,
            "pose": [round(v, 4) for v in self.pose],
            "weeds": list(self.weeds),
        }

    @classmethod
    def from_record(cls, rec: dict[str, object]) -> Stop:
        pose = [float(v) for v in rec["pose"]]  # type: ignore[attr-defined]
        return cls(int(rec["index"]), (pose[0], pose[1], pose[2]), tuple(rec["weeds"]))  # type: ignore[arg-type, call-overload]


@dataclass(frozen=True)
class Reach:
    """The arm's flaming sector from the body: ``arm_xy`` (body frame), ``reach_m`` ahead of it."""

    arm_xy: tuple[float, float]
    reach_m: float = 0.52
    reach_band_m: float = 0.2
    bearing_rad: float = 1.1

    def covers(self, poses: Array, points: Array) -> NDArray[np.bool_]:
        """(N poses, M points): whether each point lies in each pose's :meth:`sector`."""
        P = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        Q = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        c, s = np.cos(P[:, 2]), np.sin(P[:, 2])
        ax = P[:, 0] + c * self.arm_xy[0] - s * self.arm_xy[1]
        ay = P[:, 1] + s * self.arm_xy[0] + c * self.arm_xy[1]
        dx, dy = Q[None, :, 0] - ax[:, None], Q[None, :, 1] - ay[:, None]
        r = np.hypot(dx, dy)
        fwd = c[:, None] * dx + s[:, None] * dy
        side = -s[:, None] * dx + c[:, None] * dy
        bearing = np.abs(np.arctan2(side, fwd))
        return (np.abs(r - self.reach_m) <= self.reach_band_m) & (bearing <= self.bearing_rad)

    def ring_error(self, poses: Array, points: Array) -> Array:
        """(N poses, M points): |distance from the arm base − ``reach_m``| (m)."""
        P = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        Q = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        c, s = np.cos(P[:, 2]), np.sin(P[:, 2])
        ax = P[:, 0] + c * self.arm_xy[0] - s * self.arm_xy[1]
        ay = P[:, 1] + s * self.arm_xy[0] + c * self.arm_xy[1]
        r = np.hypot(Q[None, :, 0] - ax[:, None], Q[None, :, 1] - ay[:, None])
        return np.asarray(np.abs(r - self.reach_m), dtype=np.float64)

    def sector(self, pose: tuple[float, float, float], n: int = 9) -> Polygon:
        x, y, yaw = pose
        c, s = np.cos(yaw), np.sin(yaw)
        ax = x + c * self.arm_xy[0] - s * self.arm_xy[1]
        ay = y + s * self.arm_xy[0] + c * self.arm_xy[1]
        a = yaw + np.linspace(-self.bearing_rad, self.bearing_rad, n)
        r0, r1 = self.reach_m - self.reach_band_m, self.reach_m + self.reach_band_m
        outer = np.column_stack([ax + r1 * np.cos(a), ay + r1 * np.sin(a)])
        inner = np.column_stack([ax + r0 * np.cos(a[::-1]), ay + r0 * np.sin(a[::-1])])
        return Polygon(np.vstack([outer, inner]))


def feet_clear(
    poses: Array, plants: Sequence[tuple[Array, float]], body: BodyShape
) -> NDArray[np.bool_]:
    """Which poses (N, 3) keep every foot (with its clearance) off every plant disk: the
    vectorised :func:`body_polygon` test (a k-d tree over the plant centres)."""
    P = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    if not plants or P.shape[0] == 0:
        return np.ones(P.shape[0], dtype=bool)
    xy = np.array([p[0][:2] for p in plants], dtype=np.float64)
    rad = np.array([p[1] for p in plants], dtype=np.float64)
    tree = cKDTree(xy)
    c, s = np.cos(P[:, 2]), np.sin(P[:, 2])
    ok = np.ones(P.shape[0], dtype=bool)
    r_foot = body.foot_radius_m + body.clearance_m
    for fx, fy in body.feet:
        F = np.column_stack([P[:, 0] + c * fx - s * fy, P[:, 1] + s * fx + c * fy])
        for i, near in enumerate(tree.query_ball_point(F, r_foot + float(rad.max()))):
            if near and np.any(np.hypot(*(xy[near] - F[i]).T) < r_foot + rad[near]):
                ok[i] = False
    return ok


def body_polygon(pose: tuple[float, float, float], body: BodyShape) -> Polygon:
    """What of the base must keep clear of plants at ``pose`` (odom): its feet with their
    clearance (plants of the plot stay below the belly; :meth:`BodyShape.covers`)."""
    x, y, yaw = pose
    c, s = np.cos(yaw), np.sin(yaw)
    r = body.foot_radius_m + body.clearance_m
    feet = [Point(x + c * fx - s * fy, y + s * fx + c * fy).buffer(r, 8) for fx, fy in body.feet]
    return unary_union(feet)


def walk_lines(rows: Sequence[tuple[tuple[float, float], tuple[float, float]]]) -> list[Array]:
    """Corridor centre lines (each (2, 2) odom x, y) between neighbouring rows; a single row has
    one 0.75 m to each side."""
    segs = [np.asarray(r, dtype=np.float64) for r in rows]
    if not segs:
        return []
    if len(segs) == 1:
        a, b = segs[0]
        d = (b - a) / max(float(np.linalg.norm(b - a)), 1e-9)
        nrm = np.array([-d[1], d[0]])
        return [segs[0] + 0.75 * nrm, segs[0] - 0.75 * nrm]
    mids = sorted(segs, key=lambda s: float(np.mean(s[:, 1])))
    out = []
    for s0, s1 in itertools.pairwise(mids):
        # pair the endpoints so the segments run the same way
        if np.linalg.norm(s0[0] - s1[0]) > np.linalg.norm(s0[0] - s1[1]):
            s1 = s1[::-1]
        out.append(0.5 * (s0 + s1))
    return out


def candidate_poses(
    weeds_xy: Array, lines: Sequence[Array], reach: Reach, step_m: float = 0.1
) -> list[tuple[float, float, float]]:
    """Poses on the walk lines (both directions) and four facing each weed."""
    out: list[tuple[float, float, float]] = []
    for ln0 in lines:
        for off in (0.0, 0.15, -0.15):
            a, b = ln0
            d = (b - a) / max(float(np.linalg.norm(b - a)), 1e-9)
            a, b = a + off * np.array([-d[1], d[0]]), b + off * np.array([-d[1], d[0]])
            L = float(np.linalg.norm(b - a))
            yaw = float(np.arctan2(b[1] - a[1], b[0] - a[0]))
            for s in np.arange(-0.8, L + 0.05, step_m):
                p = a + (b - a) * (s / max(L, 1e-9))
                out.append((float(p[0]), float(p[1]), yaw))
                out.append(
                    (float(p[0]), float(p[1]), float(np.arctan2(-np.sin(yaw), -np.cos(yaw))))
                )
    d = reach.arm_xy[0] + reach.reach_m
    for w in np.asarray(weeds_xy, dtype=np.float64).reshape(-1, 2):
        for yaw in (0.0, np.pi, 0.5 * np.pi, -0.5 * np.pi):
            out.append((float(w[0] - d * np.cos(yaw)), float(w[1] - d * np.sin(yaw)), float(yaw)))
    return out


def plan_stops(
    weeds: dict[str, Array],
    plants: Sequence[tuple[Array, float]],
    rows: Sequence[tuple[tuple[float, float], tuple[float, float]]],
    reach: Reach,
    start: tuple[float, float, float],
    body: BodyShape | None = None,
) -> tuple[list[Stop], list[str]]:
    """The stops in tour order and the weed ids no stop reaches (see the module docstring).

    ``weeds``: id → odom (x, y); ``plants``: every plant's (odom x, y) and canopy radius (m), the
    weeds included (the body keeps clear of all of them)."""
    body = body or BodyShape()
    ids = list(weeds)
    if not ids:
        return [], []
    W = np.array([weeds[i][:2] for i in ids], dtype=np.float64)
    cands = candidate_poses(W, walk_lines(rows), reach)
    C = np.array(cands, dtype=np.float64).reshape(-1, 3)
    C = C[feet_clear(C, plants, body)]
    cands = [(float(a), float(b), float(c)) for a, b, c in C]
    cover = reach.covers(C, W)
    ring = reach.ring_error(C, W)
    left = np.ones(len(ids), dtype=bool)
    picks: list[tuple[int, np.ndarray]] = []
    last = np.array(start[:2])
    cxy = np.array([c[:2] for c in cands]).reshape(-1, 2)
    while left.any():
        gain = (cover & left).sum(axis=1)
        if gain.size == 0 or gain.max() == 0:
            break
        best = np.flatnonzero(gain == gain.max())
        # ties: the weeds nearest the arm's sweet-spot ring (reached by the arm from the stop,
        # no step of the base), then the shorter walk from the last pick
        score = ring[best][:, left].sum(axis=1, where=cover[best][:, left])
        score = score + RING_PER_WALK * np.linalg.norm(cxy[best] - last, axis=1)
        k = int(best[np.argmin(score)])
        got = cover[k] & left
        picks.append((k, got))
        left &= ~got
        last = cxy[k]
    # weeds no sector reaches join the nearest stop (the approach plans its own base pose)
    for i in np.flatnonzero(left):
        if not picks:
            break
        j = int(np.argmin([np.linalg.norm(cxy[k] - W[i]) for k, _ in picks]))
        if np.linalg.norm(cxy[picks[j][0]] - W[i]) < 1.5:
            picks[j][1][i] = True
            left[i] = False
    unreachable = [ids[i] for i in np.flatnonzero(left)]
    order = tour([start, *(cands[k] for k, _ in picks)], TURN_M_PER_RAD)
    stops = []
    for n, j in enumerate(order):
        k, got = picks[j]
        # the stop's weeds nearest-neighbour ordered from the stop
        wi = list(np.flatnonzero(got))
        wi.sort(key=lambda i: float(np.linalg.norm(W[i] - cxy[k])))
        stops.append(Stop(n, cands[k], tuple(ids[i] for i in wi)))
    return stops, unreachable


def tour(points: Sequence[Sequence[float]], yaw_m_per_rad: float = 0.0) -> list[int]:
    """Visiting order of ``points[1:]`` (indices into them) on a short open path from
    ``points[0]`` (see the module docstring). Points are (x, y) or (x, y, yaw); a leg costs its
    length or, if longer, its turn × ``yaw_m_per_rad`` (Spot turns while it walks)."""
    P = np.asarray([tuple(p) + (0.0,) * (3 - len(p)) for p in points], dtype=np.float64)
    n = len(P) - 1
    if n <= 1:
        return list(range(n))
    D = cdist(P[:, :2], P[:, :2])
    turn = np.abs(np.angle(np.exp(1j * (P[:, None, 2] - P[None, :, 2]))))
    D = np.maximum(D, yaw_m_per_rad * turn)
    big = 10.0 * float(D.max()) + 1.0
    G = nx.Graph()
    for i in range(n + 1):
        for j in range(i + 1, n + 1):
            G.add_edge(i, j, weight=float(D[i, j]))
    dummy = n + 1
    G.add_edge(dummy, 0, weight=0.0)
    for i in range(1, n + 1):
        G.add_edge(dummy, i, weight=big)
    cycle = nx.approximation.greedy_tsp(G, source=0)
    path = cycle[:-1]  # a cycle starting and ending at 0
    k = path.index(dummy)
    path = path[k + 1 :] + path[:k]  # dummy removed: an open path with 0 at one end
    if path[0] != 0:
        path = path[::-1]
    path = _two_opt(np.asarray(path), D)
    return [int(i) - 1 for i in path[1:]]


def _two_opt(path: NDArray[np.int_], D: Array) -> NDArray[np.int_]:
    """2-opt on an open path with a fixed first node: reverse ``path[i..j]`` while that shortens
    it (the greedy tour's long legs back across the plot are what this removes)."""
    p = path.copy()
    n = len(p)
    for _ in range(4 * n):
        best, bi, bj = -1e-9, 0, 0
        for i in range(1, n - 1):
            j = np.arange(i + 1, n)
            nxt = np.where(j + 1 < n, p[np.minimum(j + 1, n - 1)], -1)
            old = D[p[i - 1], p[i]] + np.where(nxt >= 0, D[p[j], np.maximum(nxt, 0)], 0.0)
            new = D[p[i - 1], p[j]] + np.where(nxt >= 0, D[p[i], np.maximum(nxt, 0)], 0.0)
            gain = new - old
            m = int(np.argmin(gain))
            if gain[m] < best:
                best, bi, bj = float(gain[m]), i, int(j[m])
        if bj == 0:
            break
        p[bi : bj + 1] = p[bi : bj + 1][::-1].copy()
    return p
