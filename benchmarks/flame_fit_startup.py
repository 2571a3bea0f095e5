"""Where the fixed start-up of ``flamectl flame-fit`` goes (issue 15: 150 frames/s at 150 frames
needs it far below a second).

Usage: ``python benchmarks/flame_fit_startup.py [SESSION] [--repeat 3]``

Runs, each in a fresh child process pinned to one core (after one warm-up run: numba's cache and
the OS page cache warm), and prints their CPU time (user + system), the cheapest of ``--repeat``:

- ``python -c pass`` (the interpreter and site-packages' start-up);
- the whole command on a one-frame copy of SESSION (``flamectl -q flame-fit``);
- the same steps as the command, one phase at a time in one process: the imports (numpy, OpenCV,
  typer with pydantic, rich, flamectl's CLI, the capture reader, the flame package), numba's own
  import and the set-up of its CPU target (the registries every first compile or cache load
  builds: numba imports scipy.linalg and cffi there), the config, the session, the images, the
  first fit (numba loads each compiled entry point from its on-disk cache: counted, with their
  total), a second fit.

The phases that are numba's own (its import and target set-up) are the floor of any run that
uses the compiled fit; the rest is the project's.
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
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

_PHASES = r"""
import json, os, sys, time
pt = time.process_time
marks = [("interpreter start", pt())]
def mark(name):
    marks.append((name, pt()))
import numpy; mark("import numpy")
import cv2; mark("import cv2 (OpenCV)")
import yaml; mark("import yaml")
import click, rich.console; mark("import click + rich.console")
import typer, typer._adapters; mark("import typer (+ pydantic: its parameter coercion)")
import flamectl.cli.main, flamectl.cli.flamefit; mark("import flamectl CLI (main, flamefit)")
import flamectl.io.capture, flamectl.interop.batch; mark("import flamectl.io.capture, interop.batch")
import flamectl.flame; mark("import flamectl.flame")
loads = []
if os.environ.get("FLAMECTL_NO_JIT", "") in ("", "0"):
    import numba; mark("import numba (numba's own)")
    from numba.core.registry import cpu_target
    cpu_target.target_context.refresh(); mark("numba CPU target set-up (numba's own)")
    from numba.core import caching
    _load = caching.Cache.load_overload
    def load_overload(self, sig, ctx):
        t = pt(); out = _load(self, sig, ctx); loads.append((self._name, pt() - t)); return out
    caching.Cache.load_overload = load_overload
from flamectl.cli.flamefit import _params_from_config
params, _, _ = _params_from_config(None); mark("config (pydantic schema, YAML)")
from flamectl.io.capture import Session
from flamectl.flame import fit_frame
s = Session.open(sys.argv[1]); frames = s.frame_list(); mark("session open + frame list")
f = frames[0]
images = {c: f.load_image(c) for c in f.images if c in s.cameras}; mark("two images")
fit_frame(images, s.cameras, f.T_cam_nozzle, s.threshold_K, params, "arc")
mark(f"first fit ({len(loads)} cache loads: {1e3 * sum(t for _, t in loads):.0f} ms)")
fit_frame(images, s.cameras, f.T_cam_nozzle, s.threshold_K, params, "arc"); mark("second fit")
print(json.dumps({"marks": marks, "loads": loads}))
"""


def _child_cpu(cmd: list[str]) -> tuple[float, str]:
    """(CPU s of the child, its stdout), on one core with one BLAS thread."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "OPENBLAS_NUM_THREADS": "1"}
    if shutil.which("taskset"):
        cmd = ["taskset", "-c", str(min(os.sched_getaffinity(0))), *cmd]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    out = subprocess.run(cmd, check=True, env=env, cwd=REPO, capture_output=True, text=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return cpu, out.stdout


def main() -> None:
    sys.path.insert(0, str(REPO / "benchmarks"))
    from flame_fit_cli import build_session

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "session", nargs="?", type=Path, default=REPO.parent / "shared/data/flame-sample"
    )
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="flamefit-startup-") as tmp:
        one = build_session(args.session, Path(tmp) / "one", 1)
        cli = [sys.executable, "-m", "flamectl", "-q", "flame-fit", str(one)]
        phases = [sys.executable, "-c", _PHASES, str(one)]
        _child_cpu(cli)  # warm: numba's cache, the page cache
        best: dict[str, float] = {}
        runs = []
        for _ in range(args.repeat):
            for name, cmd in (("python -c pass", [sys.executable, "-c", "pass"]), ("cli", cli)):
                cpu, _ = _child_cpu(cmd)
                best[name] = min(best.get(name, cpu), cpu)
            cpu, out = _child_cpu(phases)
            runs.append((cpu, json.loads(out.strip().splitlines()[-1])))
        one_, five, _ = os.getloadavg()
        print(f"load average {one_:.1f} (5 min {five:.1f}) on {os.cpu_count()} cores")
        print(f"python -c pass: CPU {best['python -c pass']:.3f} s")
        print(f"flamectl -q flame-fit (1 frame): CPU {best['cli']:.3f} s")
        cpu, doc = min(runs, key=lambda r: r[0])
        print(f"the command's phases in one process (CPU {cpu:.3f} s in all):")
        prev = 0.0
        for name, t in doc["marks"]:
            print(f"  {1e3 * (t - prev):7.1f} ms  {name}")
            prev = t
        if doc["loads"]:
            print(
                "  numba cache loads of the first fit (ms): "
                + ", ".join(
                    f"{n.split()[1] if n.startswith('<function') else n} {1e3 * t:.1f}"
                    for n, t in doc["loads"]
                )
            )


if __name__ == "__main__":
    main()
