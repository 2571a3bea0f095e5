"""The simulated thermal cameras' radiometry: band radiance in the Lepton's band and the flame's
two-layer medium.

Shared by the renderer (:mod:`~.render`, which mixes radiance along each pixel ray) and the flame's
ground truth (:meth:`~.flame.FlameState.truth`, which thresholds what a side-on camera would read),
so both see the same flame; it imports nothing else of the simulator.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

C2_OVER_LAMBDA_K = 14388.0 / 10.0  # second radiation constant / 10 µm
SATURATION_K = 655.35

LAYERS = ((0.55, 1.0, 0.6), (1.0, 0.42, 0.4))
"""The flame's two layers: (σ scale, fraction of the excess temperature, share of the absorption)."""


def band_radiance(T: NDArray[np.floating]) -> NDArray[np.float64]:
    """Planck radiance at 10 µm, arbitrary units (monotonic in T)."""
    return 1.0 / np.expm1(C2_OVER_LAMBDA_K / np.maximum(np.asarray(T, dtype=np.float64), 1.0))


def brightness_temperature(L: NDArray[np.floating]) -> NDArray[np.float64]:
    """The temperature (K) whose :func:`band_radiance` is ``L`` (its inverse)."""
    return C2_OVER_LAMBDA_K / np.log1p(1.0 / np.maximum(np.asarray(L, dtype=np.float64), 1e-30))
