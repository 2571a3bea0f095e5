"""Temporal per-frame fits: each frame of a burn searched from the burn's other frames' fits.

A burn's frames (:func:`flamectl.flame.fuse.group_burns`) see one mean flame from one pose; from
frame to frame only turbulence and flicker change it. A frame's own search starts from the
paper's triangulated midpoint and a few depths along the side view's tip ray, and with its small
budget often ends in the basin of its best start. The temporal fit adds the fits of the burn's
nearest other frames (:data:`N_NEIGHBOURS`) as starts (:func:`flamectl.flame.fit.fit_views`
``starts``): they are scored against this frame's own silhouettes with the others, so a
neighbour's flame is kept only where it explains *this* frame better; the result is still this
frame's fit, not an average.

Modes (:data:`MODES`):

- ``off`` — every frame alone (the paper's per-frame fit);
- ``causal`` — frame ``k`` starts also from the fits of frames ``k−1 … k−N`` of its burn (their
  temporal fits): only earlier frames, what the mission can do in real time, frame by frame;
- ``smooth`` — offline, both ways: the causal pass first, then every frame is refitted from its
  own causal fit and the causal fits of its ``N`` nearest other frames before *and after* it.

A Gaussian tip prior centred on the other frames' median tip (a regulariser instead of starts)
was measured and dropped: on flamectl's simulator it made the per-frame fits worse (3-D IoU 0.465
→ 0.446, tip error 4.2 → 4.3 cm, causal) where the starts alone improve them (→ 0.496, 3.8 cm).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from flamectl.errors import ConfigError, FitError
from flamectl.flame.fit import FitResult, fit_views
from flamectl.flame.params import FitParams
from flamectl.flame.silhouette import ViewObservation
from flamectl.flame.width import WidthModel

MODES = ("off", "causal", "smooth")

N_NEIGHBOURS = 3
"""Other frames whose fits start a frame's search (the nearest in time): each is one more
objective evaluation among the starts, not a search of its own."""


def fit_burn_frames(
    frames: Sequence[Mapping[str, ViewObservation]],
    mode: str = "causal",
    params: FitParams | None = None,
    model: str = "arc",
    width_model: WidthModel | None = None,
) -> list[FitResult | FitError]:
    """Per-frame fits of one burn's ``frames`` (in time order) in ``mode`` (:data:`MODES`); a
    frame that cannot be fitted gets its FitError in its place (and starts no other frame)."""
    if mode not in MODES:
        msg = f"--temporal: expected one of {', '.join(MODES)}, got {mode!r}"
        raise ConfigError(msg)
    params = params or FitParams()
    out: list[FitResult | FitError] = []
    for k, views in enumerate(frames):
        earlier = range(k - 1, -1, -1) if mode != "off" else range(0)
        starts = _nearest(out, earlier)
        out.append(_fit(views, starts, params, model, width_model))
    if mode != "smooth":
        return out
    causal = list(out)
    smooth: list[FitResult | FitError] = []
    for k, views in enumerate(frames):
        own = causal[k]
        if isinstance(own, FitError):
            smooth.append(own)
            continue
        others = sorted((j for j in range(len(frames)) if j != k), key=lambda j: abs(j - k))
        starts = [own, *_nearest(causal, others)]
        smooth.append(_fit(views, starts, params, model, width_model))
    return smooth


def _nearest(fits: Sequence[FitResult | FitError], order: Sequence[int]) -> list[FitResult]:
    """The first :data:`N_NEIGHBOURS` successful fits among ``fits[j]`` for ``j`` in ``order``."""
    out: list[FitResult] = []
    for j in order:
        r = fits[j]
        if isinstance(r, FitResult):
            out.append(r)
            if len(out) == N_NEIGHBOURS:
                break
    return out


def _fit(
    views: Mapping[str, ViewObservation],
    starts: Sequence[FitResult],
    params: FitParams,
    model: str,
    width_model: WidthModel | None,
) -> FitResult | FitError:
    try:
        return fit_views(views, params, model, width_model, [r.model for r in starts])
    except FitError as err:
        return err
