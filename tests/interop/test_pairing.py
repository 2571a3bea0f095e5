"""Pairing images of several cameras by time (flamectl.io.rosbag_import._pairs)."""

from __future__ import annotations

from flamectl.io.rosbag_import import _pairs

MS = 1_000_000


def test_nearest_partner_within_tolerance_each_used_once() -> None:
    index = {
        "cam0": [(0, "c0"), (100 * MS, "c0"), (200 * MS, "c0"), (300 * MS, "c0")],
        # out of order in the log; 295 ms is nearer 300 than 205 is to 200, 500 has no partner
        "cam1": [(5 * MS, "c1"), (295 * MS, "c1"), (205 * MS, "c1"), (500 * MS, "c1")],
    }
    pairs = _pairs(index, ["cam0", "cam1"], 10 * MS)
    assert pairs == [{"cam0": 0, "cam1": 0}, {"cam0": 2, "cam1": 2}, {"cam0": 3, "cam1": 1}]


def test_a_partner_is_not_used_twice() -> None:
    index = {"cam0": [(0, "a"), (2 * MS, "a")], "cam1": [(1 * MS, "b")]}
    assert _pairs(index, ["cam0", "cam1"], 5 * MS) == [{"cam0": 0, "cam1": 0}]


def test_counts_follow_endianness_and_row_padding() -> None:
    import numpy as np

    from flamectl.io.rosbag_import import _counts

    img = np.array([[1, 2, 3], [40000, 5, 65535]], dtype=np.uint16)
    pad = 4  # bytes of padding per row (step > 2 * width)
    for big, dtype in ((False, "<u2"), (True, ">u2")):
        rows = [img[r].astype(dtype).tobytes() + b"\0" * pad for r in range(2)]
        got = _counts(b"".join(rows), 3, 2, 6 + pad, big, "x")
        assert got.dtype == np.uint16 and np.array_equal(got, img)
