"""Refinement objectives: how well rendered silhouettes match the observed ones.

An objective scores the rendered silhouettes of a candidate flame against the observations; the
search maximises it. ``iou`` is the paper's: the sum over views of IoU(observed flame, rendered),
counted over the pixels not ignored (the burner head). Register new objectives in
:data:`OBJECTIVES`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from flamectl.errors import ConfigError
from flamectl.flame import tube_jit
from flamectl.flame.outline import tube_runs, tube_runs_batch
from flamectl.flame.raster import Mask
from flamectl.flame.silhouette import ViewObservation
from flamectl.flame.viewset import ViewSet, union_sums_batch


class Objective(Protocol):
    """Scores rendered silhouettes (one per view, same order as the views); higher is better."""

    def __call__(self, rendered: Sequence[Mask]) -> float: ...


class SumIoU:
    """The paper's objective: Σ_views |I ∩ I_r| / |I ∪ I_r| over non-ignored pixels."""

    def __init__(self, views: Sequence[ViewObservation]) -> None:
        self.obs = [np.asarray(v.flame & v.valid, dtype=np.bool_) for v in views]
        self.valid = [v.valid for v in views]
        self.n_obs = [int(np.count_nonzero(o)) for o in self.obs]
        self._n_obs = np.asarray(self.n_obs, dtype=np.float64)
        self._tables: dict[int, tuple[ViewSet, NDArray[np.float64]]] = {}

    def per_view(self, rendered: Sequence[Mask]) -> list[float]:
        out = []
        for r, o, val, n in zip(rendered, self.obs, self.valid, self.n_obs, strict=True):
            rv = r & val
            inter = np.count_nonzero(rv & o)
            union = n + np.count_nonzero(rv) - inter
            out.append(inter / union if union else 0.0)
        return out

    def __call__(self, rendered: Sequence[Mask]) -> float:
        return float(sum(self.per_view(rendered)))

    def score_events(
        self, views: ViewSet, pos: NDArray[np.int64], sign: NDArray[np.int64]
    ) -> float:
        """The same sum from the renderer's coverage events (:func:`flamectl.flame.outline.tube_runs`),
        against prefix sums of the observations on the views' rasters (no image is drawn)."""
        inter, rend = views.union_sums(pos, sign, self._table(views))
        total = 0.0
        for i, n in enumerate(self.n_obs):
            union = n + rend[i] - inter[i]
            total += inter[i] / union if union > 0 else 0.0
        return total

    def _table(self, views: ViewSet) -> NDArray[np.float64]:
        key = id(views)
        hit = self._tables.get(key)
        if hit is None or hit[0] is not views:
            hit = (views, views.tables([self.obs, self.valid]))
            self._tables[key] = hit
        return hit[1]

    def score_events_batch(
        self, views: ViewSet, pos: NDArray[np.int64], sign: NDArray[np.int64], k: int
    ) -> NDArray[np.float64]:
        """:meth:`score_events` of ``k`` candidates at once (events offset by candidate, as
        :func:`flamectl.flame.outline.tube_runs_batch` gives): the scores (k,)."""
        inter, rend = union_sums_batch(views, pos, sign, self._table(views), k)
        union = self._n_obs + rend - inter
        iou = np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)
        out: NDArray[np.float64] = iou.sum(axis=1)
        return out

    def score_tubes(
        self, views: ViewSet, centers: NDArray[np.float64], radii: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """The scores (K,) of K tubes (``centers`` (K, N, 3) in {H}, ``radii`` (K, N), m; N >= 2,
        finite): the compiled scorer (:mod:`.tube_jit`) if available, else the numpy batch path
        (support-point hulls; the candidates it does not handle go through :func:`tube_runs`)."""
        if tube_jit.available():
            return tube_jit.score(centers, radii, views, self._table(views), self._n_obs)
        pos, sign, ok = tube_runs_batch(centers, radii, views)
        vals = self.score_events_batch(views, pos, sign, centers.shape[0])
        for j in np.flatnonzero(~ok):
            vals[j] = self.score_events(views, *tube_runs(centers[j], radii[j], views))
        return vals


ObjectiveFactory = Callable[[Sequence[ViewObservation]], Objective]

OBJECTIVES: dict[str, ObjectiveFactory] = {"iou": SumIoU}


def make_objective(name: str, views: Sequence[ViewObservation]) -> Objective:
    """The objective registered as ``name`` for these views."""
    try:
        factory = OBJECTIVES[name]
    except KeyError as err:
        msg = f"flame_fit.objective: unknown {name!r} (known: {', '.join(sorted(OBJECTIVES))})"
        raise ConfigError(msg) from err
    return factory(views)


def precision_iou(observed: NDArray[np.bool_], rendered: NDArray[np.bool_]) -> tuple[float, float]:
    """The spec's scores: precision |I ∩ I_r| / |I_r| and IoU |I ∩ I_r| / |I ∪ I_r| (0 if empty)."""
    inter = int(np.count_nonzero(observed & rendered))
    nr = int(np.count_nonzero(rendered))
    union = int(np.count_nonzero(observed)) + nr - inter
    return (inter / nr if nr else 0.0), (inter / union if union else 0.0)
