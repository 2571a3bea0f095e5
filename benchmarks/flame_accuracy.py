"""Accuracy of flame-fit on a capture session with voxel ground truth (default: flame-sample), and
of the burn fusion on a burst session (default: flame-burst-sample).

Usage: ``python benchmarks/flame_accuracy.py [SESSION] [--gt DIR] [--models arc,line,auto]
[--burst BURST_SESSION | --no-burst] [--no-per-frame] [--no-temporal] [--max-evals N] [--polish-evals N]
[--set NAME=VALUE] [--sim SIM_SESSION ...]``

Prints per model:

- the paper's Table I figures (mean reprojection precision and 2-D IoU per wind label and
  overall) and the 3-D figures against the ground truth (voxel IoU, tip error), per frame;
- **where the 3-D error goes**: each tip error is split along the two cameras' lines of sight
  through the true tip (``e = a·d0 + b·d1 + c·n``, ``n = d0 × d1``): ``a`` is depth along cam0's
  line of sight (invisible to cam0, seen by cam1 only), ``b`` depth along cam1's, ``c`` the part
  both cameras see (the model's own error). For the volume, the 3-D IoU gained by the best shift
  of the fitted tube along d0, along d1 (±8 cm) is the volume error due to that depth; the rest
  is model error. RMS per component and in each camera's own x/y/z axes;
- on the burst session: per burn, against the burn's median flame, the fused estimate
  (:func:`flamectl.flame.fuse.fit_burn`, started from the frames' smoothed temporal fits, as
  ``flame-fit --fuse`` does), the point-wise median of the per-frame fits after the
  tip-consensus cut (what the mission did before fusion) and the middle frame's own fit, and the
  fused estimate with its tip closed (``flame_fit.fuse_tip_closure: 0.25``, opt-in) or, when
  ``--set fuse_tip_closure=...`` turns it on, without;
- **the volume**: 3-D precision and recall, the fit's volume over the truth's, and the fit's radius
  minus the truth's equivalent radius per tenth of the length (where a tube too wide or too
  narrow loses its IoU);
- with ``--sim``, the same burn figures on flamectl's own simulator: sessions of
  ``flamectl capture --torch`` (each frame stores its ``sim_truth``), against each burn's median
  flame (voxels inside at least half of the frames' true tubes);
- on the burst session, per frame against each frame's own ground truth, the temporal per-frame
  fits (:func:`flamectl.flame.temporal.fit_burn_frames`: ``off``, ``causal``, ``smooth``).

The constants of :class:`flamectl.flame.FitParams` are not tuned to this data; this script only
reports.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flamectl.flame import FitParams, Tube, evaluate_3d, fit_views, observe, voxel_iou
from flamectl.flame.closure import close_tip
from flamectl.flame.fuse import fit_burn, fusion_params, group_burns
from flamectl.flame.temporal import MODES, fit_burn_frames
from flamectl.geometry.transforms import invert
from flamectl.io.atomic import read_jsonl
from flamectl.io.capture import Session
from flamectl.io.gt import FlameTruth, read_truth, read_truth_index

REPO = Path(__file__).resolve().parents[1]
CAMS = ("cam0", "cam1")
SHIFTS_M = np.linspace(-0.08, 0.08, 17)
CLOSURE_PROBE = 0.25
"""The tip closure the fused figures are also printed with (``flame_fit.fuse_tip_closure``, opt-in),
and the per-frame fits closed with, only to report it."""

Array = NDArray[np.float64]


@dataclass
class Errors:
    """Per estimate: tip error components (a, b, c) (m), tip error in cam0 / cam1 axes (m), the
    3-D IoU and the IoU after the best shift along d0 / d1, and the length bias: the tip error
    along the true centre line's last direction (m, + beyond the true tip) and the centre
    polyline's length minus the true one (m)."""

    abc: list[Array]
    in_cam: dict[str, list[Array]]
    iou: list[float]
    iou_d0: list[float]
    iou_d1: list[float]
    along: list[float]
    d_length: list[float]
    volume: list[tuple[float, float, float]] = field(default_factory=list)
    """Per estimate: 3-D precision (share of the fit's voxels in the truth), recall (share of
    the truth's voxels in the fit) and the fit's volume over the truth's."""
    d_radius: list[Array] = field(default_factory=list)
    """Per estimate: the fit's radius minus the truth's equivalent radius (m) at the middle of
    each tenth of the length (:func:`radius_profile`)."""

    @classmethod
    def empty(cls) -> Errors:
        return cls([], {c: [] for c in CAMS}, [], [], [], [], [])

    def add(self, tube: Tube, truth: FlameTruth, T_cam_nozzle: dict[str, Array]) -> None:
        e = tube.center[-1] - truth.tip
        cl = truth.centerline
        if len(cl) >= 2:
            k = max(int(np.argmin(np.linalg.norm(cl - truth.tip, axis=1))), 1)
            t = cl[k] - cl[max(k - 3, 0)]  # the true centre line's direction at the tip
            self.along.append(float(e @ t) / max(float(np.linalg.norm(t)), 1e-12))
            true_len = float(np.sum(np.linalg.norm(np.diff(cl, axis=0), axis=1)))
            self.d_length.append(tube.length_m - float(truth.meta.get("length_m", true_len)))
        rays = []
        for c in CAMS:
            T = np.asarray(T_cam_nozzle[c])
            o = invert(T)[:3, 3]  # the camera's centre in {H}
            d = truth.tip - o
            rays.append(d / np.linalg.norm(d))
            self.in_cam[c].append(T[:3, :3] @ e)
        n = np.cross(rays[0], rays[1])
        n /= np.linalg.norm(n)
        self.abc.append(np.linalg.solve(np.column_stack([rays[0], rays[1], n]), e))
        iou, n_fit, inter = voxel_iou(tube, truth.occ, truth.origin, truth.voxel)
        n_gt = max(int(truth.occ.sum()), 1)
        self.volume.append((inter / max(n_fit, 1), inter / n_gt, n_fit / n_gt))
        if len(cl) >= 2:
            self.d_radius.append(fit_radius_profile(tube) - radius_profile(truth))
        self.iou.append(iou)
        for d, out in ((rays[0], self.iou_d0), (rays[1], self.iou_d1)):
            best = iou
            for s in SHIFTS_M:
                if s != 0.0:
                    moved = Tube(tube.center + s * d, tube.radius)
                    best = max(best, voxel_iou(moved, truth.occ, truth.origin, truth.voxel)[0])
            out.append(best)

    def lines(self, label: str) -> list[str]:
        rms = np.sqrt((np.array(self.abc) ** 2).mean(axis=0)) * 100
        err = np.array([np.linalg.norm(v) for v in self.in_cam["cam0"]])
        tot = float(np.sqrt((err**2).mean())) * 100
        iou, i0, i1 = (float(np.mean(v)) for v in (self.iou, self.iou_d0, self.iou_d1))
        vol = np.mean(self.volume, axis=0)
        d_r = 100 * np.mean(self.d_radius, axis=0) if self.d_radius else np.full(10, np.nan)
        cams = " | ".join(
            f"in {c} x/y/z (z = depth) "
            + "/".join(
                f"{v:.1f}" for v in np.sqrt((np.array(self.in_cam[c]) ** 2).mean(axis=0)) * 100
            )
            for c in CAMS
        )
        return [
            f"  {label}: tip RMS {tot:.1f} cm = depth along cam0's line of sight {rms[0]:.1f}, "
            f"along cam1's {rms[1]:.1f}, seen by both (model) {rms[2]:.1f} cm (RMS of each "
            f"component) | {cams} cm",
            f"  {label}: 3-D IoU {iou:.3f}; best shift along cam0's line of sight +{i0 - iou:.3f}, "
            f"along cam1's +{i1 - iou:.3f}; the rest (1 − {max(i0, i1):.3f}) is model error",
            f"  {label}: length bias: tip error along the flame {100 * np.mean(self.along):+.1f} cm"
            f" (+ beyond the true tip), centre-line length − true length "
            f"{100 * np.mean(self.d_length):+.1f} cm",
            f"  {label}: volume: 3-D precision {vol[0]:.3f}, recall {vol[1]:.3f}, fit volume / "
            f"true volume {vol[2]:.2f} | radius − true equivalent radius per tenth of the length "
            f"(nozzle → tip) {' '.join(f'{v:+.1f}' for v in d_r)} cm",
        ]


TENTHS = np.linspace(0.05, 0.95, 10)


def radius_profile(truth: FlameTruth) -> Array:
    """The truth's equivalent radius (m) per tenth of its centre line's length: each occupied
    voxel counts for its nearest centre-line point, and a tenth's volume V over its length ℓ
    gives ``sqrt(V / (π ℓ))``."""
    cl = np.asarray(truth.centerline, dtype=np.float64)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(cl, axis=0), axis=1))])
    P = np.asarray(truth.origin) + np.argwhere(truth.occ) * truth.voxel
    near = np.empty(len(P), dtype=np.int64)
    for k in range(0, len(P), 4096):  # chunks: (chunk, N) distances
        d = np.linalg.norm(P[k : k + 4096, None, :] - cl[None], axis=2)
        near[k : k + 4096] = np.argmin(d, axis=1)
    h, _ = np.histogram(s[near] / s[-1], bins=10, range=(0.0, 1.0))
    return np.asarray(np.sqrt(h * truth.voxel**3 / (s[-1] / 10) / np.pi), dtype=np.float64)


def fit_radius_profile(tube: Tube) -> Array:
    """The tube's radius (m) at the middle of each tenth of its length."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(tube.center, axis=0), axis=1))])
    return np.asarray(np.interp(TENTHS * s[-1], s, tube.radius), dtype=np.float64)


def _views(s: Session, f: Any, params: FitParams) -> dict[str, Any]:
    return {
        c: observe(
            f.load_image(c), s.cameras[c], np.asarray(f.T_cam_nozzle[c]), s.threshold_K, params
        )
        for c in CAMS
    }


def per_frame(session: Path, gt_dir: Path, models: list[str], params: FitParams) -> None:
    s = Session.open(session)
    index = read_truth_index(gt_dir)
    frames = s.frame_list()
    winds = sorted({str(f.wind) for f in frames})
    print(f"{session.name}: {len(frames)} frames, winds {winds}")
    obs = [_views(s, f, params) for f in frames]
    for model in models:
        rows = []
        closed_rows: list[tuple[float, float]] = []
        errs = Errors.empty()
        for f, views in zip(frames, obs, strict=True):
            truth = read_truth(gt_dir, f.id, index.get(f.id))
            r = fit_views(views, params, model)
            ev = evaluate_3d(
                r.model.tube, r.model.tip, truth.occ, truth.origin, truth.voxel, truth.tip
            )
            errs.add(r.model.tube, truth, f.T_cam_nozzle)
            closed = close_tip(r.model, CLOSURE_PROBE).tube  # measured, not the frames' default
            ev_c = evaluate_3d(
                closed, closed.center[-1], truth.occ, truth.origin, truth.voxel, truth.tip
            )
            closed_rows.append((ev_c.iou, ev_c.tip_error_m))
            rows.append(
                (
                    str(f.wind),
                    float(np.mean([v["precision"] for v in r.score.values()])),
                    float(np.mean([v["iou"] for v in r.score.values()])),
                    ev.iou,
                    ev.tip_error_m,
                    float(np.linalg.norm(r.tip_std_m)),
                )
            )
        a = np.array([r[1:] for r in rows])
        parts = []
        for w in winds:
            sel = np.array([r[0] == w for r in rows])
            parts.append(f"{w}: prec {a[sel, 0].mean():.3f} iou {a[sel, 1].mean():.3f}")
        print(
            f"{model:5s} overall: prec {a[:, 0].mean():.3f} iou {a[:, 1].mean():.3f} | "
            + " | ".join(parts)
            + f" | 3-D IoU {a[:, 2].mean():.3f} tip {100 * a[:, 3].mean():.1f} cm"
            f" (median {100 * np.median(a[:, 3]):.1f}) | reported tip std (norm) mean "
            f"{100 * a[:, 4].mean():.1f} cm"
        )
        for line in errs.lines(f"{model} per frame"):
            print(line)
        c = np.array(closed_rows)
        print(
            f"  {model} per frame, tip closed (close_tip {CLOSURE_PROBE}, not the per-frame "
            f"default): 3-D IoU {c[:, 0].mean():.3f} tip {100 * c[:, 1].mean():.1f} cm"
        )


def _median_of_fits(tubes: list[Tube], min_tol_m: float = 0.04) -> Tube:
    """The mission's pre-fusion estimate: tip-consensus cut, then the point-wise median."""
    tips = np.array([t.center[-1] for t in tubes])
    dev = np.linalg.norm(tips - np.median(tips, axis=0), axis=1)
    tol = max(min_tol_m, 2.0 * float(np.median(dev)))
    keep = [t for t, d in zip(tubes, dev, strict=True) if d <= tol] or tubes
    return Tube(
        np.median(np.stack([t.center for t in keep]), axis=0),
        np.median(np.stack([t.radius for t in keep]), axis=0),
    )


@dataclass
class BurnCase:
    """One burn to score: its id, wind label, the frames' observations, a frame's
    ``T_cam_nozzle`` (the burn's pose) and the burn's median-flame truth."""

    burn: str
    wind: str | None
    obs: list[dict[str, Any]]
    T_cam_nozzle: dict[str, Array]
    truth: FlameTruth


def burst(
    session: Path, gt_dir: Path, models: list[str], params: FitParams, with_temporal: bool = True
) -> None:
    s = Session.open(session)
    frames = s.frame_list()
    meta = {str(r["burn"]): r for r in read_jsonl(gt_dir / "bursts.jsonl")}
    groups = group_burns(
        [f.id for f in frames],
        [None if f.labels.get("burn") is None else str(f.labels["burn"]) for f in frames],
        [f.T_cam_nozzle for f in frames],
    )
    print(f"{session.name}: {len(frames)} frames in {len(groups)} burns")
    obs = [_views(s, f, params) for f in frames]
    cases = [
        BurnCase(
            b,
            meta[b].get("wind"),
            [obs[i] for i in idx],
            frames[idx[0]].T_cam_nozzle,
            read_truth(gt_dir, b, meta[b]),
        )
        for b, idx in groups
        if b in meta
    ]
    for model in models:
        burn_figures("burst", cases, model, params)
        if with_temporal:
            temporal(gt_dir, frames, groups, obs, model, params)


def sim_truth(records: list[dict[str, Any]], burn: str, voxel_m: float = 0.005) -> FlameTruth:
    """A simulator burn's median flame from its frames' ``sim_truth`` (flamectl capture): the
    voxels inside at least half of the frames' true tubes (the simulator records an equivalent
    circular radius), the median of their tips, the point-wise median of their centre lines."""
    tubes = [
        Tube(np.asarray(r["center"], dtype=np.float64), np.maximum(np.asarray(r["radius"]), 1e-4))
        for r in records
    ]
    lo = np.min([t.bounds()[0] for t in tubes], axis=0) - 2 * voxel_m
    hi = np.max([t.bounds()[1] for t in tubes], axis=0) + 2 * voxel_m
    n = np.ceil((hi - lo) / voxel_m).astype(int) + 1
    shape = (int(n[0]), int(n[1]), int(n[2]))
    count = np.sum([t.voxelize(lo, voxel_m, shape) for t in tubes], axis=0)
    lines = [t.center[np.linspace(0, len(t.center) - 1, 30).round().astype(int)] for t in tubes]
    return FlameTruth(
        burn,
        count >= len(tubes) / 2,
        lo,
        voxel_m,
        np.median(lines, axis=0),
        np.median([t.center[-1] for t in tubes], axis=0),
        {"length_m": float(np.median([t.length_m for t in tubes]))},
    )


def sim_bursts(sessions: list[Path], models: list[str], params: FitParams) -> None:
    """Burns of flamectl's own simulator (``flamectl capture --torch`` sessions, which store
    each frame's ``sim_truth``), against each burn's median flame (:func:`sim_truth`)."""
    cases = []
    for d in sessions:
        s = Session.open(d)
        recs = {str(r["id"]): r for r in read_jsonl(d / "frames.jsonl")}
        frames = [f for f in s.frame_list() if recs[f.id].get("sim_truth")]
        groups = group_burns(
            [f.id for f in frames],
            [None if f.labels.get("burn") is None else str(f.labels["burn"]) for f in frames],
            [f.T_cam_nozzle for f in frames],
        )
        for b, idx in groups:
            truth = sim_truth([recs[frames[i].id]["sim_truth"] for i in idx], b)
            obs = [_views(s, frames[i], params) for i in idx]
            cases.append(
                BurnCase(b, str(frames[idx[0]].wind), obs, frames[idx[0]].T_cam_nozzle, truth)
            )
    print(f"simulator: {len(cases)} burns from {len(sessions)} sessions")
    for model in models:
        burn_figures("sim", cases, model, params)


def burn_figures(label: str, cases: list[BurnCase], model: str, params: FitParams) -> None:
    """Per burn, against its median flame: the fused estimate (with ``params``, and with the
    tip closure the other way: :data:`CLOSURE_PROBE` or off), the point-wise median of the
    per-frame fits and the middle frame's fit."""
    other = 0.0 if params.fuse_tip_closure > 0 else CLOSURE_PROBE
    alt = "fused, no closure" if other == 0.0 else "fused, tip closed"
    kinds = ("fused", alt, "median of fits", "middle frame")
    res: dict[str, list[tuple[float, float]]] = {k: [] for k in kinds}
    errs = {k: Errors.empty() for k in kinds}
    spread = []
    fuse_cpu_s = []
    for case in cases:
        truth = case.truth
        fits = [fit_views(v, params, model) for v in case.obs]
        # as flame-fit --fuse does: the frames' smoothed temporal fits start the joint search
        smooth = fit_burn_frames(case.obs, "smooth", fusion_params(params), model)
        starts = [r.model for r in smooth if not isinstance(r, Exception)]
        c0 = time.process_time()
        fused = fit_burn(case.obs, params, model, starts=starts)
        fuse_cpu_s.append(time.process_time() - c0)
        open_ = fit_burn(
            case.obs, params.with_overrides(fuse_tip_closure=other), model, starts=starts
        )
        spread.append(fused.tip_std_m)
        tubes = {
            "fused": fused.model.tube,
            alt: open_.model.tube,
            "median of fits": _median_of_fits([r.model.tube for r in fits]),
            "middle frame": fits[len(fits) // 2].model.tube,
        }
        for k, t in tubes.items():
            ev = evaluate_3d(t, t.center[-1], truth.occ, truth.origin, truth.voxel, truth.tip)
            res[k].append((ev.iou, ev.tip_error_m))
            errs[k].add(t, truth, case.T_cam_nozzle)
        f_iou, f_tip = res["fused"][-1]
        print(
            f"  {model} {case.burn} ({case.wind}): fused 3-D IoU {f_iou:.3f} "
            f"tip {100 * f_tip:.1f} cm, tip std {np.round(100 * fused.tip_std_m, 1)} cm"
        )
    for k in kinds:
        a = np.array(res[k])
        print(
            f"{model:5s} {label} {k:17s}: 3-D IoU {a[:, 0].mean():.3f} tip "
            f"{100 * a[:, 1].mean():.1f} cm (per burn vs the burn's median flame)"
        )
    print(f"  {model} fused tip std mean {np.round(100 * np.mean(spread, axis=0), 1)} cm")
    print(
        f"  {model} fused joint fit CPU {np.mean(fuse_cpu_s):.2f} s per burn (the frames' "
        f"smoothed fits that start it excluded; {np.mean([len(c.obs) for c in cases]):.0f} "
        "frames per burn)"
    )
    for k in ("median of fits", "fused", alt):
        for line in errs[k].lines(f"{model} {label} {k}"):
            print(line)


def temporal(
    gt_dir: Path,
    frames: list[Any],
    groups: list[tuple[str, list[int]]],
    obs: list[dict[str, Any]],
    model: str,
    params: FitParams,
) -> None:
    """Per frame of the burst session, against each frame's own ground truth: the temporal fits
    in every mode."""
    index = read_truth_index(gt_dir)
    for mode in MODES:
        rows = []
        errs = Errors.empty()
        for _burn, idx in groups:
            fits = fit_burn_frames([obs[i] for i in idx], mode, params, model)
            for i, r in zip(idx, fits, strict=True):
                f = frames[i]
                truth = read_truth(gt_dir, f.id, index.get(f.id))
                if isinstance(r, Exception):
                    rows.append((0.0, 0.0, 0.0, float("nan")))
                    continue
                ev = evaluate_3d(
                    r.model.tube, r.model.tip, truth.occ, truth.origin, truth.voxel, truth.tip
                )
                errs.add(r.model.tube, truth, f.T_cam_nozzle)
                rows.append(
                    (
                        float(np.mean([v["precision"] for v in r.score.values()])),
                        float(np.mean([v["iou"] for v in r.score.values()])),
                        ev.iou,
                        ev.tip_error_m,
                    )
                )
        a = np.array(rows)
        print(
            f"{model:5s} burst per frame, --temporal {mode:6s}: prec {a[:, 0].mean():.3f} iou "
            f"{a[:, 1].mean():.3f} | 3-D IoU {a[:, 2].mean():.3f} tip "
            f"{100 * np.nanmean(a[:, 3]):.1f} cm (median {100 * np.nanmedian(a[:, 3]):.1f})"
        )
        for line in errs.lines(f"{model} burst per frame {mode}"):
            print(line)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("session", nargs="?", default=str(REPO.parent / "shared/data/flame-sample"))
    ap.add_argument("--gt", default=None, help="ground-truth folder (default: SESSION-gt)")
    ap.add_argument("--models", default="arc,line")
    ap.add_argument(
        "--burst",
        default=str(REPO.parent / "shared/data/flame-burst-sample"),
        help="burst session for the fusion figures (ground truth in BURST-gt)",
    )
    ap.add_argument("--no-burst", action="store_true")
    ap.add_argument(
        "--sim",
        nargs="*",
        default=[],
        help="flamectl simulator burn sessions (flamectl capture --torch; with sim_truth)",
    )
    ap.add_argument("--no-per-frame", action="store_true", help="only the burst session")
    ap.add_argument("--no-temporal", action="store_true", help="skip the temporal per-frame fits")
    ap.add_argument("--max-evals", type=int, default=None)
    ap.add_argument("--polish-evals", type=int, default=None)
    ap.add_argument("--set", action="append", default=[], help="override FitParams: NAME=VALUE")
    args = ap.parse_args()
    session = Path(args.session)
    gt_dir = Path(args.gt) if args.gt else session.with_name(session.name + "-gt")
    over: dict[str, object] = {"max_evals": args.max_evals, "polish_evals": args.polish_evals}
    for item in args.set:
        name, _, value = item.partition("=")
        kind = type(getattr(FitParams(), name, ""))
        over[name] = value.lower() in ("1", "true", "yes") if kind is bool else kind(value)
    params = FitParams().with_overrides(**{k: v for k, v in over.items() if v is not None})
    models = args.models.split(",")
    if not args.no_per_frame:
        per_frame(session, gt_dir, models, params)
    if not args.no_burst:
        b = Path(args.burst)
        burst(b, b.with_name(b.name + "-gt"), models, params, not args.no_temporal)
    if args.sim:
        sim_bursts([Path(d) for d in args.sim], models, params)
    return 0


if __name__ == "__main__":
    sys.exit(main())
