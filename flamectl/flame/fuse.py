"""Burn fusion: one flame fitted jointly to all the frames of a burn, and the burn's spread.

A *burn* is the run of frames recorded while the torch burns at one pose (:func:`group_burns`).
Its frames see the same mean flame through the same cameras; turbulence and flicker differ. The
fused flame is the tube that maximises the mean IoU over all the burn's frames × views
(:func:`fit_burn`): the frames' silhouettes are stacked as views of one problem, so one shared
centre curve and width function is searched by the same pipeline as a single frame
(:func:`flamectl.flame.fit.fit_views`). Unlike a point-wise median of independent fits, every
frame's evidence constrains the same depth along each camera's line of sight, and a frame whose
own fit would slip along a ray only pulls as much as its silhouette disagrees. The frames' tips
flicker along the flame and whip across it, so the joint fit ends in a blunt ball as wide as its
last knot; its tip may then be closed as a flame's isotherm closes, a paraboloid over the
last quarter of its reach (``FitParams.fuse_tip_closure``, opt-in,
:func:`flamectl.flame.closure.close_tip`), so that its last centre point is where the volume
ends, the burn's tip; or, with the closure off, with a cap point (``FitParams.fuse_cap_tip``,
opt-in: same volume, the last centre point moved to its end).

The spread: each frame is then refitted alone from the fused flame (tip and a global width scale,
a few dozen evaluations: :func:`refine_from`); the standard deviation of those tips is the burn's
frame-to-frame tip spread, what a dwell at that pose sees around the fused flame.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.errors import FitError
from flamectl.flame.closure import close_tip
from flamectl.flame.curves import curve_family
from flamectl.flame.fit import FitResult, fit_views, knot_widths, view_scores
from flamectl.flame.model import FlameModel
from flamectl.flame.objective import make_objective
from flamectl.flame.params import FitParams
from flamectl.flame.problem import SearchProblem
from flamectl.flame.search import batched_compass_search
from flamectl.flame.silhouette import ViewObservation
from flamectl.flame.width import WidthModel, interpolant
from flamectl.geometry.transforms import rotation_angle_deg, translation_error_m

Array = NDArray[np.float64]

POSE_TOL_M = 1e-3
POSE_TOL_DEG = 0.1

FUSION_MAX_EVALS = 80
FUSION_POLISH_EVALS = 20
"""The fusion's refinement and polish evaluations at most (the joint fit's and those of the
frames' smoothed fits that start it: :func:`fusion_params`), whatever a single frame's budget.
A single frame's fit gains from a larger budget (400/100 on flamectl's simulator, 4 sessions ×
16 frames: 3-D IoU 0.509 → 0.546); the fusion does not: on the simulator (8 bursts of 8 frames,
light and strong wind) 400/100 gave 3-D IoU 0.473 and tip 3.82 cm against the frames' truth,
80/20 0.479 and 3.75 cm, at a fifth of the cost (each joint evaluation renders every frame ×
view). The longer single-frame search converges to blunter, shorter tubes, which as starts pull
the joint fit the same way.

Measured again (21 simulator burns of 10–12 frames, seeds 2–12, light and strong wind, against
the burn's median flame; flame-burst-sample checked, not tuned): the joint fit costs ~0.05 s CPU
per 8-frame burn, but a larger budget does not help (200/50: 0.528 / 3.63 cm, 400/100: 0.518 /
4.03 cm, 1000/250: 0.522 / 4.08 cm against 0.534 / 3.40 cm, uncapped tips). The mean IoU over
frames is not the median flame's objective: adding a pixel raises a mean IoU ``J`` when the
frames cover it more than ``J / (1 + J)`` ≈ 0.4 of the time, where the median flame takes those
covered at least half the time; so a tighter search of it does not approach the median flame.
Refining the fused flame against the burn's coverage-≥ ½ silhouettes instead moved 3-D IoU
0.534 → 0.542 but the tip 2.26 → 2.32 cm (capped; flame-burst-sample 0.541 / 5.5 → 0.546 /
5.3 cm): within the noise of 21 burns, not adopted. The ``clothoid`` and ``auto`` families as
the joint fit's curve were not better either (simulator 0.537 / 4.55 and 0.553 / 2.84 cm capped,
against arc 0.534 / 2.26 cm)."""


def fusion_params(params: FitParams) -> FitParams:
    """``params`` with the fusion's evaluation budget (at most :data:`FUSION_MAX_EVALS`,
    :data:`FUSION_POLISH_EVALS`)."""
    return params.with_overrides(
        max_evals=min(params.max_evals, FUSION_MAX_EVALS),
        polish_evals=min(params.polish_evals, FUSION_POLISH_EVALS),
    )


def same_pose(
    a: Mapping[str, ArrayLike],
    b: Mapping[str, ArrayLike],
    tol_m: float = POSE_TOL_M,
    tol_deg: float = POSE_TOL_DEG,
) -> bool:
    """Whether two frames' ``T_cam_nozzle`` (camera name → (4, 4)) agree within ``tol_m`` and
    ``tol_deg`` in every camera (the same cameras in both)."""
    if set(a) != set(b):
        return False
    return all(
        translation_error_m(a[n], b[n]) <= tol_m and rotation_angle_deg(a[n], b[n]) <= tol_deg
        for n in a
    )


def group_burns(
    ids: Sequence[str],
    burn_labels: Sequence[str | None],
    poses: Sequence[Mapping[str, ArrayLike]],
) -> list[tuple[str, list[int]]]:
    """The burns of a frame sequence, in order of their first frame: ``(burn id, frame indices)``.

    Frames that share a ``labels.burn`` value form that burn; an unlabelled frame joins the run
    of consecutive unlabelled frames whose poses agree with the run's first frame
    (:func:`same_pose`), named ``run-<first frame id>``."""
    out: list[tuple[str, list[int]]] = []
    by_label: dict[str, list[int]] = {}
    run: list[int] | None = None
    for i, (fid, lab) in enumerate(zip(ids, burn_labels, strict=True)):
        if lab is not None:
            run = None
            if lab not in by_label:
                by_label[lab] = []
                out.append((lab, by_label[lab]))
            by_label[lab].append(i)
            continue
        if run is not None and same_pose(poses[run[0]], poses[i]):
            run.append(i)
            continue
        run = [i]
        out.append((f"run-{fid}", run))
    return out


@dataclass(frozen=True, eq=False)
class BurnFit:
    """A burn's fused flame.

    Attributes
    ----------
    model : FlameModel
        The fused flame in {H}.
    score : dict[str, dict[str, float]]
        Per camera: mean over the used frames of ``precision`` and ``iou`` against each frame's raw
        silhouette.
    frames : tuple[int, ...]
        Indices (into the input) of the frames used (frames with no flame in a view are skipped).
    frame_tips : ndarray (F, 3)
        Each used frame's own tip, refitted from the fused flame (m, {H}).
    tip_std_m : ndarray (3,)
        Standard deviation of ``frame_tips`` per {H} axis (m); 0 for a single frame.
    ms : float
        Wall time (ms).
    n_evals : int
        Objective evaluations of the joint fit.
    objective : float
        Mean IoU over frames × views at the search resolution.
    """

    model: FlameModel
    score: dict[str, dict[str, float]]
    frames: tuple[int, ...]
    frame_tips: Array
    tip_std_m: Array
    ms: float
    n_evals: int
    objective: float

    def record(self, burn: str, frame_ids: Sequence[str]) -> dict[str, object]:
        """The fused record (docs/fused-format.md): ``burn``, ``frames`` (ids), the fit-record
        model keys, ``score``, ``tip_std_m``, ``ms``."""
        rec: dict[str, object] = {"burn": burn, "frames": [frame_ids[i] for i in self.frames]}
        rec.update(self.model.to_fit_record())
        rec["score"] = {c: {k: round(v, 4) for k, v in s.items()} for c, s in self.score.items()}
        rec["tip_std_m"] = [round(float(v), 5) for v in self.tip_std_m]
        rec["ms"] = round(self.ms, 2)
        return rec


def _stack(frames: Sequence[Mapping[str, ViewObservation]]) -> dict[str, ViewObservation]:
    return {f"{i}/{name}": v for i, views in enumerate(frames) for name, v in views.items()}


def fit_burn(
    frames: Sequence[Mapping[str, ViewObservation]],
    params: FitParams | None = None,
    model: str = "arc",
    width_model: WidthModel | None = None,
    refine_evals: int = 40,
    starts: Sequence[FlameModel] = (),
) -> BurnFit:
    """Fit one flame jointly to all ``frames`` of a burn (each: camera name → observation, the
    same cameras in every frame), then each frame alone from it for the spread (see the module
    docstring). Frames with a view that shows no flame are left out.

    Raises
    ------
    FitError
        If no frame shows the flame in every view.
    """
    t0 = time.perf_counter()
    params = params or FitParams()
    used = [i for i, f in enumerate(frames) if f and all(v.flame.any() for v in f.values())]
    if not used:
        msg = "no frame of the burn shows the flame in every view"
        raise FitError(msg)
    stacked = _stack([frames[i] for i in used])
    joint = fusion_params(params)
    # the closure replaces the cap: it closes the uncapped tube's hemisphere
    capped = (joint.cap_tip or joint.fuse_cap_tip) and joint.fuse_tip_closure <= 0
    joint = joint.with_overrides(cap_tip=capped)
    res = fit_views(stacked, joint, model, width_model, starts)
    chosen = res.model.model  # the family the joint fit kept (``auto`` selects one)
    fused = close_tip(res.model, params.fuse_tip_closure)
    if fused is not res.model:  # the closed tube's own silhouettes
        names = list(stacked)
        res = replace(
            res, model=fused, score=view_scores(fused, names, [stacked[n] for n in names])
        )
    score: dict[str, dict[str, float]] = {}
    for key, s in res.score.items():
        cam = key.split("/", 1)[1]
        acc = score.setdefault(cam, dict.fromkeys(s, 0.0))
        for k, v in s.items():
            acc[k] += v / len(used)
    tips = np.array(
        [
            refine_from(frames[i], res.model, params, chosen, refine_evals, False).model.tip
            for i in used
        ]
    )
    std = tips.std(axis=0) if len(used) > 1 else np.zeros(3)
    ms = (time.perf_counter() - t0) * 1e3
    return BurnFit(
        res.model,
        score,
        tuple(used),
        tips,
        std,
        ms,
        res.n_evals,
        res.objective / len(stacked),
    )


def refine_from(
    views: Mapping[str, ViewObservation],
    prior: FlameModel,
    params: FitParams | None = None,
    model: str = "arc",
    budget: int = 40,
    with_score: bool = True,
) -> FitResult:
    """One frame fitted from ``prior`` (e.g. the burn's fused flame, or the fit of the frames
    before it): a compass search of the tip and a global width scale with the prior's width
    profile, ``budget`` evaluations at the polish fidelity."""
    t0 = time.perf_counter()
    params = params or FitParams()
    names = list(views)
    vlist = [views[n] for n in names]
    if any(not v.flame.any() for v in vlist):
        msg = f"no flame visible in {', '.join(n for n in names if not views[n].flame.any())}"
        raise FitError(msg)
    prob = SearchProblem(
        curve_family(model), vlist, make_objective(params.objective, vlist), params
    )
    prob.set_fidelity(params.n_polish_samples, 1)
    x0 = prob.x_from_tip(prior.curve_end, np.log(knot_widths(prior, prob.u_knots, params)))
    if x0 is None:
        msg = "the prior's tip is behind the side camera"
        raise FitError(msg)
    f0 = prob(x0)
    base = x0.copy()

    def fb(Y: Array) -> Array:
        return prob.batch(np.hstack([Y[:, :3], base[3:] + Y[:, 3:4]]))

    y, f, _ = batched_compass_search(
        fb,
        np.concatenate([base[:3], [0.0]]),
        f0,
        np.array([1.5, 1.5, 0.03, 0.1]),
        np.array([0.25, 0.25, params.tol_m, 0.03]),
        budget,
    )
    x = np.concatenate([y[:3], base[3:] + y[3]]) if f > f0 else x0
    w = np.clip(np.exp(x[3:]), params.min_radius_m, params.max_radius_m)
    width = interpolant(prob.u_knots, w, params.gp_support, params.gp_signal_std_m)
    fm = FlameModel.from_curve(
        prob.curve(x), width, params.n_samples, model, params.min_radius_m, params.cap_tip
    )
    score = view_scores(fm, names, vlist) if with_score else {}
    ms = (time.perf_counter() - t0) * 1e3
    return FitResult(fm, score, ms, prob.n_evals, dict(views), max(f, f0))
