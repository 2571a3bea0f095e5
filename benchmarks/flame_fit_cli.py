"""End-to-end benchmark of the ``flamectl flame-fit`` command at growing session lengths.

Usage: ``python benchmarks/flame_fit_cli.py [SESSION] [--sizes 150 1000 10000] [--jobs-size 1000]``

Builds sessions of each size by repeating the frames of SESSION (default
../shared/data/flame-sample) under new ids — the images are copied once into each built session
and shared by its frame lines, so the session stays inside its folder —, then times the whole
command (process start, session parse, every fit, the fits file) in a child process, once per
size, after one warm-up run (numba's cache warm). Prints wall and CPU time, frames/s and the CPU
cost per frame relative to the smallest size: a cost ratio that grows with the size means a
super-linear path (issue 15: the session was once re-parsed for every frame). The fixed start-up
(a one-frame session) and the per-frame slope (least squares over the sizes) are printed apart;
"net ms/frame" is a size's CPU time less that start-up, per further frame, and "net ratio" its
ratio to the smallest size's: constant (within the machine's noise) for a linear command.
Then ``--jobs 1`` against ``--jobs 2`` at ``--jobs-size`` frames: wall and CPU time, the wall
speed-up, and the load average (on a shared machine the wall speed-up is bounded by free cores).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def build_session(src: Path, dest: Path, n: int) -> Path:
    """A session of ``n`` frames: SESSION's frames repeated under ids ``r000001`` ..."""
    dest.mkdir(parents=True)
    shutil.copy(src / "session.yaml", dest / "session.yaml")
    shutil.copytree(src / "thermal", dest / "thermal")
    lines = [json.loads(x) for x in (src / "frames.jsonl").read_text().splitlines() if x.strip()]
    with open(dest / "frames.jsonl", "w", encoding="utf-8") as fh:
        for i in range(n):
            rec = dict(lines[i % len(lines)])
            rec["id"] = f"r{i + 1:06d}"
            fh.write(json.dumps(rec) + "\n")
    return dest


def time_command(session: Path, extra: list[str]) -> tuple[float, float]:
    """(wall s, CPU s) of ``flamectl -q flame-fit SESSION EXTRA...`` in a fresh process.

    CPU time (user + system of the command and its workers) is the fairer figure on a machine
    shared with other jobs; wall time is what a user waits."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "OPENBLAS_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "flamectl", "-q", "flame-fit", str(session), *extra]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, cwd=REPO, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def _load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.1f} (5 min {five:.1f}) on {os.cpu_count()} cores"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "session", nargs="?", type=Path, default=REPO.parent / "shared/data/flame-sample"
    )
    ap.add_argument("--sizes", type=int, nargs="+", default=[150, 1000, 10000])
    ap.add_argument(
        "--jobs-size", type=int, default=1000, help="frames of the --jobs 1/2 run (0: skip)"
    )
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="flamefit-bench-") as tmp:
        warm = build_session(args.session, Path(tmp) / "warm", 4)
        time_command(warm, [])  # numba cache, OS page cache
        one = build_session(args.session, Path(tmp) / "one", 1)
        w1, c1 = time_command(one, [])
        print(f"fixed start-up (1-frame session): wall {w1:.2f} s, CPU {c1:.2f} s; {_load()}")
        base: float | None = None
        print(
            f"{'frames':>8} {'wall s':>8} {'CPU s':>8} {'frames/s':>9} {'frames/CPU-s':>12} "
            f"{'CPU ms/frame':>12} {'cost ratio':>10} {'net ms/frame':>12} {'net ratio':>9}"
        )
        net_base: float | None = None
        pts: list[tuple[int, float, float]] = []
        for n in args.sizes:
            sess = build_session(args.session, Path(tmp) / f"s{n}", n)
            wall, cpu = time_command(sess, [])
            pts.append((n, wall, cpu))
            per = cpu / n
            base = per if base is None else base
            net = (cpu - c1) / max(n - 1, 1)  # CPU per frame past the 1-frame run's start-up
            net_base = net if net_base is None else net_base
            print(
                f"{n:8d} {wall:8.2f} {cpu:8.2f} {n / wall:9.1f} {n / cpu:12.1f} "
                f"{1000 * per:12.2f} {per / base:10.2f} {1000 * net:12.2f} {net / net_base:9.2f}",
                flush=True,
            )
            shutil.rmtree(sess)
        if len(pts) >= 2:
            ns = [p[0] for p in pts]
            for what, col in (("wall", 1), ("CPU", 2)):
                ys = [p[col] for p in pts]
                mn, my = sum(ns) / len(ns), sum(ys) / len(ys)
                slope = sum((x - mn) * (y - my) for x, y in zip(ns, ys, strict=True)) / sum(
                    (x - mn) ** 2 for x in ns
                )
                print(
                    f"{what}: {1000 * slope:.2f} ms per frame ({1 / slope:.0f} frames/s) "
                    f"+ {my - slope * mn:.2f} s fixed; {_load()}"
                )
        if args.jobs_size > 0:
            sess = build_session(args.session, Path(tmp) / "jobs", args.jobs_size)
            res = {}
            for jobs in (1, 2):
                res[jobs] = time_command(sess, ["--jobs", str(jobs)])
                wall, cpu = res[jobs]
                print(
                    f"--jobs {jobs} at {args.jobs_size} frames: wall {wall:.2f} s "
                    f"({args.jobs_size / wall:.1f} frames/s), CPU {cpu:.2f} s; {_load()}",
                    flush=True,
                )
            (w_1, c_1), (w_2, c_2) = res[1], res[2]
            print(
                f"--jobs 2 vs 1: wall speed-up {w_1 / w_2:.2f}x; CPU time x{c_2 / c_1:.2f} "
                f"(CPU-bound ideal on 2 free cores: speed-up 2.00x at CPU x1.00)"
            )


if __name__ == "__main__":
    main()
