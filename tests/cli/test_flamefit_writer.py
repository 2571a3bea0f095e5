"""The fits writer's fast path writes the lines the general JSONL appender writes."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flamectl.io.atomic import JsonlAppender
from flamectl.io.fits import FitsWriter, read_fits


def test_fits_writer_lines_equal_the_general_appender(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    records = [
        {
            "id": "000001",
            "model": "arc",
            "center": np.round(rng.normal(size=(24, 3)), 5).tolist(),
            "radius": np.round(rng.uniform(size=24), 5).tolist(),
            "score": {"cam0": {"precision": 0.9, "iou": 0.8}},
            "tip_std_m": [0.001, 0.002, 0.0],
            "ms": 4.5,
        },
        {"id": "000002", "model": "arc", "error": "no flame visible in cam1"},
        # the general path: numpy values, a NaN, a tuple
        {
            "id": np.str_("000003"),
            "center": np.zeros((2, 3)),
            "radius": [np.float32(0.5), float("nan")],
            "n": np.int64(3),
            "ok": np.bool_(True),
            "t": (1, 2.5),
            "x": np.float64(0.1),
        },
    ]
    with FitsWriter(tmp_path / "a.jsonl") as fast, JsonlAppender(tmp_path / "b.jsonl") as ref:
        for rec in records:
            fast.append(rec)
            ref.append(rec)
    assert (tmp_path / "a.jsonl").read_bytes() == (tmp_path / "b.jsonl").read_bytes()
    assert list(read_fits(tmp_path / "a.jsonl")) == ["000001", "000002", "000003"]
