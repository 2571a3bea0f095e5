"""Temporal per-frame fits: each frame of a burn fitted with the burn's other frames as its prior.

A burn's frames (:func:`flamectl.flame.fuse.group_burns`) see one mean flame from one pose; from
frame to frame only turbulence and flicker change it. A single frame leaves the tip's depth along
the side camera's line of sight weakly determined (the end-effector camera often does not see
the tip), so a frame's own fit slips along that ray by many centimetres while the flame itself
moves by a few. The temporal fit of a frame therefore searches with

- the other frames' fits as extra **starts** (:func:`flamectl.flame.fit.fit_views` ``starts``),
- a Gaussian **tip prior** (:class:`flamectl.flame.problem.TipPrior`, a regulariser of the whole
  search): centred on the median of the other frames' tips, with the standard deviation of one
  frame's tip about the burn's mean flame, ``σ² = σ_f² + (σ_f² + s²)/k`` per {H} axis: the
  frame-to-frame flicker :data:`FLICKER_STD_M` plus the uncertainty of a median of ``k`` frames
  whose fitted tips scatter by ``s``. A frame whose silhouettes clearly disagree with the prior
  still moves away from it (the prior costs 1 % IoU per view at one σ).

Modes (:data:`MODES`):

- ``off`` — every frame alone (the paper's per-frame fit);
- ``causal`` — frame ``k`` uses only frames ``< k`` of its burn (their temporal fits): what the
  mission can do in real time, frame by frame;
- ``smooth`` — offline, both ways: the causal pass first, then every frame is refitted with the
  prior and starts from all the *other* frames' causal fits (a fixed-interval smoother).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from flamectl.errors import ConfigError, FitError
from flamectl.flame.fit import FitResult, fit_views
from flamectl.flame.params import FitParams
from flamectl.flame.problem import TipPrior
from flamectl.flame.silhouette import ViewObservation
from flamectl.flame.width import WidthModel

Array = NDArray[np.float64]

MODES = ("off", "causal", "smooth")

FLICKER_STD_M = 0.03
"""Frame-to-frame standard deviation (m, per axis) of a torch flame's tip about its mean at one
pose: the visible length flickers by 5–10 % of a 0.2–0.6 m flame and the tip wobbles laterally
by 1–3 cm (turbulent puffing at 5–15 Hz, sampled at 8.7 Hz: every frame an independent draw)."""

MAX_PRIOR_STARTS = 3
"""Other frames' fits used as starts (the nearest in time): more cost evaluations, little gain."""


def tip_prior(tips: Array) -> TipPrior | None:
    """The prior of a frame's tip from other frames' fitted tips (k, 3) in {H}; None if k = 0."""
    t = np.asarray(tips, dtype=np.float64).reshape(-1, 3)
    k = t.shape[0]
    if k == 0:
        return None
    centre = np.median(t, axis=0)
    s2 = ((t - centre) ** 2).sum(axis=0) / (k - 1) if k > 1 else np.zeros(3)
    var = FLICKER_STD_M**2 + (FLICKER_STD_M**2 + s2) / k
    return TipPrior(centre, np.sqrt(var))


def _fit(
    views: Mapping[str, ViewObservation],
    others: Sequence[FitResult],
    params: FitParams,
    model: str,
    width_model: WidthModel | None,
    own: FitResult | None = None,
) -> FitResult:
    prior = tip_prior(np.array([r.model.tip for r in others]))
    starts = [r.model for r in others[-MAX_PRIOR_STARTS:]]
    if own is not None:
        starts.append(own.model)
    return fit_views(views, params, model, width_model, starts, prior)


def fit_burn_frames(
    frames: Sequence[Mapping[str, ViewObservation]],
    mode: str = "causal",
    params: FitParams | None = None,
    model: str = "arc",
    width_model: WidthModel | None = None,
) -> list[FitResult | FitError]:
    """Per-frame fits of one burn's ``frames`` (in time order) in ``mode`` (:data:`MODES`); a
    frame that cannot be fitted gets its FitError in its place (and is no prior for others)."""
    if mode not in MODES:
        msg = f"--temporal: expected one of {', '.join(MODES)}, got {mode!r}"
        raise ConfigError(msg)
    params = params or FitParams()
    out: list[FitResult | FitError] = []
    for views in frames:
        done = [r for r in out if isinstance(r, FitResult)] if mode != "off" else []
        try:
            out.append(_fit(views, done, params, model, width_model))
        except FitError as err:
            out.append(err)
    if mode != "smooth":
        return out
    causal = list(out)
    smooth: list[FitResult | FitError] = []
    fitted = {j: r for j, r in enumerate(causal) if isinstance(r, FitResult)}
    for i, views in enumerate(frames):
        own = fitted.get(i)
        if own is None:
            smooth.append(causal[i])
            continue
        # the others, nearest in time last (the last ones are the starts)
        others = [fitted[j] for j in sorted(set(fitted) - {i}, key=lambda j: -abs(j - i))]
        smooth.append(_fit(views, others, params, model, width_model, own))
    return smooth
