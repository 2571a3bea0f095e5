"""`flamectl import`: a ROS 2 bag written by rosbags from flame-sample → a session → flame-fit."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from bagmaker import write_bag
from shared_data import FLAME_SAMPLE, need_shared

from flamectl.cli import flamefit
from flamectl.cli.main import app
from flamectl.errors import FormatError
from flamectl.geometry.transforms import matrix_from_rotvec
from flamectl.io.capture import Session
from flamectl.io.tf_buffer import TfBuffer, TfError

CAMS = ["--camera", "cam0=/cam0/image_raw", "--camera", "cam1=/cam1/image_raw"]


def _import(bag: Path, out: Path, *extra: str):
    return CliRunner().invoke(app, ["import", str(bag), "--out", str(out), *CAMS, *extra])


@pytest.mark.parametrize("storage", ["sqlite3", "mcap", "ros1"])
def test_bag_import_reproduces_every_pose_and_image(tmp_path: Path, storage: str) -> None:
    src = need_shared(FLAME_SAMPLE)
    bag = tmp_path / ("in.bag" if storage == "ros1" else "bag")
    orig = write_bag(src, bag, storage=storage)
    run = _import(bag, tmp_path / "imported")
    assert run.exit_code == 0, run.output
    new = Session.open(tmp_path / "imported")
    a, b = orig.frame_list(), new.frame_list()
    assert len(a) == len(b) == 24
    for name, cam in orig.cameras.items():
        np.testing.assert_array_equal(new.cameras[name].K, cam.K)
        np.testing.assert_array_equal(new.cameras[name].dist, cam.dist)
    for fa, fb in zip(a, b, strict=True):
        assert (fb.id, fb.t) == (fa.id, fa.t)
        for c in ("cam0", "cam1"):
            assert np.array_equal(fb.T_cam_nozzle[c], fa.T_cam_nozzle[c]), (fa.id, c)
            ia = cv2.imread(str(fa.images[c]), cv2.IMREAD_UNCHANGED)
            ib = cv2.imread(str(fb.images[c]), cv2.IMREAD_UNCHANGED)
            assert ib.dtype == np.uint16 and np.array_equal(ia, ib)
        np.testing.assert_allclose(fb.gravity_nozzle, fa.gravity_nozzle, atol=2e-9)
        assert len(fb.extra["T_odom_body"]) == 4


def test_bag_import_then_flame_fit_gives_the_same_fits(tmp_path: Path) -> None:
    src = need_shared(FLAME_SAMPLE)
    write_bag(src, tmp_path / "bag")
    assert _import(tmp_path / "bag", tmp_path / "imported").exit_code == 0
    fits = {}
    for name, session in (("orig", src), ("imported", tmp_path / "imported")):
        flamefit._worker.clear()  # see conftest.py: the serial path's per-process frame cache
        out = tmp_path / f"fits-{name}.jsonl"
        run = CliRunner().invoke(
            app, ["-q", "flame-fit", str(session), "--model", "arc", "--out", str(out)]
        )
        assert run.exit_code == 0, run.output
        # every field but the wall time of the fit
        fits[name] = [
            {k: v for k, v in json.loads(line).items() if k != "ms"}
            for line in out.read_text().splitlines()
        ]
    assert len(fits["orig"]) == 24
    assert fits["imported"] == fits["orig"]


@pytest.mark.parametrize(
    ("kwargs", "args", "expect"),
    [
        ({"encoding": "rgb8"}, (), "image encoding 'rgb8'"),
        ({"camera_info": False}, (), "/cam0/camera_info: no camera_info"),
        ({"connect_cam0": False}, (), "no chain connects 'cam0_optical_frame' and 'nozzle'"),
        (
            {},
            ("--camera", "cam2=/cam2/image_raw"),
            "topic '/cam2/image_raw' (camera cam2) is not in the recording",
        ),
        ({}, ("--nozzle-frame", "torch"), "frame 'torch' is not in the recording's tf tree"),
    ],
)
def test_bad_bags_are_one_line_errors(
    tmp_path: Path, kwargs: dict, args: tuple, expect: str
) -> None:
    src = need_shared(FLAME_SAMPLE)
    write_bag(src, tmp_path / "bag", **kwargs)
    run = _import(tmp_path / "bag", tmp_path / "imported", *args)
    assert isinstance(run.exception, FormatError), run.output
    assert expect in str(run.exception) and "\n" not in str(run.exception)
    assert not (tmp_path / "imported" / "frames.jsonl").exists()


def test_tf_interpolates_between_samples() -> None:
    buf = TfBuffer(max_gap_ns=0)
    T0 = matrix_from_rotvec([0, 0, 0.0], [0, 0, 0])
    T1 = matrix_from_rotvec([0, 0, 1.0], [1.0, 0, 0])
    buf.add("a", "b", 0, T0, static=False)
    buf.add("a", "b", 1000, T1, static=False)
    mid = buf.lookup("a", "b", 250)
    np.testing.assert_allclose(mid, matrix_from_rotvec([0, 0, 0.25], [0.25, 0, 0]), atol=1e-12)
    assert buf.lookup("a", "b", 1000) is not None and np.array_equal(buf.lookup("a", "b", 1000), T1)
    with pytest.raises(TfError, match="no sample near"):
        buf.lookup("a", "b", 2000)
