"""Table I (flame estimation) and Table II (flaming trials).

Table I is *re-computed*: every fit's tube (its ``center``/``radius`` polyline, the spec's
model-independent volume) is rendered in every camera of its frame with the flame library's
silhouette renderer, and compared with the observed silhouette, the pixels whose temperature
exceeds the session's ``threshold_K`` (the paper's Def. 1). The fits' own ``score`` is never used
for the table (it is kept beside it in the per-frame CSV, for comparison).

Per view: precision ``|I ∩ I_r| / |I_r|`` (0 when the tube renders no pixel) and IoU
``|I ∩ I_r| / |I ∪ I_r|`` (1 when both are empty). Per frame: the mean over its views. Per table
cell: the mean over frames. Frames whose fit failed (an ``error`` record) are counted separately and
are not in the means.

Table II is read from each trial's ``result.json``; aborted trials are listed with their reason and
left out of the average row.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flamectl.errors import FlamectlError
from flamectl.geometry.camera import PinholeCamera
from flamectl.report.collect import Inputs, SessionInput, TrialInput

Mask = NDArray[np.bool_]
Renderer = Callable[[dict[str, Any], PinholeCamera, NDArray[np.float64]], Mask]

WIND_ORDER = ("light", "strong")
OVERALL = "overall"
_MODEL_ORDER = ("line", "arc")
MODEL_NAMES = {"line": "Straight line", "arc": "Circular arc"}


def model_title(model: str) -> str:
    return MODEL_NAMES.get(model, model)


def render_fit(
    rec: dict[str, Any], camera: PinholeCamera, T_cam_nozzle: NDArray[np.float64]
) -> Mask:
    """The fit's tube silhouette in ``camera`` (the flame library's model and renderer)."""
    from flamectl.flame.model import model_from_fit_record

    return model_from_fit_record(rec).silhouette(camera, T_cam_nozzle)


def observed_silhouette(temp_K: NDArray[np.floating], threshold_K: float) -> Mask:
    """Pixels hotter than the threshold (paper, Def. 1)."""
    return np.asarray(temp_K > threshold_K, dtype=np.bool_)


def mask_scores(observed: Mask, rendered: Mask) -> tuple[float, float]:
    """(precision ``|I∩I_r|/|I_r|``, IoU ``|I∩I_r|/|I∪I_r|``) of a rendered vs an observed mask."""
    inter = int(np.count_nonzero(observed & rendered))
    n_r = int(np.count_nonzero(rendered))
    union = int(np.count_nonzero(observed | rendered))
    precision = inter / n_r if n_r else 0.0
    iou = inter / union if union else 1.0
    return precision, iou


@dataclass(frozen=True)
class ViewScore:
    cam: str
    precision: float
    iou: float
    observed_px: int
    rendered_px: int


@dataclass(frozen=True)
class FrameScore:
    """One fit's re-computed scores. ``precision``/``iou``: means over ``views``."""

    session: str
    frame_id: str
    wind: str | None
    model: str
    views: tuple[ViewScore, ...]
    precision: float
    iou: float
    own_precision: float | None = None
    own_iou: float | None = None
    trial: str | None = None


@dataclass(frozen=True)
class FitFailure:
    session: str
    frame_id: str
    wind: str | None
    model: str
    error: str


@dataclass(frozen=True)
class Cell:
    n: int
    n_failed: int
    precision: float | None
    iou: float | None


@dataclass(eq=False)
class TableOne:
    """Mean precision and IoU per model × wind label. ``cells[(model, group)]``."""

    models: list[str]
    groups: list[str]
    cells: dict[tuple[str, str], Cell]
    scores: list[FrameScore] = field(default_factory=list)
    failures: list[FitFailure] = field(default_factory=list)
    n_unlabelled: int = 0

    def cell(self, model: str, group: str) -> Cell:
        return self.cells.get((model, group), Cell(0, 0, None, None))

    @property
    def shown_models(self) -> list[str]:
        """Rows to display: the models found, else the paper's two (empty), so the table's
        layout is always there."""
        return self.models or list(_MODEL_ORDER)


def _own(rec: dict[str, Any]) -> tuple[float | None, float | None]:
    sc = rec.get("score")
    if not isinstance(sc, dict) or not sc:
        return None, None
    try:
        p = [float(v["precision"]) for v in sc.values()]
        i = [float(v["iou"]) for v in sc.values()]
    except (KeyError, TypeError, ValueError):
        return None, None
    return float(np.mean(p)), float(np.mean(i))


def _order_models(models: set[str]) -> list[str]:
    first = [m for m in _MODEL_ORDER if m in models]
    return first + sorted(models - set(first))


def score_session(
    si: SessionInput, inputs: Inputs, render: Renderer = render_fit
) -> tuple[list[FrameScore], list[FitFailure]]:
    """Re-compute every fit of a session; unusable frames/views are recorded in ``inputs``."""
    scores: list[FrameScore] = []
    failures: list[FitFailure] = []
    if not si.fits:
        return scores, failures
    thr = si.session.threshold_K
    for frame in si.frames:
        recs = {m: fi.records[frame.id] for m, fi in si.fits.items() if frame.id in fi.records}
        if not recs:
            continue
        wind = si.wind_of(frame)
        ok = {m: r for m, r in recs.items() if "error" not in r}
        for m, r in recs.items():
            if "error" in r:
                failures.append(FitFailure(si.label, frame.id, wind, m, str(r["error"])))
        if not ok:
            continue
        cams = [c for c in frame.images if c in si.session.cameras and c in frame.T_cam_nozzle]
        if not cams:
            inputs.skip(si.path, f"frame {frame.id}: no view with both a camera and a pose")
            continue
        observed: dict[str, Mask] = {}
        try:
            for c in cams:
                observed[c] = observed_silhouette(frame.load_image(c), thr)
        except FlamectlError as err:
            inputs.skip(si.path, f"frame {frame.id} left out of Table I: {err}")
            continue
        for m, r in ok.items():
            views: list[ViewScore] = []
            try:
                for c in cams:
                    rendered = render(r, si.session.cameras[c], frame.T_cam_nozzle[c])
                    p, i = mask_scores(observed[c], rendered)
                    views.append(
                        ViewScore(c, p, i, int(observed[c].sum()), int(np.count_nonzero(rendered)))
                    )
            except (FlamectlError, ValueError) as err:
                inputs.skip(si.path, f"frame {frame.id}, model {m}: cannot render the fit: {err}")
                continue
            own_p, own_i = _own(r)
            scores.append(
                FrameScore(
                    session=si.label,
                    frame_id=frame.id,
                    wind=wind,
                    model=m,
                    views=tuple(views),
                    precision=float(np.mean([v.precision for v in views])),
                    iou=float(np.mean([v.iou for v in views])),
                    own_precision=own_p,
                    own_iou=own_i,
                    trial=si.trial,
                )
            )
    return scores, failures


def table_one(inputs: Inputs, render: Renderer = render_fit) -> TableOne:
    """Table I over every session in ``inputs`` (re-computed from fits and images)."""
    scores: list[FrameScore] = []
    failures: list[FitFailure] = []
    for si in inputs.sessions:
        s, f = score_session(si, inputs, render)
        scores.extend(s)
        failures.extend(f)
    return summarise(scores, failures)


def summarise(scores: list[FrameScore], failures: list[FitFailure]) -> TableOne:
    models = _order_models({s.model for s in scores} | {f.model for f in failures})
    labels = {s.wind for s in scores} | {f.wind for f in failures}
    extra = sorted(w for w in labels if w is not None and w not in WIND_ORDER)
    groups = [*WIND_ORDER, *extra, OVERALL]
    cells: dict[tuple[str, str], Cell] = {}
    for m in models:
        for g in groups:
            sel = [s for s in scores if s.model == m and (g == OVERALL or s.wind == g)]
            nf = sum(1 for f in failures if f.model == m and (g == OVERALL or f.wind == g))
            cells[(m, g)] = Cell(
                n=len(sel),
                n_failed=nf,
                precision=float(np.mean([s.precision for s in sel])) if sel else None,
                iou=float(np.mean([s.iou for s in sel])) if sel else None,
            )
    unl = {(s.session, s.frame_id) for s in scores if s.wind is None}
    return TableOne(models, groups, cells, scores, failures, len(unl))


# --- Table II -----------------------------------------------------------------------------


@dataclass(frozen=True)
class TrialRow:
    label: str
    index: int
    status: str
    precision: float | None
    center_offset_cm: float | None
    reason: str | None
    path: str


@dataclass(eq=False)
class TableTwo:
    """Per-trial precision and centre offset; ``avg_*`` over the ``ok`` trials only."""

    rows: list[TrialRow]
    avg_precision: float | None
    avg_center_offset_cm: float | None
    n_ok: int
    n_excluded: int


def _included(t: TrialInput) -> bool:
    return t.status == "ok" and t.precision is not None and t.center_offset_cm is not None


def table_two(trials: list[TrialInput]) -> TableTwo:
    rows = [
        TrialRow(t.label, t.index, t.status, t.precision, t.center_offset_cm, t.reason, str(t.path))
        for t in trials
    ]
    ok = [t for t in trials if _included(t)]
    return TableTwo(
        rows=rows,
        avg_precision=float(np.mean([t.precision for t in ok])) if ok else None,
        avg_center_offset_cm=float(np.mean([t.center_offset_cm for t in ok])) if ok else None,
        n_ok=len(ok),
        n_excluded=len(trials) - len(ok),
    )


def fmt_pct(v: float | None) -> str:
    return "—" if v is None else f"{100 * v:.1f}%"


def fmt_cm(v: float | None) -> str:
    return "—" if v is None else f"{v:.2f}"
