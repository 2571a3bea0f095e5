from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from flamectl.errors import CalibrationError
from flamectl.geometry.camera import camera_from_hfov
from flamectl.geometry.transforms import matrix_from_rotvec
from flamectl.io.atomic import JsonlAppender, atomic_write_text, read_jsonl, to_jsonable
from flamectl.io.calibfile import CalibrationFile, load_calibration, save_calibration


def test_atomic_write_keeps_old_content_when_writer_fails(tmp_path: Path) -> None:
    p = tmp_path / "f.yaml"
    atomic_write_text(p, "old")

    class Boom(Exception):
        pass

    from flamectl.io.atomic import atomic_write

    def bad(fh):
        fh.write(b"half")
        raise Boom

    with pytest.raises(Boom):
        atomic_write(p, bad)
    assert p.read_text() == "old"
    assert list(tmp_path.iterdir()) == [p]


def test_jsonl_appender_heals_a_partial_last_line(tmp_path: Path) -> None:
    p = tmp_path / "e.jsonl"
    p.write_text('{"a": 1}\n{"b": ')
    with JsonlAppender(p) as out:
        out.append({"c": np.float32(2.5), "arr": np.arange(2), "nan": float("nan")})
    recs = read_jsonl(p)
    assert recs == [{"a": 1}, {"c": 2.5, "arr": [0, 1], "nan": None}]
    assert json.loads(p.read_text().splitlines()[-1])["c"] == 2.5


def test_to_jsonable_handles_numpy() -> None:
    assert to_jsonable({"x": np.bool_(True), 1: (np.int64(3),)}) == {"x": True, "1": [3]}


def test_calibration_round_trip_and_errors(tmp_path: Path) -> None:
    cam = camera_from_hfov(57, 160, 120, [-0.1, 0.02, 0, 0, 0], name="cam1")
    T = matrix_from_rotvec([0.1, 0.2, 0.3], [0.01, 0.02, 0.03])
    p = tmp_path / "cam1.yaml"
    save_calibration(p, CalibrationFile(cam, 0.21, {"T_ee_cam": T}, {"method": "test"}))
    c = load_calibration(p)
    assert c.camera is not None
    np.testing.assert_allclose(c.camera.K, cam.K)
    np.testing.assert_allclose(c.transform("T_ee_cam"), T, atol=1e-12)
    assert c.rms_px == pytest.approx(0.21)
    assert c.provenance["method"] == "test" and "date" in c.provenance
    with pytest.raises(CalibrationError, match="T_body_cam: missing"):
        c.transform("T_body_cam", p)
    with pytest.raises(CalibrationError, match="not found"):
        load_calibration(tmp_path / "none.yaml")
    p.write_text("K: [[1, 0], [0, 1]]\nwidth: 4\nheight: 3\n")
    with pytest.raises(CalibrationError, match="shape"):
        load_calibration(p)
    p.write_text(
        "width: 4\nheight: 3\nK: [[1,0,1],[0,1,1],[0,0,1]]\nextrinsics: {T_a_b: [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,2]]}\n"
    )
    with pytest.raises(CalibrationError, match="last row"):
        load_calibration(p)
    p.write_text("width: [4\n")
    with pytest.raises(CalibrationError, match="not valid YAML"):
        load_calibration(p)
