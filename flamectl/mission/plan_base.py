"""Base planning: an SE(2) stand-off pose from which the weed lies in the arm's flaming workspace.

The flaming workspace is summarised by a *sweet spot*: the horizontal distance ``reach_m`` from the
arm base, straight ahead of the body, at which a weed can be flamed with the nominal flame (see
:func:`sweet_spot`, which asks the aim planner — and so the arm's IK, joint limits and minimum nozzle
height — for the middle of the feasible range). The base goal puts the weed there: facing the
weed, the body origin sits at ``weed − R(yaw) (T_body_arm.xy + (reach_m, 0))``.

The approach direction starts at the bearing from the robot's current position to the weed and
turns in steps to either side until no foot of the robot stands on or next to a plant (nor the body
over a plant taller than its belly, :class:`BodyShape`) and the line from the arm to the weed passes
no other plant closer than ``corridor_m``; the candidate needing the shortest walk among the first
feasible bearings wins.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.errors import FlamectlError
from flamectl.hardware.interfaces import Pose2D

Array = NDArray[np.float64]


class PlanningError(FlamectlError):
    """No stand-off pose: every approach direction is blocked by plants."""


@dataclass(frozen=True)
class BodyShape:
    """What of the base touches plants: its feet (and, for plants taller than the belly, the body).

    Spot: body 1.1 × 0.5 m about the body origin, the belly ~0.3 m above the ground when standing,
    feet ~0.3 m ahead/behind and ~0.17 m to the sides of the origin. A plant must stay
    ``clearance_m`` away from every foot; a plant taller than ``belly_m`` also from the body outline.
    """

    front_m: float = 0.55
    back_m: float = 0.55
    half_width_m: float = 0.25
    feet: tuple[tuple[float, float], ...] = (
        (0.32, 0.17),
        (0.32, -0.17),
        (-0.32, 0.17),
        (-0.32, -0.17),
    )
    foot_radius_m: float = 0.08
    belly_m: float = 0.30
    clearance_m: float = 0.08

    def covers(self, pose: Pose2D, xy: Array, radius_m: float = 0.0, height_m: float = 0.0) -> bool:
        """Whether a plant (centre ``xy``, radius, height) is too close to the base at ``pose``."""
        c, s = np.cos(pose.yaw), np.sin(pose.yaw)
        d = np.asarray(xy, dtype=np.float64)[:2] - [pose.x, pose.y]
        lx, ly = c * d[0] + s * d[1], -s * d[0] + c * d[1]
        m = self.clearance_m + radius_m
        for fx, fy in self.feet:
            if np.hypot(lx - fx, ly - fy) <= self.foot_radius_m + m:
                return True
        if height_m > self.belly_m:
            return bool(
                -self.back_m - m <= lx <= self.front_m + m and abs(ly) <= self.half_width_m + m
            )
        return False


@dataclass(frozen=True)
class Plant:
    """A plant known in odom: centre (x, y), radius and height above the ground (m)."""

    xy: tuple[float, float]
    radius_m: float
    height_m: float = 0.0


@dataclass(frozen=True)
class BaseGoal:
    """The chosen pose, the weed's planned position in the arm frame, the candidates rejected."""

    pose: Pose2D
    weed_in_arm: tuple[float, float]
    bearing_offset_deg: float
    rejected: int

    def to_record(self) -> dict[str, object]:
        return {
            "goal": {
                "x": round(self.pose.x, 4),
                "y": round(self.pose.y, 4),
                "yaw": round(self.pose.yaw, 4),
            },
            "weed_in_arm": [round(v, 4) for v in self.weed_in_arm],
            "bearing_offset_deg": self.bearing_offset_deg,
            "rejected": self.rejected,
        }


def goal_for_bearing(
    weed_xy: Array, yaw: float, arm_xy: Array, reach_m: float, lateral_m: float = 0.0
) -> Pose2D:
    """The body pose facing ``yaw`` that puts the weed at (reach, lateral) ahead of the arm base."""
    c, s = np.cos(yaw), np.sin(yaw)
    off = np.asarray(arm_xy, dtype=np.float64) + [reach_m, lateral_m]
    x = float(weed_xy[0] - (c * off[0] - s * off[1]))
    y = float(weed_xy[1] - (s * off[0] + c * off[1]))
    return Pose2D(x, y, float(np.arctan2(s, c)), "odom")


def weed_in_arm(pose: Pose2D, weed_xy: Array, arm_xy: Array) -> tuple[float, float]:
    """The weed's (x, y) in the arm base frame (planar) for a body pose."""
    c, s = np.cos(pose.yaw), np.sin(pose.yaw)
    d = np.asarray(weed_xy, dtype=np.float64)[:2] - [pose.x, pose.y]
    bx, by = c * d[0] + s * d[1], -s * d[0] + c * d[1]
    return float(bx - arm_xy[0]), float(by - arm_xy[1])


def _segment_distance(p: Array, a: Array, b: Array) -> float:
    ab = b - a
    t = float(np.clip(np.dot(p - a, ab) / max(float(np.dot(ab, ab)), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


def plan_base(
    weed_xy: ArrayLike,
    current: Pose2D,
    plants: Sequence[Plant],
    *,
    arm_xy: ArrayLike,
    reach_m: float,
    body: BodyShape | None = None,
    corridor_m: float = 0.0,
    step_deg: float = 15.0,
    max_turn_deg: float = 180.0,
    weed_radius_m: float = 0.0,
) -> BaseGoal:
    """Choose the stand-off pose (see the module docstring). ``plants`` may include the weed itself
    (a plant within 1 cm of ``weed_xy`` is taken to be it)."""
    body = body or BodyShape()
    w = np.asarray(weed_xy, dtype=np.float64)[:2]
    arm = np.asarray(arm_xy, dtype=np.float64)[:2]
    others = [p for p in plants if np.linalg.norm(np.asarray(p.xy) - w) > 0.01]
    bearing = float(np.arctan2(w[1] - current.y, w[0] - current.x))
    offsets = [0.0]
    k = 1
    while k * step_deg <= max_turn_deg + 1e-9:
        offsets += [k * step_deg, -k * step_deg]
        k += 1
    rejected = 0
    feasible: list[tuple[float, float, Pose2D]] = []
    for off in offsets:
        yaw = bearing + np.radians(off)
        pose = goal_for_bearing(w, yaw, arm, reach_m)
        blocked = body.covers(pose, w, weed_radius_m) or any(
            body.covers(pose, np.asarray(p.xy), p.radius_m, p.height_m) for p in others
        )
        if not blocked and corridor_m > 0:
            c, s = np.cos(yaw), np.sin(yaw)
            arm_odom = np.array(
                [pose.x + c * arm[0] - s * arm[1], pose.y + s * arm[0] + c * arm[1]]
            )
            blocked = any(
                _segment_distance(np.asarray(p.xy), arm_odom, w) < corridor_m + p.radius_m
                for p in others
            )
        if blocked:
            rejected += 1
            continue
        walk = float(np.hypot(pose.x - current.x, pose.y - current.y))
        feasible.append((abs(off), walk, pose))
        if len(feasible) >= 3:
            break
    if not feasible:
        msg = f"base planning: every approach to the weed at ({w[0]:.2f}, {w[1]:.2f}) is blocked by plants"
        raise PlanningError(msg)
    # among the first few feasible bearings, the shortest walk (ties: the smaller turn)
    off, _, pose = min(feasible, key=lambda f: (round(f[1], 2), f[0]))
    sign = 1.0 if np.sin(pose.yaw - bearing) >= 0 else -1.0
    return BaseGoal(pose, weed_in_arm(pose, w, arm), sign * off, rejected)


def sweet_spot(
    feasible: Callable[[float], bool],
    *,
    lo_m: float = 0.25,
    hi_m: float = 0.75,
    step_m: float = 0.05,
) -> float:
    """The middle of the longest run of reach distances ``r`` (arm frame, ahead) with ``feasible(r)``.

    ``feasible`` is typically "the aim planner finds a pose for a weed at (r, 0) with the nominal
    flame". Raises PlanningError if no distance works.
    """
    rs = np.round(np.arange(lo_m, hi_m + 1e-9, step_m), 9)
    ok = [bool(feasible(float(r))) for r in rs]
    best: tuple[int, int] | None = None
    i = 0
    while i < len(rs):
        if ok[i]:
            j = i
            while j + 1 < len(rs) and ok[j + 1]:
                j += 1
            if best is None or (j - i) > (best[1] - best[0]):
                best = (i, j)
            i = j + 1
        else:
            i += 1
    if best is None:
        msg = f"base planning: the arm cannot flame a weed at any distance in [{lo_m}, {hi_m}] m"
        raise PlanningError(msg)
    return float((rs[best[0]] + rs[best[1]]) / 2)
