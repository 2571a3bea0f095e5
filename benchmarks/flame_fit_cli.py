"""End-to-end benchmark of the ``flamectl flame-fit`` command at growing session lengths.

Usage: ``python benchmarks/flame_fit_cli.py [SESSION] [--sizes 150 1000 10000] [--jobs 1]``

Builds sessions of each size by repeating the frames of SESSION (default
../shared/data/flame-sample) under new ids — the images are copied once into each built session
and shared by its frame lines, so the session stays inside its folder —, then times the whole
command (process start, session parse, every fit, the fits file) in a child process, once per
size, after one warm-up run (numba's cache warm). Prints wall and CPU time, frames/s and the CPU
cost per frame relative to the smallest size: a cost ratio that grows with the size means a super-linear
path (issue 15: the session was once re-parsed for every frame).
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


def time_command(session: Path, jobs: int) -> tuple[float, float]:
    """(wall s, CPU s) of ``flamectl flame-fit SESSION -q -j JOBS`` in a fresh process.

    CPU time (user + system of the command and its workers) is the fairer figure on a machine
    shared with other jobs; wall time is what a user waits."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "OPENBLAS_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "flamectl", "-q", "flame-fit", str(session), "-j", str(jobs)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, cwd=REPO, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "session", nargs="?", type=Path, default=REPO.parent / "shared/data/flame-sample"
    )
    ap.add_argument("--sizes", type=int, nargs="+", default=[150, 1000, 10000])
    ap.add_argument("--jobs", "-j", type=int, default=1)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="flamefit-bench-") as tmp:
        warm = build_session(args.session, Path(tmp) / "warm", 4)
        time_command(warm, 1)  # numba cache, OS page cache
        base: float | None = None
        print(
            f"{'frames':>8} {'wall s':>8} {'CPU s':>8} {'frames/s':>9} {'frames/CPU-s':>12} "
            f"{'CPU ms/frame':>12} {'cost ratio':>10}"
        )
        for n in args.sizes:
            sess = build_session(args.session, Path(tmp) / f"s{n}", n)
            wall, cpu = time_command(sess, args.jobs)
            per = cpu / n
            base = per if base is None else base
            print(
                f"{n:8d} {wall:8.2f} {cpu:8.2f} {n / wall:9.1f} {n / cpu:12.1f} "
                f"{1000 * per:12.2f} {per / base:10.2f}",
                flush=True,
            )
            shutil.rmtree(sess)


if __name__ == "__main__":
    main()
