"""Accuracy of flame-fit on a capture session with voxel ground truth (default: flame-sample).

Usage: ``python benchmarks/flame_accuracy.py [SESSION] [--gt DIR] [--models arc,line]
[--max-evals N] [--polish-evals N]``

Prints per model the paper's Table I figures (mean reprojection precision and 2-D IoU per wind
label and overall) and the 3-D figures against the ground truth (voxel IoU, tip error). The
constants of :class:`flamectl.flame.FitParams` are not tuned to this data; this script only
reports.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from flamectl.flame import FitParams, evaluate_3d, fit_frame
from flamectl.io.capture import Session
from flamectl.io.gt import read_truth, read_truth_index

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("session", nargs="?", default=str(REPO.parent / "shared/data/flame-sample"))
    ap.add_argument("--gt", default=None, help="ground-truth folder (default: SESSION-gt)")
    ap.add_argument("--models", default="arc,line")
    ap.add_argument("--max-evals", type=int, default=None)
    ap.add_argument("--polish-evals", type=int, default=None)
    ap.add_argument("--set", action="append", default=[], help="override FitParams: NAME=VALUE")
    args = ap.parse_args()
    session = Path(args.session)
    gt_dir = Path(args.gt) if args.gt else session.with_name(session.name + "-gt")
    over: dict[str, object] = {"max_evals": args.max_evals, "polish_evals": args.polish_evals}
    for item in args.set:
        name, _, value = item.partition("=")
        over[name] = type(getattr(FitParams(), name, ""))(value)
    params = FitParams().with_overrides(**{k: v for k, v in over.items() if v is not None})
    s = Session.open(session)
    index = read_truth_index(gt_dir)
    frames = [
        (f.wind, {c: f.load_image(c) for c in ("cam0", "cam1")}, f.T_cam_nozzle, f.id)
        for f in s.frames()
    ]
    winds = sorted({w for w, *_ in frames})
    print(f"{len(frames)} frames, winds {winds}")
    for model in args.models.split(","):
        rows = []
        for wind, images, T, fid in frames:
            truth = read_truth(gt_dir, fid, index.get(fid))
            r = fit_frame(images, s.cameras, T, s.threshold_K, params, model)
            ev = evaluate_3d(
                r.model.tube, r.model.tip, truth.occ, truth.origin, truth.voxel, truth.tip
            )
            rows.append(
                (
                    wind,
                    float(np.mean([v["precision"] for v in r.score.values()])),
                    float(np.mean([v["iou"] for v in r.score.values()])),
                    ev.iou,
                    ev.tip_error_m,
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
            f" (median {100 * np.median(a[:, 3]):.1f})"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
