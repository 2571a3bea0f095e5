"""`flamectl flame-fit SESSION... --jobs N [--scheduler]`: a batch equals the serial runs, on a
local process pool and on a Dask LocalCluster; a broken frame or session never loses the batch."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from shared_data import FLAME_SAMPLE, need_shared

from flamectl.cli.main import app
from flamectl.errors import FlamectlError

N_FRAMES = 10  # per copy: enough for several chunks per session, quick on a loaded machine


def _copies(tmp_path: Path, n: int) -> list[Path]:
    src = need_shared(FLAME_SAMPLE)
    out = []
    for i in range(n):
        dst = tmp_path / f"s{i}"
        shutil.copytree(src, dst)
        lines = (dst / "frames.jsonl").read_text().splitlines()
        (dst / "frames.jsonl").write_text("\n".join(lines[i : i + N_FRAMES]) + "\n")
        out.append(dst)
    return out


def _fits(path: Path) -> list[dict]:
    return [
        {k: v for k, v in json.loads(x).items() if k != "ms"} for x in path.read_text().splitlines()
    ]


def _serial(sessions: list[Path]) -> dict[str, list[dict]]:
    from flamectl.cli import flamefit

    ref = {}
    for s in sessions:
        flamefit._worker.clear()  # see conftest.py: the serial path's per-process frame cache
        run = CliRunner().invoke(app, ["-q", "flame-fit", str(s), "--model", "arc"])
        assert run.exit_code == 0, run.output
        ref[s.name] = _fits(s / "fits-arc.jsonl")
        (s / "fits-arc.jsonl").unlink()
    return ref


def test_local_pool_batch_equals_serial(tmp_path: Path) -> None:
    sessions = _copies(tmp_path, 3)
    ref = _serial(sessions)
    # a corrupt image in one frame of one session: an error record, the rest fitted
    frame_ids = [
        json.loads(x)["id"] for x in (sessions[1] / "frames.jsonl").read_text().splitlines()
    ]
    broken_id = frame_ids[0]
    (sessions[1] / "thermal" / f"{broken_id}_cam0.png").write_bytes(b"not a png")
    run = CliRunner().invoke(app, ["-q", "flame-fit", *map(str, sessions), "--jobs", "2"])
    assert run.exit_code == 0, run.output
    for s in sessions:
        got = _fits(s / "fits-arc.jsonl")
        assert [r["id"] for r in got] == [r["id"] for r in ref[s.name]]
        for a, b in zip(ref[s.name], got, strict=True):
            if s is sessions[1] and a["id"] == broken_id:
                assert "error" in b and "not a PNG file" in b["error"]
            else:
                assert a == b
    assert not list(tmp_path.glob("*/fits-arc.jsonl.part"))
    # and `flamectl report` reads the batch's files: one row per fitted frame of every session
    rep = CliRunner().invoke(
        app, ["-q", "report", *map(str, sessions), "--out", str(tmp_path / "r"), "--format", "md"]
    )
    assert rep.exit_code == 0, rep.output
    rows = (tmp_path / "r" / "frames.csv").read_text().splitlines()[1:]
    assert sorted({r.split(",")[0] for r in rows}) == ["s0", "s1", "s2"]
    assert len(rows) == 3 * N_FRAMES


def test_dask_local_cluster_equals_serial_and_survives_a_broken_session(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    sessions = _copies(tmp_path, 2)
    ref = _serial(sessions)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "session.yaml").write_text("format: something-else\n")
    with (
        distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster,
    ):
        run = CliRunner().invoke(
            app,
            [
                "-q",
                "flame-fit",
                str(sessions[0]),
                str(broken),
                str(sessions[1]),
                "--scheduler",
                cluster.scheduler_address,
            ],
        )
    assert isinstance(run.exception, FlamectlError), run.output
    assert "1 of 3 session(s) failed" in str(run.exception) and "broken" in str(run.exception)
    for s in sessions:
        assert _fits(s / "fits-arc.jsonl") == ref[s.name]


def test_unreachable_scheduler_is_one_line(tmp_path: Path) -> None:
    sessions = _copies(tmp_path, 1)
    run = CliRunner().invoke(
        app, ["-q", "flame-fit", str(sessions[0]), "--scheduler", "tcp://127.0.0.1:9"]
    )
    assert isinstance(run.exception, FlamectlError)
    assert "no Dask scheduler answers at tcp://127.0.0.1:9" in str(run.exception)
