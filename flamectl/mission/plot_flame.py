"""The flame a base stop aims with, and when to estimate it again.

A stop's flame estimate (its parking burn) serves the stop's weeds while the flame it predicts and
the flame seen agree. Two measurements of each weed say when they stop agreeing, and the next weed
of the stop then waits for a new parking burn (:mod:`.plot_stop`; event ``flame_reestimate`` with
the reason, in the stop's and the plot's events):

- **miss**: the sighting burn's heat landed more than ``plot.resight_miss_m`` from where the plan
  meant it (:func:`miss_reason`);
- **wind**: the dwell's own fit of the flame (``aim_fit``, fitted after the retreat) is carried off
  by a changed wind — at the depth of its tip, its centre line lies more than
  ``plot.rewind_tip_m`` (plus twice the estimate's standard error at that many frames) from the
  predicted one horizontally, or its bend points ``plot.rewind_bend_deg`` away from the predicted
  bend (both bends at least ``plot.rewind_min_bend_m``) (:func:`wind_reason`).

Either way the old estimate's fits are of the old wind, so the new estimate is fitted without them.
A sighting that left **no hot spot** at all (the flame did not reach the weed as planned) has the
weed's own flame estimated again at once, before its dwell (:mod:`.plot_weed`).

The parking burn keeps its flame off the plants around (:func:`park_plants`): the crops' keep-out
grows by ``plot.crop_margin_m`` and by how far the last estimate's flame was carried sideways (the
parking pose is chosen for a straight nominal flame; in a strong wind the real one is not); where
no parking pose keeps that, the margin only (:func:`park_and_estimate`) — never less: the crop
margin holds for every burn, the parking burn included (a stop with no such pose falls back to the
plot's earlier estimate).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.config.schema import PlotConfig
from flamectl.mission.context import StageContext, StageError
from flamectl.mission.flame_estimate import FlameEstimate, estimate_flame
from flamectl.mission.localize import PlantLocation
from flamectl.mission.plot_map import PlotMap, as_location

Array = NDArray[np.float64]


@dataclass
class StopFlame:
    """The stop's flame estimate; ``stale`` is the reason to estimate it again before the next
    weed (None: it still serves), ``detail`` the measurement behind it."""

    estimate: FlameEstimate | None = None
    stale: str | None = None
    detail: dict[str, Any] = field(default_factory=dict)
    #: when ``estimate``'s parking burn was taken (mission clock, s; None: unknown)
    taken_t: float | None = None
    #: the base's yaw (odom, rad) at that parking burn (None: unknown)
    taken_yaw: float | None = None
    #: whether the last weed's sighting burn, aimed with ``estimate``, landed its heat within
    #: ``plot.resight_miss_m`` of where the plan meant it (the flame measured where it was used)
    confirmed: bool = False

    def mark(self, reason: str | None, **detail: Any) -> None:
        """Mark the estimate stale for ``reason`` (the first reason of a weed stands)."""
        if reason is not None and self.stale is None:
            self.stale = reason
            self.detail = detail


def miss_reason(miss_xy_m: ArrayLike | None, plot: PlotConfig) -> str | None:
    """``"miss"`` if the sighting's miss (odom x, y, m) is past ``plot.resight_miss_m``."""
    if miss_xy_m is None:
        return None
    n = float(np.hypot(*np.asarray(miss_xy_m, dtype=np.float64)[:2]))
    return "miss" if n > plot.resight_miss_m else None


@dataclass(frozen=True)
class WindCheck:
    """The dwell fit against the prediction at the depth of the fitted tip (odom axes, m):
    horizontal offsets of the predicted and the fitted centre line from the nozzle, their
    distance, the allowed distance and the angle between the two bends (rad; None if either bend
    is too small to have a direction)."""

    predicted_xy: Array
    fitted_xy: Array
    shift_m: float
    allowed_m: float
    turn_rad: float | None

    def to_record(self) -> dict[str, Any]:
        return {
            "predicted_xy_m": [round(float(v), 4) for v in self.predicted_xy],
            "fitted_xy_m": [round(float(v), 4) for v in self.fitted_xy],
            "shift_m": round(self.shift_m, 4),
            "allowed_m": round(self.allowed_m, 4),
            "turn_deg": None
            if self.turn_rad is None
            else round(float(np.degrees(self.turn_rad)), 1),
        }


def check_wind(
    predicted_center_odom: ArrayLike,
    fitted_tip_odom: ArrayLike,
    n_fits: int,
    tip_spread_h_m: float,
    plot: PlotConfig,
) -> WindCheck:
    """Compare the dwell's fitted tip (odom axes relative to the nozzle, (3,)) with the predicted
    centre line (odom axes relative to the nozzle, (N, 3)) at the tip's depth."""
    C = np.asarray(predicted_center_odom, dtype=np.float64).reshape(-1, 3)
    tip = np.asarray(fitted_tip_odom, dtype=np.float64).reshape(3)
    depth = -C[:, 2]
    k = int(np.searchsorted(np.maximum.accumulate(depth), -tip[2]))
    if k <= 0:
        pred = C[0, :2]
    elif k >= len(C):
        pred = C[-1, :2]
    else:
        d0, d1 = depth[k - 1], depth[k]
        f = 0.0 if d1 <= d0 else float(np.clip((-tip[2] - d0) / (d1 - d0), 0.0, 1.0))
        pred = (1 - f) * C[k - 1, :2] + f * C[k, :2]
    fit = tip[:2]
    shift = float(np.linalg.norm(fit - pred))
    allowed = plot.rewind_tip_m + 2.0 * tip_spread_h_m / float(np.sqrt(max(n_fits, 1)))
    turn = None
    if min(np.linalg.norm(pred), np.linalg.norm(fit)) >= plot.rewind_min_bend_m:
        a = float(np.arctan2(fit[1], fit[0]) - np.arctan2(pred[1], pred[0]))
        turn = abs((a + np.pi) % (2 * np.pi) - np.pi)
    return WindCheck(pred, fit, shift, allowed, turn)


def wind_reason(chk: WindCheck, plot: PlotConfig) -> str | None:
    """``"wind"`` if the dwell's fit shows a changed wind (see the module docstring)."""
    if chk.shift_m > chk.allowed_m:
        return "wind"
    if chk.turn_rad is not None and chk.turn_rad > np.radians(plot.rewind_bend_deg):
        return "wind"
    return None


def dwell_fit_tip(
    events: list[dict[str, Any]], min_iou: float, max_length_m: float
) -> tuple[Array, int] | None:
    """The dwell fit's tip in {H} of the flaming pose and how many pairs it rests on, from the
    weed's ``flame_fit_summary`` event of stage ``aim_fit``; None if the dwell fitted none, or
    none plausible (mean IoU under ``min_iou`` or longer than ``max_length_m``, as the estimate
    itself rejects: a flame spread on the ground fits badly)."""
    recs = [e for e in events if e.get("stage") == "aim_fit" and e.get("tip_nozzle") is not None]
    if not recs:
        return None
    r = recs[-1]
    if float(r.get("mean_iou") or 0.0) < min_iou or float(r.get("length_m") or 0.0) > max_length_m:
        return None
    return np.asarray(r["tip_nozzle"], dtype=np.float64), int(r.get("n_ok") or 1)


PARK_LEVELS = 2  # never below the crop margin: it holds for every burn
NO_PARK = "no safe parking pose"  # (flame_estimate's StageError for it)


def park_plants(
    pmap: PlotMap,
    here_xy: tuple[float, float],
    plot: PlotConfig,
    previous: FlameEstimate | None,
    *,
    level: int = 0,
    within_m: float = 1.5,
    pad_m: float = 0.03,
    default_bend_m: float = 0.15,
) -> list[PlantLocation]:
    """The plants a parking burn at ``here_xy`` must keep its flame off (see the module
    docstring); ``default_bend_m`` stands in for the sideways carry before any estimate.
    ``level`` (0 .. ``PARK_LEVELS`` - 1) relaxes the crops' keep-out where no parking pose keeps
    the full one: 0 the margin and the carry, 1 the margin only (never less)."""
    bend = float(np.hypot(*previous.center_rel[-1, :2])) if previous is not None else default_bend_m
    crop_extra = (plot.crop_margin_m + bend, plot.crop_margin_m)[level]
    out = []
    for p in pmap.plants:
        if float(np.hypot(p.xy[0] - here_xy[0], p.xy[1] - here_xy[1])) >= within_m:
            continue
        extra = crop_extra if p.kind == "crop" else 0.0
        out.append(as_location(p, pad_m + extra))
    return out


def park_and_estimate(
    ctx: StageContext,
    pmap: PlotMap,
    here_xy: tuple[float, float],
    plot: PlotConfig,
    previous: FlameEstimate | None,
    pool: FlameEstimate | None,
) -> FlameEstimate:
    """The parking burn's flame estimate (:func:`.flame_estimate.estimate_flame`, pooling
    ``pool``'s fits) with the widest crop keep-out (:func:`park_plants`) a parking pose keeps;
    its StageError if none does, or the fit fails."""
    last: StageError | None = None
    for level in range(PARK_LEVELS):
        near = park_plants(pmap, here_xy, plot, previous, level=level)
        try:
            return estimate_flame(ctx, "flame_fit", pmap.ground_z, near, pool)
        except StageError as err:
            if NO_PARK not in str(err):
                raise
            last = err
            ctx.ev.emit("park_keepout_relaxed", level=level + 1, reason=str(err))
    assert last is not None
    raise last
