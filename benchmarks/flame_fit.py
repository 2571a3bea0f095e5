"""Benchmark of the full arc pipeline (steps 1–6 of issue #3) on one core.

Usage: ``python benchmarks/flame_fit.py [SESSION] [--model arc] [--repeat 10]``

Loads every frame of SESSION (default ../shared/data/flame-sample) into memory first (decoding
PNGs is not part of the pipeline), pins BLAS to one thread, then times ``fit_frame`` per frame:
prints frames per second and latency percentiles, both wall-clock and process CPU time (on a
machine shared with other jobs, CPU time is the fairer figure; wall time is what the robot sees),
each frame's cheapest repeat (the load-robust figure for comparing two trees on a busy machine),
a per-stage breakdown, the slowest frames, and the machine's own jitter on a constant workload.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import cv2
import numpy as np

from flamectl.flame import FitParams, fit_frame
from flamectl.io.capture import Session

REPO = Path(__file__).resolve().parents[1]


def _jitter(n: int = 200) -> tuple[float, float]:
    """p50 and p99 (ms) of a fixed ~3 ms pure-Python workload: how much this machine alone
    stretches a constant job (shared or virtualised cores make the fit's p99 look worse)."""
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        acc = 0
        for i in range(60_000):
            acc += i * i
        ts.append((time.perf_counter() - t0) * 1e3)
    p50, p99 = np.percentile(ts, [50, 99])
    return float(p50), float(p99)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("session", nargs="?", default=str(REPO.parent / "shared/data/flame-sample"))
    ap.add_argument("--model", default="arc")
    ap.add_argument("--repeat", type=int, default=10)
    ap.add_argument("--max-evals", type=int, default=None, help="override FitParams.max_evals")
    ap.add_argument(
        "--polish-evals", type=int, default=None, help="override FitParams.polish_evals"
    )
    ap.add_argument("--set", action="append", default=[], help="override FitParams: NAME=VALUE")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    s = Session.open(args.session)
    frames = s.frame_list()
    data = [({c: f.load_image(c) for c in ("cam0", "cam1")}, f.T_cam_nozzle) for f in frames]
    over: dict[str, object] = {"max_evals": args.max_evals, "polish_evals": args.polish_evals}
    for item in args.set:
        name, _, value = item.partition("=")
        over[name] = type(getattr(FitParams(), name, ""))(value)
    params = FitParams().with_overrides(**{k: v for k, v in over.items() if v is not None})
    fit_frame(data[0][0], s.cameras, data[0][1], s.threshold_K, params, args.model)  # warm caches
    wall: list[float] = []
    cpu: list[float] = []
    errors = 0
    evals: list[int] = []
    stages: dict[str, list[float]] = {}
    per_frame: dict[str, list[float]] = {}
    cpu_frame: dict[str, list[float]] = {}
    for _ in range(args.repeat):
        for f, (images, T) in zip(frames, data, strict=True):
            w0, c0 = time.perf_counter(), time.process_time()
            try:
                res = fit_frame(images, s.cameras, T, s.threshold_K, params, args.model)
            except Exception:
                errors += 1
            else:
                evals.append(res.n_evals)
                for k, v in res.stage_ms.items():
                    stages.setdefault(k, []).append(v)
            wall.append((time.perf_counter() - w0) * 1e3)
            cpu.append((time.process_time() - c0) * 1e3)
            per_frame.setdefault(f.id, []).append(wall[-1])
            cpu_frame.setdefault(f.id, []).append(cpu[-1])
    for name, v in (("wall", np.array(wall)), ("cpu", np.array(cpu))):
        p50, p90, p99 = np.percentile(v, [50, 90, 99])
        print(
            f"{args.model} {name:4s}: {1e3 / v.mean():6.1f} pairs/s  mean {v.mean():6.1f} ms  "
            f"p50 {p50:6.1f}  p90 {p90:6.1f}  p99 {p99:6.1f}  max {v.max():6.1f} ms  "
            f"(n={v.size}, errors={errors})"
        )
    # each frame's cheapest repeat: what the fit costs a core that no other job disturbs (on a
    # loaded machine the mean CPU time grows with cache and SMT contention; the minimum less so)
    best = np.array([min(v) for v in cpu_frame.values()])
    print(
        f"{args.model} cpu, each frame's minimum over {args.repeat} repeats: "
        f"{1e3 / best.mean():6.1f} pairs/s  mean {best.mean():6.2f} ms  max {best.max():6.2f} ms"
    )
    if evals:
        print(f"objective evaluations per frame: mean {np.mean(evals):.1f}, max {max(evals)}")
    if stages:
        print("mean ms per stage: " + ", ".join(f"{k} {np.mean(v):.1f}" for k, v in stages.items()))
    slow = sorted(per_frame.items(), key=lambda kv: -max(kv[1]))[:3]
    print("slowest frames (max ms): " + ", ".join(f"{k} {max(v):.1f}" for k, v in slow))
    j50, j99 = _jitter()
    print(
        f"machine jitter (constant workload): p50 {j50:.2f} ms, p99 {j99:.2f} ms "
        f"(p99/p50 = {j99 / j50:.2f}); load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
