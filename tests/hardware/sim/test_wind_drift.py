"""The plot's slowly drifting wind (:meth:`flamectl.hardware.sim.wind.Wind.drifting`): deterministic
per seed, slow (minutes), and the single-weed trial's wind left exactly as it was."""

from __future__ import annotations

import numpy as np

from flamectl.config.loader import load_config
from flamectl.config.schema import PlotConfig
from flamectl.hardware.sim.environment import Environment

# the single-weed environment's wind (seed 7) at t = 10, 20, ..., 60 s, as recorded on the tree
# before the drift existed: a plot-only feature must not move one of these draws
GOLDEN_XY = {
    "light": [
        (0.679603128819, 0.563678276809),
        (0.617521102592, 0.42388068498),
        (0.54799932501, 0.436564695422),
        (0.747469928134, 0.075104094947),
        (1.612419772663, 0.385063751988),
        (0.759088879655, 0.164928066171),
    ],
    "strong": [
        (3.634553784153, 3.271610990136),
        (3.49351257491, 2.13497953186),
        (2.866125952567, 2.139094287435),
        (4.195771314586, 0.541877373406),
        (5.422467010873, 1.84094268705),
        (7.087643396519, 2.303346146163),
    ],
}


def _env(seed: int, kind: str, plot: PlotConfig | None) -> Environment:
    sc = load_config(None).sim.model_copy(update={"wind": kind})
    r = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(10)]
    return Environment(sc, r[0], r[1], r[2], plot)


def _run(env: Environment, seconds: float, every_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(wind samples (K, 2), mean-wind samples (K, 2)) every ``every_s`` for ``seconds``."""
    n, k = round(seconds / 0.02), round(every_s / 0.02)
    v, m = [], []
    for i in range(1, n + 1):
        env.advance(0.02)
        if i % k == 0:
            v.append(env.wind.at(env.t)[:2])
            m.append(env.wind.mean[:2])
    return np.array(v), np.array(m)


def test_the_single_weed_wind_is_unchanged() -> None:
    for kind, golden in GOLDEN_XY.items():
        env = _env(7, kind, None)
        v, m = _run(env, 60.0, 10.0)
        np.testing.assert_allclose(v, np.array(golden), rtol=0, atol=1e-9)
        assert np.ptp(m, axis=0).max() == 0.0  # no drift of the mean


def test_the_plot_wind_drifts_deterministically_per_seed() -> None:
    plot = PlotConfig.for_simulator(1, 2.0, 0)
    a = _run(_env(3, "light", plot), 600.0, 5.0)[0]
    b = _run(_env(3, "light", plot), 600.0, 5.0)[0]
    c = _run(_env(4, "light", plot), 600.0, 5.0)[0]
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_the_plot_wind_drifts_slowly_over_minutes() -> None:
    plot = PlotConfig.for_simulator(1, 2.0, 0)
    turns, first_s = [], []
    for seed in range(6):
        env = _env(seed, "light", plot)
        start = (env.wind.speed0_mps, env.wind.direction0_rad)
        flat = _env(seed, "light", None).wind
        # the drawn mean is the single-weed one (the drift has its own generator)
        assert start == (flat.speed0_mps, flat.direction0_rad)
        _, mean = _run(env, 900.0, 1.0)
        ang = np.unwrap(np.arctan2(mean[:, 1], mean[:, 0]))
        turns.append(float(np.ptp(ang)))
        first_s.append(float(np.sqrt(np.mean(np.diff(ang) ** 2))))
        speed = np.hypot(mean[:, 0], mean[:, 1])
        assert speed.min() >= 0.15 - 1e-9 and speed.max() <= 1.2 + 1e-9  # still a light wind
    # over 15 minutes the mean direction turns (the plot must re-estimate) ...
    assert np.median(turns) > np.radians(10.0)
    # ... but from one second to the next by a few degrees at most (rms; minutes, not gusts)
    assert max(first_s) < np.radians(3.0)
