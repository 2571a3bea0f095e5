"""The compiled scorer/renderer (flame/tube_jit.py) against the numpy reference path of tube.py."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from flame_synth import cameras, poses

from flamectl.flame import FitParams, tube_jit
from flamectl.flame.objective import SumIoU
from flamectl.flame.outline import render_silhouette, tube_runs
from flamectl.flame.raster import view_raster
from flamectl.flame.silhouette import observe
from flamectl.flame.viewset import ViewSet

pytestmark = pytest.mark.skipif(not tube_jit.available(), reason="numba not installed")

REPO = Path(__file__).resolve().parents[2]


def _setup(scale: int = 1) -> tuple[ViewSet, SumIoU]:
    cams, Ts = cameras(), poses()
    c = np.column_stack([0.03 * np.linspace(0, 1, 8) ** 2, np.zeros(8), np.linspace(0, 0.3, 8)])
    r = np.linspace(0.008, 0.025, 8)
    views = []
    for n in cams:
        m = render_silhouette(c, r, cams[n], Ts[n], 2)
        views.append(observe(np.where(m, 600.0, 290.0), cams[n], Ts[n], 373.15, FitParams()))
    vs = ViewSet([view_raster(cams[n], scale) for n in cams], [Ts[n] for n in cams])
    return vs, SumIoU(views)


def _random_tubes(rng: np.random.Generator, k: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Arcs and wiggly polylines from the nozzle, 5–60 cm long, radii 2 mm – 6 cm."""
    t = np.linspace(0.0, 1.0, n)
    out_c, out_r = [], []
    for _ in range(k):
        length = rng.uniform(0.05, 0.6)
        bend = rng.normal(0, 0.15, size=2)
        c = np.column_stack(
            [bend[0] * t**2 * length, bend[1] * t**2 * length, t * length]
        ) + rng.normal(0, 0.004, size=(n, 3)) * (t[:, None] > 0)
        r = np.exp(rng.uniform(np.log(0.002), np.log(0.06), size=n))
        out_c.append(c)
        out_r.append(r)
    return np.stack(out_c), np.stack(out_r)


def _reference(vs: ViewSet, obj: SumIoU, c: np.ndarray, r: np.ndarray) -> float:
    return obj.score_events(vs, *tube_runs(c, r, vs))


@pytest.mark.parametrize("n", [2, 6, 14])
def test_scores_match_numpy_reference(n: int) -> None:
    vs, obj = _setup()
    rng = np.random.default_rng(n)
    C, R = _random_tubes(rng, 60, n)
    got = tube_jit.score(C, R, vs, obj._table(vs), obj._n_obs)
    ref = np.array([_reference(vs, obj, C[k], R[k]) for k in range(C.shape[0])])
    # same geometry and pixel rule; the reference's hull vertices are float32
    np.testing.assert_allclose(got, ref, atol=5e-3)
    assert np.mean(np.abs(got - ref) < 1e-9) > 0.8


def test_edge_cases_match_reference() -> None:
    vs, obj = _setup()
    Ts = poses()
    cam1_in_H = np.linalg.inv(Ts["cam1"])[:3, 3]
    z = np.linspace(0, 0.25, 6)
    straight = np.column_stack([np.zeros(6), np.zeros(6), z])
    cases = {
        "widening": (straight, np.linspace(0.005, 0.03, 6)),
        "narrowing": (straight, np.linspace(0.03, 0.005, 6)),
        "first ball contains second": (straight, np.array([0.08, 0.01, 0.01, 0.01, 0.01, 0.01])),
        "repeated first centre": (np.vstack([straight[:1], straight[:-1]]), np.full(6, 0.02)),
        "camera inside a ball": (
            np.vstack([straight[:5], cam1_in_H]),
            np.array([0.01, 0.01, 0.01, 0.01, 0.01, 0.03]),
        ),
        "behind the end-effector camera": (
            np.column_stack([np.zeros(6), np.zeros(6), np.linspace(0, -0.3, 6)]),
            np.full(6, 0.02),
        ),
    }
    for name, (c, r) in cases.items():
        got = tube_jit.score(c[None], r[None], vs, obj._table(vs), obj._n_obs)[0]
        assert got == pytest.approx(_reference(vs, obj, c, r), abs=5e-3), name


def test_scoring_runs_compiled_code() -> None:
    vs, obj = _setup()
    C, R = _random_tubes(np.random.default_rng(4), 2, 6)
    tube_jit.score(C, R, vs, obj._table(vs), obj._n_obs)
    assert all(
        type(getattr(tube_jit, name)).__module__.startswith("numba") for name in tube_jit._KERNELS
    )


def test_non_finite_candidate_scores_minus_one() -> None:
    vs, obj = _setup()
    C, R = _random_tubes(np.random.default_rng(3), 3, 6)
    C[1, 2, 0] = np.nan
    R[2, 0] = np.inf
    got = tube_jit.score(C, R, vs, obj._table(vs), obj._n_obs)
    assert got[0] >= 0 and got[1] == -1.0 and got[2] == -1.0
    # a ball of radius 0 at a camera centre is finite; a non-finite pose is rejected
    Ts = poses()
    c = C[0].copy()
    c[3] = np.linalg.inv(Ts["cam0"])[:3, 3]
    r = R[0].copy()
    r[3] = 0.0
    assert np.isfinite(tube_jit.score(c[None], r[None], vs, obj._table(vs), obj._n_obs)[0])
    bad = ViewSet(vs.rasters, [np.full((4, 4), np.nan), Ts["cam1"]])
    assert tube_jit.score(C[:1], R[:1], bad, obj._table(vs), obj._n_obs)[0] == -1.0
    with pytest.raises(ValueError, match="N >= 2"):
        tube_jit.score(C[:, :1], R[:, :1], vs, obj._table(vs), obj._n_obs)


@pytest.mark.parametrize("scale", [1, 2])
def test_raster_matches_numpy_masks(scale: int) -> None:
    vs, _ = _setup(scale)
    C, R = _random_tubes(np.random.default_rng(10 + scale), 20, 10)
    for c, r in zip(C, R, strict=True):
        jit = vs.read(tube_jit.raster(c, r, vs))
        ref = vs.masks(*tube_runs(c, r, vs))
        for a, b in zip(jit, ref, strict=True):
            assert np.count_nonzero(a ^ b) <= 3


def test_fit_without_numba_still_works() -> None:
    """FLAMECTL_NO_JIT=1 (or no numba): the search falls back to the numpy path and fits."""
    code = (
        "import sys; sys.path[:0] = ['tests', 'tests/flame']\n"
        "import numpy as np\n"
        "from flame_synth import THRESHOLD_K, synth_flame\n"
        "from flamectl.flame import fit_frame, tube_jit\n"
        "assert not tube_jit.available()\n"
        "sf = synth_flame(np.array([0.0, 0.03, 0.16]), np.array([0.008, 0.014, 0.018, 0.02, 0.016]))\n"
        "r = fit_frame(sf.images, sf.cameras, sf.T_cam_nozzle, THRESHOLD_K)\n"
        "print(float(np.linalg.norm(np.asarray(r.model.params['midpoint']) - sf.X_M)))\n"
    )
    env = dict(os.environ, FLAMECTL_NO_JIT="1")
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True, check=True
    )
    assert float(out.stdout.strip().splitlines()[-1]) < 0.02
