"""`flamectl export --to mcap`: a simulated trial and flame-sample, read back with the mcap reader;
session → MCAP → `flamectl import` → session gives the frames back bit for bit."""

from __future__ import annotations

import base64
import json
import shutil
import sys
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from shared_data import FLAME_SAMPLE, need_shared

from flamectl.cli.main import app
from flamectl.io.atomic import read_jsonl
from flamectl.io.capture import Session


def _read(path: Path) -> tuple[dict[str, str], dict[str, list[tuple[int, dict]]], list]:
    from mcap.reader import make_reader

    schemas: dict[str, str] = {}
    msgs: dict[str, list[tuple[int, dict]]] = defaultdict(list)
    with path.open("rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            schemas[channel.topic] = schema.name
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            msgs[channel.topic].append((message.log_time, json.loads(message.data)))
        f.seek(0)
        meta = list(make_reader(f).iter_metadata())
    return schemas, msgs, meta


def _counts(img_msg: dict) -> np.ndarray:
    assert img_msg["encoding"] == "mono16" and img_msg["step"] == 2 * img_msg["width"]
    raw = np.frombuffer(base64.b64decode(img_msg["data"]), dtype="<u2")
    return raw.reshape(img_msg["height"], img_msg["width"])


def _check_monotonic(msgs: dict[str, list[tuple[int, dict]]]) -> None:
    for topic, ms in msgs.items():
        times = [t for t, _ in ms]
        assert times == sorted(times), topic
        for t, m in ms:  # the message's own stamp is its log time
            ts = m.get("timestamp") or (m.get("entities") or [{}])[0].get("timestamp")
            if ts is not None:
                assert ts["sec"] * 1_000_000_000 + ts["nsec"] == t, topic


def _check_session_topics(session: Path, schemas: dict, msgs: dict, prefix: str = "") -> None:
    s = Session.open(session)
    frames = s.frame_list()
    for cam in s.cameras:
        with_cam = [f for f in frames if cam in f.images]
        assert schemas[f"{prefix}/{cam}/image"] == "foxglove.RawImage"
        assert schemas[f"{prefix}/{cam}/camera_info"] == "foxglove.CameraCalibration"
        got = msgs[f"{prefix}/{cam}/image"]
        assert len(got) == len(with_cam) == len(msgs[f"{prefix}/{cam}/camera_info"])
        for f, (t, m) in zip(sorted(with_cam, key=lambda f: f.t), got, strict=True):
            assert t == round(f.t * 1e9) or prefix  # a run shifts trials onto one axis
            assert np.array_equal(_counts(m), cv2.imread(str(f.images[cam]), cv2.IMREAD_UNCHANGED))
        K = np.asarray(msgs[f"{prefix}/{cam}/camera_info"][0][1]["K"]).reshape(3, 3)
        assert np.array_equal(K, s.cameras[cam].K)
    assert schemas[f"{prefix}/tf"] == "foxglove.FrameTransform"
    n_tf = sum(len(f.images) for f in frames)
    assert len([m for _, m in msgs[f"{prefix}/tf"] if m["parent_frame_id"] == "nozzle"]) == n_tf
    assert len(msgs[f"{prefix}/flamectl/frames"]) == len(frames)


@pytest.fixture(scope="module")
def trial_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("trials")
    res = CliRunner().invoke(app, ["-q", "run-trial", "--trials", "1", "--out", str(out)])
    assert res.exit_code == 0, res.output
    (run,) = out.glob("run-*")
    return run


def test_trial_to_mcap_has_every_topic(trial_run: Path, tmp_path: Path) -> None:
    trial = trial_run / "trial-001"
    out = tmp_path / "trial.mcap"
    res = CliRunner().invoke(app, ["export", str(trial), "--to", "mcap", "--out", str(out)])
    assert res.exit_code == 0, res.output
    schemas, msgs, meta = _read(out)
    _check_session_topics(trial / "capture", schemas, msgs)
    _check_monotonic(msgs)
    events = read_jsonl(trial / "events.jsonl")
    assert schemas["/events"] == "foxglove.Log" and len(msgs["/events"]) == len(events)
    assert [m["name"] for _, m in msgs["/events"]] == [f"flamectl.{e['event']}" for e in events]
    fits = [r for r in read_jsonl(trial / "fits.jsonl") if "error" not in r]
    models = {r["model"] for r in fits}
    for m in models:
        got = msgs[f"/flame/{m}"]
        assert schemas[f"/flame/{m}"] == "foxglove.SceneUpdate"
        assert len(got) == len([r for r in fits if r["model"] == m]) > 0
        ent = got[0][1]["entities"][0]
        tri = ent["triangles"][0]
        assert ent["frame_id"] == "nozzle" and len(tri["indices"]) % 3 == 0
        assert max(tri["indices"]) < len(tri["points"])
    rgbd = read_jsonl(trial / "rgbd" / "frames.jsonl")
    assert schemas["/rgbd/color"] == "foxglove.CompressedImage"
    assert len(msgs["/rgbd/color"]) == len(msgs["/rgbd/depth"]) == len(rgbd)
    color0 = base64.b64decode(msgs["/rgbd/color"][0][1]["data"])
    assert color0 == (trial / rgbd[0]["color"]).read_bytes()
    assert schemas["/weeds"] == schemas["/hotspots"] == "foxglove.SceneUpdate"
    assert len(msgs["/weeds"]) == 1 and len(msgs["/hotspots"]) >= 1
    # the robot's tree per frame: odom -> body -> nozzle -> cameras (docs/capture-format-extensions.md)
    # (the verification's post-flame frame is written without them)
    recorded = [f for f in Session.open(trial / "capture").frame_list() if "T_odom_body" in f.extra]
    n_frames = len(recorded)
    assert n_frames > 0
    for parent, child in (("odom", "body"), ("body", "nozzle")):
        edges = [
            m
            for _, m in msgs["/tf"]
            if (m["parent_frame_id"], m["child_frame_id"]) == (parent, child)
        ]
        assert len(edges) == n_frames, (parent, child)
    (m,) = [m for m in meta if m.name == "flamectl.session"]
    assert float(m.metadata["thermal_scale_K"]) == Session.open(trial / "capture").thermal_scale_K


def test_run_to_mcap_prefixes_each_trial(trial_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    res = CliRunner().invoke(app, ["export", str(trial_run), "--out", str(out)])
    assert res.exit_code == 0, res.output
    schemas, msgs, _ = _read(out)
    _check_session_topics(trial_run / "trial-001" / "capture", schemas, msgs, "/trial-001")
    _check_monotonic(msgs)


def test_flame_sample_to_mcap_and_back(tmp_path: Path) -> None:
    src = tmp_path / "flame-sample"
    shutil.copytree(need_shared(FLAME_SAMPLE), src)
    fit = CliRunner().invoke(app, ["-q", "flame-fit", str(src), "--model", "line"])
    assert fit.exit_code == 0, fit.output
    # a fused burn estimate (spec: fused-<model>.jsonl) and one that could not be estimated
    good = next(r for r in read_jsonl(src / "fits-line.jsonl") if "error" not in r)
    burn = {"burn": "b0001", "frames": ["000001", "000002", "000003"], "model": "line"}
    fused = [
        {**burn, "center": good["center"], "radius": good["radius"]},
        {"burn": "b0002", "model": "line", "error": "no"},
    ]
    (src / "fused-line.jsonl").write_text("".join(json.dumps(r) + "\n" for r in fused))
    out = tmp_path / "fs.mcap"
    assert CliRunner().invoke(app, ["export", str(src), "--out", str(out)]).exit_code == 0
    schemas, msgs, _ = _read(out)
    _check_session_topics(src, schemas, msgs)
    _check_monotonic(msgs)
    n_fits = len([r for r in read_jsonl(src / "fits-line.jsonl") if "error" not in r])
    assert len(msgs["/flame/line"]) == n_fits > 0
    (fused_msg,) = msgs["/flame/fused_line"]
    t3 = next(f.t for f in Session.open(src).frame_list() if f.id == "000003")
    assert fused_msg[0] == round(t3 * 1e9) and fused_msg[1]["entities"][0]["frame_id"] == "nozzle"
    # and back: the same frames, images and poses, bit for bit
    back = tmp_path / "back"
    cams = ["--camera", "cam0=/cam0/image", "--camera", "cam1=/cam1/image"]
    res = CliRunner().invoke(app, ["import", str(out), "--out", str(back), *cams])
    assert res.exit_code == 0, res.output
    a, b = Session.open(src), Session.open(back)
    assert (b.threshold_K, b.thermal_scale_K) == (a.threshold_K, a.thermal_scale_K)
    fa, fb = a.frame_list(), b.frame_list()
    assert len(fa) == len(fb) == 24
    for x, y in zip(fa, fb, strict=True):
        assert (x.id, x.t, x.labels, x.extra) == (y.id, y.t, y.labels, y.extra)
        assert np.array_equal(x.gravity_nozzle, y.gravity_nozzle)
        for c in ("cam0", "cam1"):
            assert np.array_equal(x.T_cam_nozzle[c], y.T_cam_nozzle[c])
            assert np.array_equal(x.load_image(c), y.load_image(c))
            # the 16-bit counts (the PNG's compression may differ from the writer of the original)
            ca = cv2.imread(str(x.images[c]), cv2.IMREAD_UNCHANGED)
            cb = cv2.imread(str(y.images[c]), cv2.IMREAD_UNCHANGED)
            assert cb.dtype == np.uint16 and np.array_equal(ca, cb)


def test_export_of_a_plain_folder_is_one_line(tmp_path: Path) -> None:
    res = CliRunner().invoke(app, ["export", str(tmp_path), "--out", str(tmp_path / "x.mcap")])
    assert res.exit_code != 0 and "not a capture session" in str(res.exception)
    assert not (tmp_path / "x.mcap").exists()


def test_a_missing_rgbd_image_is_one_line(trial_run: Path, tmp_path: Path) -> None:
    trial = tmp_path / "trial"
    shutil.copytree(trial_run / "trial-001", trial)
    first = read_jsonl(trial / "rgbd" / "frames.jsonl")[0]
    (trial / first["color"]).unlink()
    res = CliRunner().invoke(app, ["export", str(trial), "--out", str(tmp_path / "t.mcap")])
    assert "cannot be read" in str(res.exception) and first["color"] in str(res.exception)
    assert not (tmp_path / "t.mcap").exists()
