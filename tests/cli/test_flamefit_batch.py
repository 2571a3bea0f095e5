"""`flamectl flame-fit SESSION --jobs N`: the batch path parses a session's frame list once,
whatever its length (a chunk that re-parsed it made a long session quadratic, issue 15), and
every flame-fit path writes the same record for a frame."""

from __future__ import annotations

import sys
from concurrent.futures import Future
from pathlib import Path
from typing import Any

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "flame"))
from flame_synth import THRESHOLD_K, synth_flame

from flamectl.errors import FitError
from flamectl.flame import FitParams
from flamectl.interop import batch
from flamectl.io.capture import Session, SessionWriter


class _InlinePool:
    """batch._Pool run in this process, so the parse counter sees the workers' parses."""

    def __init__(self, jobs: int, scheduler: str | None) -> None:
        pass

    def submit(self, job: batch.FitJob) -> Future[list[dict[str, Any]]]:
        fut: Future[list[dict[str, Any]]] = Future()
        fut.set_result(batch.fit_chunk(job))
        return fut

    def completed(self, futures: list[Any]) -> list[Any]:
        return futures

    result = staticmethod(batch._Pool.result)

    def close(self) -> None:
        pass


def _session(root: Path, n: int) -> Path:
    sf = synth_flame(np.array([0.0, 0.02, 0.15]), np.array([0.01, 0.015, 0.02, 0.02, 0.015]))
    with SessionWriter(root, sf.cameras, THRESHOLD_K) as w:
        for i in range(n):
            w.add(sf.images, sf.T_cam_nozzle, 0.1 * i, labels={"wind": "light"})
    return root


def test_batch_parses_each_session_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def fake_fit(*a: Any, **k: Any) -> Any:  # the fit itself is not what is counted here
        raise FitError("not fitted in this test")

    monkeypatch.setattr(batch, "fit_frame", fake_fit)
    monkeypatch.setattr(batch, "_Pool", _InlinePool)
    real_frames, parses = Session.frames, []

    def counting(self: Session, *a: Any, **k: Any) -> Any:
        parses.append(1)
        return real_frames(self, *a, **k)

    monkeypatch.setattr(Session, "frames", counting)
    counts = {}
    for n in (4, 40):
        root = _session(tmp_path / f"s{n}", n)
        parses.clear()
        res = batch.run_batch(
            [root], ["arc"], FitParams(), None, lambda s, m: s / f"fits-{m}.jsonl", chunk=2
        )
        assert not res.failures
        recs = res.records[(str(root), "arc")]
        assert [r["id"] for r in recs] == [f"{i + 1:06d}" for i in range(n)]
        assert all("not fitted" in r["error"] for r in recs)
        counts[n] = len(parses)
    assert counts[4] == counts[40] == 1, counts


def test_one_record_function_for_every_path(tmp_path: Path) -> None:
    """The serial command's worker and the batch's chunks call the same function."""
    from flamectl.cli import flamefit

    root = _session(tmp_path / "s", 1)
    s = Session.open(root)
    frame = s.frame_list()[0]
    rec = batch.frame_record(s, frame, THRESHOLD_K, FitParams(), "arc")
    flamefit._init_worker(str(root), FitParams(), THRESHOLD_K)
    try:
        rec2 = flamefit._fit_one((0, "arc"))
    finally:
        flamefit._worker.clear()
    job = batch.FitJob(str(root), "arc", 0, 1, THRESHOLD_K, FitParams(), (frame,))
    (rec3,) = batch.fit_chunk(job)
    for r in (rec, rec2, rec3):
        r.pop("ms")
    assert rec == rec2 == rec3
    assert rec["_wind"] == "light" and "center" in rec
