"""Accuracy of flame-fit on a capture session with voxel ground truth (default: flame-sample), and
of the burn fusion on a burst session (default: flame-burst-sample).

Usage: ``python benchmarks/flame_accuracy.py [SESSION] [--gt DIR] [--models arc,line,auto]
[--burst BURST_SESSION | --no-burst] [--no-per-frame] [--no-temporal] [--max-evals N] [--polish-evals N]
[--set NAME=VALUE]``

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
  tip-consensus cut (what the mission did before fusion) and the middle frame's own fit;
- on the burst session, per frame against each frame's own ground truth, the temporal per-frame
  fits (:func:`flamectl.flame.temporal.fit_burn_frames`: ``off``, ``causal``, ``smooth``).

The constants of :class:`flamectl.flame.FitParams` are not tuned to this data; this script only
reports.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flamectl.flame import FitParams, Tube, evaluate_3d, fit_views, observe, voxel_iou
from flamectl.flame.fuse import fit_burn, fusion_params, group_burns
from flamectl.flame.temporal import MODES, fit_burn_frames
from flamectl.geometry.transforms import invert
from flamectl.io.atomic import read_jsonl
from flamectl.io.capture import Session
from flamectl.io.gt import FlameTruth, read_truth, read_truth_index

REPO = Path(__file__).resolve().parents[1]
CAMS = ("cam0", "cam1")
SHIFTS_M = np.linspace(-0.08, 0.08, 17)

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
        iou = voxel_iou(tube, truth.occ, truth.origin, truth.voxel)[0]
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
        ]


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
        errs = Errors.empty()
        for f, views in zip(frames, obs, strict=True):
            truth = read_truth(gt_dir, f.id, index.get(f.id))
            r = fit_views(views, params, model)
            ev = evaluate_3d(
                r.model.tube, r.model.tip, truth.occ, truth.origin, truth.voxel, truth.tip
            )
            errs.add(r.model.tube, truth, f.T_cam_nozzle)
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
    for model in models:
        kinds = ("fused", "median of fits", "middle frame")
        res: dict[str, list[tuple[float, float]]] = {k: [] for k in kinds}
        errs = {k: Errors.empty() for k in kinds}
        spread = []
        fuse_cpu_s = []
        for burn_id, idx in groups:
            if burn_id not in meta:
                continue
            truth = read_truth(gt_dir, burn_id, meta[burn_id])
            fits = [fit_views(obs[i], params, model) for i in idx]
            # as flame-fit --fuse does: the frames' smoothed temporal fits start the joint search
            smooth = fit_burn_frames([obs[i] for i in idx], "smooth", fusion_params(params), model)
            starts = [r.model for r in smooth if not isinstance(r, Exception)]
            c0 = time.process_time()
            fused = fit_burn([obs[i] for i in idx], params, model, starts=starts)
            fuse_cpu_s.append(time.process_time() - c0)
            spread.append(fused.tip_std_m)
            tubes = {
                "fused": fused.model.tube,
                "median of fits": _median_of_fits([r.model.tube for r in fits]),
                "middle frame": fits[len(fits) // 2].model.tube,
            }
            for k, t in tubes.items():
                ev = evaluate_3d(t, t.center[-1], truth.occ, truth.origin, truth.voxel, truth.tip)
                res[k].append((ev.iou, ev.tip_error_m))
                errs[k].add(t, truth, frames[idx[0]].T_cam_nozzle)
            f_iou, f_tip = res["fused"][-1]
            print(
                f"  {model} {burn_id} ({meta[burn_id].get('wind')}): fused 3-D IoU {f_iou:.3f} "
                f"tip {100 * f_tip:.1f} cm, tip std {np.round(100 * fused.tip_std_m, 1)} cm"
            )
        for k in kinds:
            a = np.array(res[k])
            print(
                f"{model:5s} burst {k:15s}: 3-D IoU {a[:, 0].mean():.3f} tip "
                f"{100 * a[:, 1].mean():.1f} cm (per burn vs the burn's median flame)"
            )
        print(f"  {model} fused tip std mean {np.round(100 * np.mean(spread, axis=0), 1)} cm")
        print(
            f"  {model} fused joint fit CPU {np.mean(fuse_cpu_s):.2f} s per burn (the frames' "
            f"smoothed fits that start it excluded; {np.mean([len(i) for _, i in groups]):.0f} "
            "frames per burn)"
        )
        for k in ("median of fits", "fused"):
            for line in errs[k].lines(f"{model} burst {k}"):
                print(line)
        if with_temporal:
            temporal(gt_dir, frames, groups, obs, model, params)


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
    return 0


if __name__ == "__main__":
    sys.exit(main())
