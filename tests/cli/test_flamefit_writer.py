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


def test_fits_writer_flushes_every_record_and_fsyncs_in_groups(tmp_path: Path, monkeypatch) -> None:
    import os

    import flamectl.io.fits as fits

    synced: list[int] = []
    real = os.fsync
    clock = [100.0]
    monkeypatch.setattr(fits.os, "fsync", lambda fd: (synced.append(fd), real(fd)))
    monkeypatch.setattr(fits.time, "monotonic", lambda: clock[0])
    path = tmp_path / "f.jsonl"
    w = FitsWriter(path)
    for i in range(200):
        clock[0] += 0.01  # 100 records a second
        w.append({"id": f"{i:06d}", "model": "arc", "error": "x"})
        # on disk for any other reader (and for a kill -9) as soon as append returns
        assert path.read_text().count("\n") == i + 1
    assert len(synced) == 8  # one fsync per FSYNC_INTERVAL_S (0.25 s), not one per record
    clock[0] += 0.01
    w.append({"id": "last"})
    w.close()
    assert len(synced) == 9  # close fsyncs what is not yet on disk, before any rename
    w2 = FitsWriter(tmp_path / "g.jsonl")
    w2.close()
    assert len(synced) == 9  # nothing written, nothing to sync
