from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from flamectl.errors import FormatError
from flamectl.geometry.transforms import check_transform
from flamectl.io.capture import Session, SessionWriter
from flamectl.io.thermal import read_thermal_png, write_thermal_png


def test_reads_all_flame_sample_frames(flame_sample: Path) -> None:
    s = Session.open(flame_sample)
    assert set(s.cameras) == {"cam0", "cam1"}
    assert s.threshold_K == pytest.approx(373.15)
    assert s.thermal_scale_K == pytest.approx(0.01)
    frames = s.frame_list()
    assert len(frames) == 24
    winds = {f.wind for f in frames}
    assert winds == {"light", "strong"}
    for f in frames:
        for cam in ("cam0", "cam1"):
            check_transform(f.T_cam_nozzle[cam])
            img = f.load_image(cam)
            assert img.shape == (120, 160)
            assert img.dtype == np.float32
            # plausible radiometry: most of the view (ground, sky) below the flame threshold, a
            # flame above it, never above the 16-bit saturation of 655.35 K
            assert 250 < float(np.median(img)) < s.threshold_K
            assert float(img.max()) > s.threshold_K
            assert float(img.max()) <= 655.35 + 1e-3
        assert f.gravity_nozzle is not None
        assert np.linalg.norm(f.gravity_nozzle) == pytest.approx(1.0)


def test_truncated_last_line_is_skipped_with_warning(
    flame_sample: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    dst = tmp_path / "s"
    shutil.copytree(flame_sample, dst)
    text = (dst / "frames.jsonl").read_text()
    (dst / "frames.jsonl").write_text(text + text.splitlines()[0][:57])
    frames = Session.open(dst).frame_list()
    assert len(frames) == 24
    assert "truncated" in caplog.text


def test_unknown_keys_are_ignored_and_minimal_files_read(tmp_path: Path) -> None:
    root = tmp_path / "min"
    (root / "thermal").mkdir(parents=True)
    (root / "session.yaml").write_text(
        textwrap.dedent(
            """
            format: flamectl-capture/1
            threshold_K: 400
            future_key: {anything: 1}
            cameras:
              a: {width: 4, height: 3, K: [[2, 0, 2], [0, 2, 1.5], [0, 0, 1]]}
            """
        )
    )
    write_thermal_png(root / "thermal" / "x.png", np.full((3, 4), 300.0))
    rec = {
        "id": "x",
        "t": 1.5,
        "images": {"a": "thermal/x.png"},
        "T_cam_nozzle": {"a": np.eye(4).tolist()},
        "new": 3,
    }
    (root / "frames.jsonl").write_text(json.dumps(rec) + "\n")
    s = Session.open(root)
    (f,) = s.frame_list()
    assert f.extra == {"new": 3}
    assert f.gravity_nozzle is None and f.wind is None
    np.testing.assert_allclose(f.load_image("a"), 300.0)


def test_writer_round_trip(tmp_path: Path, rng: np.random.Generator) -> None:
    from flamectl.geometry.camera import camera_from_hfov

    cams = {
        "cam0": camera_from_hfov(57, 160, 120, name="cam0"),
        "cam1": camera_from_hfov(57, 160, 120, name="cam1"),
    }
    with SessionWriter(tmp_path / "w", cams, threshold_K=373.15) as w:
        for i in range(3):
            imgs = {c: (300 + 300 * rng.random((120, 160))).astype(np.float32) for c in cams}
            w.add(
                imgs,
                {c: np.eye(4) for c in cams},
                t=i * 0.115,
                gravity_nozzle=[0, 0, 2.0],
                labels={"wind": "light"},
            )
    s = Session.open(tmp_path / "w")
    frames = s.frame_list()
    assert [f.id for f in frames] == ["000001", "000002", "000003"]
    assert frames[2].t == pytest.approx(0.23)
    np.testing.assert_allclose(frames[0].gravity_nozzle, [0, 0, 1])
    img = frames[0].load_image("cam0")
    assert img.min() >= 300 - 0.01 and img.max() <= 600 + 0.01
    # reopening appends instead of overwriting
    with SessionWriter(tmp_path / "w", cams, threshold_K=373.15) as w:
        assert (
            w.add(
                {c: np.full((120, 160), 300.0) for c in cams}, {c: np.eye(4) for c in cams}, t=1.0
            )
            == "000004"
        )
    assert len(Session.open(tmp_path / "w").frame_list()) == 4


def test_kill_during_capture_leaves_a_readable_session(tmp_path: Path) -> None:
    """SIGKILL a writer mid-stream: every frame listed has its images and parses."""
    script = textwrap.dedent(
        f"""
        import numpy as np, sys
        from flamectl.geometry.camera import camera_from_hfov
        from flamectl.io.capture import SessionWriter
        cams = {{"cam0": camera_from_hfov(57, 160, 120), "cam1": camera_from_hfov(57, 160, 120)}}
        w = SessionWriter({str(tmp_path / "k")!r}, cams, threshold_K=373.15)
        i = 0
        while True:
            w.add({{c: np.full((120, 160), 300.0 + i) for c in cams}}, {{c: np.eye(4) for c in cams}}, t=i)
            i += 1
            if i == 5:
                print("ready", flush=True)
        """
    )
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None
    assert p.stdout.readline().strip() == "ready"
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    frames = Session.open(tmp_path / "k").frame_list()
    assert len(frames) >= 5
    for f in frames:
        assert f.load_image("cam0").shape == (120, 160)
    assert not list((tmp_path / "k" / "thermal").glob("*.png.tmp"))


@pytest.mark.parametrize(
    ("mutate", "fragment"),
    [
        (lambda d: d.pop("threshold_K"), "threshold_K"),
        (lambda d: d.update(format="other/9"), "format"),
        (lambda d: d["cameras"]["cam0"].update(K=[[1, 2], [3, 4]]), "cameras.cam0"),
        (lambda d: d["cameras"]["cam0"].update(dist=[float("nan")] * 5), "NaN"),
        (lambda d: d["cameras"]["cam0"].update(width="wide"), "width"),
    ],
)
def test_bad_session_yaml_is_one_clear_error(
    flame_sample: Path, tmp_path: Path, mutate, fragment: str
) -> None:
    import yaml

    dst = tmp_path / "s"
    shutil.copytree(flame_sample, dst)
    meta = yaml.safe_load((dst / "session.yaml").read_text())
    mutate(meta)
    (dst / "session.yaml").write_text(yaml.safe_dump(meta))
    with pytest.raises(FormatError, match=fragment):
        Session.open(dst)


def test_bad_frames_and_images(flame_sample: Path, tmp_path: Path) -> None:
    dst = tmp_path / "s"
    shutil.copytree(flame_sample, dst)
    lines = (dst / "frames.jsonl").read_text().splitlines()
    rec = json.loads(lines[0])
    rec["T_cam_nozzle"]["cam0"][0][0] = 5.0
    (dst / "frames.jsonl").write_text(json.dumps(rec) + "\n" + "\n".join(lines[1:]) + "\n")
    with pytest.raises(FormatError, match="T_cam_nozzle.cam0"):
        Session.open(dst).frame_list()
    png = dst / "thermal" / "000002_cam0.png"
    png.write_bytes(png.read_bytes()[:100])
    with pytest.raises(FormatError, match="corrupt or truncated"):
        read_thermal_png(png)
    import cv2

    cv2.imwrite(str(png), np.zeros((120, 160), np.uint8))
    with pytest.raises(FormatError, match="16-bit"):
        read_thermal_png(png)
    cv2.imwrite(str(png), np.zeros((10, 10), np.uint16))
    with pytest.raises(FormatError, match="expected size"):
        read_thermal_png(png, expect_shape=(120, 160))
    with pytest.raises(FormatError, match="not found"):
        Session.open(tmp_path / "nothing")


def test_a_low_gain_session_keeps_a_720_K_flame_and_refuses_a_second_scale(
    tmp_path: Path,
) -> None:
    from flamectl.config.devices import CamerasConfig
    from flamectl.geometry.camera import camera_from_hfov

    calib = Path(__file__).resolve().parents[2] / "calib" / "sim"
    cfg = CamerasConfig.model_validate(
        {
            "cam0": {"mount": "body", "calibration": calib / "cam0.yaml", "low_gain": True},
            "cam1": {"mount": "ee", "calibration": calib / "cam1.yaml"},
        }
    )
    assert cfg.recording_scale_K == pytest.approx(0.1)  # the coarser scale of the two wins
    cams = {c: camera_from_hfov(57, 160, 120, name=c) for c in ("cam0", "cam1")}
    hot = np.full((120, 160), 720.0, dtype=np.float32)  # a low-gain Lepton reads up to ~723 K
    with SessionWriter(tmp_path / "lg", cams, 373.15, cfg.recording_scale_K) as w:
        w.add(dict.fromkeys(cams, hot), {c: np.eye(4) for c in cams}, t=0.0)
    assert float(Session.open(tmp_path / "lg").frame_list()[0].load_image("cam0").max()) == (
        pytest.approx(720.0, abs=0.05)
    )
    with SessionWriter(tmp_path / "hg", cams, 373.15) as w:  # 0.01 K per count clips
        w.add(dict.fromkeys(cams, hot), {c: np.eye(4) for c in cams}, t=0.0)
    assert float(Session.open(tmp_path / "hg").frame_list()[0].load_image("cam0").max()) < 655.4
    with pytest.raises(FormatError, match="thermal_scale_K"):
        SessionWriter(tmp_path / "lg", cams, 373.15, 0.01)
    assert len(Session.open(tmp_path / "lg")) == 1
