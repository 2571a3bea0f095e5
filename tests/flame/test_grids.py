"""flame/grids.py: numpy's linspace value for value, and the cached index grids."""

from __future__ import annotations

import numpy as np
import pytest

from flamectl.flame import grids


def test_linspace_equals_numpy_bit_for_bit() -> None:
    rng = np.random.default_rng(0)
    cases = [(0.0, 1.0, 6), (0.0, 0.0, 5), (1e-310, 2e-310, 7), (3.0, -2.0, 2), (2.0, 5.0, 1)]
    for _ in range(500):
        a, b = rng.normal(0, 10 ** rng.uniform(-6, 3), 2)
        cases.append((float(a), float(b), int(rng.integers(1, 40))))
    for a, b, n in cases:
        got = grids.linspace(a, b, n)
        np.testing.assert_array_equal(got, np.linspace(a, b, n), err_msg=f"{a}, {b}, {n}")
        assert got.view(np.int64).tolist() == np.linspace(a, b, n).view(np.int64).tolist()
    # the test can fail: dividing the index first (i / (n − 1) · delta) differs somewhere
    n = 21
    assert any(
        (np.arange(n) / (n - 1) * (x + 0.6 - x) + x != grids.linspace(x, x + 0.6, n)).any()
        for x in rng.uniform(0, 1, 200)
    )


@pytest.mark.parametrize(
    ("lo", "hi", "k"), [(0, 227, 120), (0, 9, 5), (1, 10, 5), (1, 4, 5), (0, 5, 5)]
)
def test_even_indices_equal_rounded_linspace(lo: int, hi: int, k: int) -> None:
    got = grids.even_indices(lo, hi, k)
    np.testing.assert_array_equal(got, np.linspace(lo, hi, k).round().astype(int))
    assert grids.even_indices(lo, hi, k) is got  # cached
    assert not got.flags.writeable
    # other arguments are another entry, not this one
    assert not np.array_equal(grids.even_indices(lo, hi + 7, k), got)
