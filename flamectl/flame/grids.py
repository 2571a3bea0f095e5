"""Even grids of one frame's fit without ``np.linspace``'s generic overhead (~10 µs a call, a
dozen calls a frame): the same float operations on scalars, and cached index grids."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def linspace(start: float, stop: float, num: int) -> Array:
    """``np.linspace(start, stop, num)`` of float scalars, value for value: ``i · step + start``
    with ``step = (stop − start) / (num − 1)``, the last value ``stop`` (numpy's own steps)."""
    start = float(start)
    stop = float(stop)
    y = np.arange(num, dtype=np.float64)
    if num > 1:
        delta = stop - start
        step = delta / (num - 1)
        if step == 0:  # numpy's special case (denormal step): divide, then scale
            y /= num - 1
            y *= delta
        else:
            y *= step
        y += start
        y[-1] = stop
    else:
        y *= stop - start  # num ≤ 1: numpy multiplies by the delta (0 · delta), then adds start
        y += start
    return y


@lru_cache(maxsize=64)
def _even_indices(lo: int, hi: int, k: int) -> NDArray[np.int64]:
    out = np.linspace(lo, hi, k).round().astype(np.int64)
    out.setflags(write=False)
    return out


def even_indices(lo: int, hi: int, k: int) -> NDArray[np.int64]:
    """``np.linspace(lo, hi, k).round().astype(int)``: ``k`` evenly spread whole numbers from
    ``lo`` to ``hi`` (numpy's half-to-even rounding), cached (read-only; a frame's boundary and
    GP subsamples repeat the same few sizes)."""
    return _even_indices(int(lo), int(hi), int(k))
