"""Property/fuzz tests over bad input: the config loader, calibration files, capture sessions.

Every malformed input must end as a :class:`FlamectlError` with a one-line message naming the file —
never another exception (a traceback for the user), and never a partially overwritten output.
"""

from __future__ import annotations

import copy
import json
import math
import os
import shutil
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flamectl.config import DEFAULT_CONFIG, load_config
from flamectl.errors import FlamectlError
from flamectl.geometry.camera import camera_from_hfov
from flamectl.io.calibfile import CalibrationFile, load_calibration, save_calibration
from flamectl.io.capture import Session, SessionWriter
from flamectl.io.thermal import encode_thermal_png, read_thermal_png

# more examples: FLAMECTL_FUZZ_EXAMPLES=1000 pytest tests/safety/test_fuzz_inputs.py
FUZZ = settings(
    max_examples=int(os.environ.get("FLAMECTL_FUZZ_EXAMPLES", "60")),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

# -- value strategies ----------------------------------------------------------------------------

weird_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**12), 10**12),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([float("nan"), float("inf"), -float("inf"), 0, -1, 1e308, ""]),
    st.sampled_from([10**400, -(10**400), "a\x00b", "~nosuch-user-xyz/x", "thermal"]),
    st.text(max_size=12),
)
weird = st.recursive(
    weird_scalars,
    lambda kids: st.one_of(
        st.lists(kids, max_size=5), st.dictionaries(st.text(max_size=6), kids, max_size=4)
    ),
    max_leaves=12,
)


def _paths(obj: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += _paths(v, (*prefix, i))
    return out


def _set(obj: Any, path: tuple, value: Any) -> Any:
    if not path:
        return value
    cur = obj
    for p in path[:-1]:
        cur = cur[p]
    cur[path[-1]] = value
    return obj


def _delete(obj: Any, path: tuple) -> Any:
    if not path:
        return obj
    cur = obj
    for p in path[:-1]:
        cur = cur[p]
    del cur[path[-1]]
    return obj


@st.composite
def mutated(draw: st.DrawFn, base: Any) -> Any:
    """``base`` with 1–3 random leaves replaced by weird values, deleted, or keys added."""
    data = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(data)
        path = draw(st.sampled_from(paths))
        op = draw(st.sampled_from(["set", "set", "delete", "add"]))
        try:
            if op == "set":
                data = _set(data, path, draw(weird))
            elif op == "delete" and path:
                data = _delete(data, path)
            elif op == "add":
                target = data
                for p in path:
                    target = target[p]
                if isinstance(target, dict):
                    target[draw(st.text(min_size=1, max_size=8))] = draw(weird)
        except (KeyError, IndexError, TypeError):
            pass
    return data


def _dump(data: Any) -> str:
    # yaml represents NaN/inf as .nan/.inf, which is what a user would type
    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True)


def _expect_clean(fn, *args: Any) -> Any:
    """Call ``fn``: a value, or a FlamectlError with a one-line message; anything else fails."""
    try:
        return fn(*args)
    except FlamectlError as err:
        msg = str(err)
        assert msg, "empty error message"
        assert "\n" not in msg.strip(), f"multi-line error: {msg!r}"
        assert "Traceback" not in msg
        return err


# -- the config loader -----------------------------------------------------------------------------


def _default_data() -> dict:
    data = yaml.safe_load(DEFAULT_CONFIG.read_text())
    for cam in ("cam0", "cam1", "rgbd"):
        data["cameras"][cam]["calibration"] = str(
            (DEFAULT_CONFIG.parent / data["cameras"][cam]["calibration"]).resolve()
        )
    data["arm"]["calibration"] = str((DEFAULT_CONFIG.parent / data["arm"]["calibration"]).resolve())
    data["safety"] = {
        "max_burn_s": 8.0,
        "keep_out": [{"name": "tank", "a_m": [0, 0, 0.2], "radius_m": 0.1}],
    }
    data["torch"] = {"backend": "sim", "heartbeat_period_s": 0.1, "unit_timeout_s": 0.3}
    return data


@FUZZ
@given(data=mutated(_default_data()))
def test_config_mutations(tmp_path: Path, data: Any) -> None:
    p = tmp_path / "c.yaml"
    p.write_text(_dump(data), encoding="utf-8")
    _expect_clean(load_config, p)


@FUZZ
@given(text=st.text(max_size=300))
def test_config_random_text(tmp_path: Path, text: str) -> None:
    p = tmp_path / "c.yaml"
    p.write_text(text, encoding="utf-8")
    _expect_clean(load_config, p)


@FUZZ
@given(cut=st.integers(0, 2000), junk=st.binary(max_size=8))
def test_config_truncated_or_binary(tmp_path: Path, cut: int, junk: bytes) -> None:
    raw = _dump(_default_data()).encode()
    p = tmp_path / "c.yaml"
    p.write_bytes(raw[: cut % (len(raw) + 1)] + junk)
    _expect_clean(load_config, p)


def test_config_missing_file_and_directory(tmp_path: Path) -> None:
    for p in (tmp_path / "nope.yaml", tmp_path):
        err = _expect_clean(load_config, p)
        assert isinstance(err, FlamectlError)


@pytest.mark.parametrize(
    ("safety", "needle"),
    [
        ({"flame_loss_timeout_s": 0.8}, "flame_loss_timeout_s"),
        ({"ignition_safety_time_s": 6}, "ignition_safety_time_s"),
        ({"ignition_safety_time_s": float("nan")}, "ignition_safety_time_s"),
        ({"max_burn_s": float("inf")}, "max_burn_s"),
        ({"person_temp_min_K": 320}, "person_temp"),
        ({"keep_out": [{"name": "x", "a_m": [float("nan"), 0, 0], "radius_m": 0.1}]}, "a_m"),
        ({"frame_loss_timeout_s": 0.45, "flame_loss_timeout_s": 0.4}, "frame_loss_timeout_s"),
        ({"watchdog_period_s": 0.5, "watchdog_timeout_s": 0.4}, "watchdog"),
    ],
)
def test_bad_safety_values_are_config_errors(tmp_path: Path, safety: dict, needle: str) -> None:
    data = _default_data()
    data["safety"] = safety
    p = tmp_path / "c.yaml"
    p.write_text(_dump(data))
    err = _expect_clean(load_config, p)
    assert isinstance(err, FlamectlError)
    assert needle in str(err)


# -- calibration files -------------------------------------------------------------------------------

CALIB = {
    "model": "pinhole",
    "width": 160,
    "height": 120,
    "K": [[147.3, 0.0, 79.5], [0.0, 147.3, 59.5], [0.0, 0.0, 1.0]],
    "dist": [-0.08, 0.02, 0.0, 0.0, 0.0],
    "rms_px": 0.3,
    "extrinsics": {"T_ee_cam": np.eye(4).tolist()},
    "provenance": {"method": "test"},
}


@FUZZ
@given(data=mutated(CALIB))
def test_calibration_mutations(tmp_path: Path, data: Any) -> None:
    p = tmp_path / "cal.yaml"
    p.write_text(_dump(data))
    out = _expect_clean(load_calibration, p)
    if not isinstance(out, FlamectlError):
        for T in out.extrinsics.values():
            assert np.all(np.isfinite(T))
        if out.camera is not None:
            assert np.all(np.isfinite(out.camera.K))


matrix_entry = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([float("nan"), float("inf")])
)


@FUZZ
@given(
    M=st.lists(st.lists(matrix_entry, min_size=4, max_size=4), min_size=4, max_size=4),
    which=st.sampled_from(["K", "extr"]),
)
def test_calibration_nan_inf_and_non_rigid_matrices(tmp_path: Path, M: list, which: str) -> None:
    data = copy.deepcopy(CALIB)
    if which == "K":
        data["K"] = [row[:3] for row in M[:3]]
    else:
        data["extrinsics"]["T_ee_cam"] = M
    p = tmp_path / "cal.yaml"
    p.write_text(_dump(data))
    out = _expect_clean(load_calibration, p)
    A = np.asarray(M, dtype=float)
    if which == "extr" and not isinstance(out, FlamectlError):
        assert np.all(np.isfinite(A))
        R = A[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-3)


def test_calibration_scaled_rotation_is_refused(tmp_path: Path) -> None:
    data = copy.deepcopy(CALIB)
    data["extrinsics"]["T_ee_cam"] = (np.diag([2.0, 2.0, 2.0, 1.0])).tolist()
    p = tmp_path / "cal.yaml"
    p.write_text(_dump(data))
    err = _expect_clean(load_calibration, p)
    assert isinstance(err, FlamectlError)
    assert "T_ee_cam" in str(err)


@FUZZ
@given(raw=st.binary(max_size=200))
def test_calibration_random_bytes(tmp_path: Path, raw: bytes) -> None:
    p = tmp_path / "cal.yaml"
    p.write_bytes(raw)
    _expect_clean(load_calibration, p)


def test_calibration_missing(tmp_path: Path) -> None:
    assert isinstance(_expect_clean(load_calibration, tmp_path / "nope.yaml"), FlamectlError)
    assert isinstance(_expect_clean(load_calibration, tmp_path), FlamectlError)


def test_failed_calibration_save_leaves_the_old_file(tmp_path: Path) -> None:
    p = tmp_path / "cal.yaml"
    cam = camera_from_hfov(57, 160, 120)
    save_calibration(p, CalibrationFile(cam, 0.3))
    before = p.read_bytes()

    class Unrepresentable:
        pass

    with pytest.raises(Exception):  # noqa: B017 - any error, as long as nothing is written
        save_calibration(p, CalibrationFile(cam, 0.3, provenance={"x": Unrepresentable()}))
    assert p.read_bytes() == before
    assert [x.name for x in tmp_path.iterdir()] == ["cal.yaml"]


# -- capture sessions -------------------------------------------------------------------------------


def _session(root: Path, n: int = 2) -> Path:
    cams = {
        "cam0": camera_from_hfov(57, 160, 120, name="cam0"),
        "cam1": camera_from_hfov(57, 160, 120, name="cam1"),
    }
    img = np.full((120, 160), 300.0, dtype=np.float32)
    img[50:60, 70:90] = 800.0
    with SessionWriter(root, cams, 373.15) as w:
        for i in range(n):
            w.add(
                {"cam0": img, "cam1": img},
                {"cam0": np.eye(4), "cam1": np.eye(4)},
                t=0.1 * i,
                gravity_nozzle=[0, 0, -1.0],
            )
    return root


def _read_all(root: Path) -> int:
    s = Session.open(root)
    n = 0
    for f in s.frames():
        for cam in f.images:
            img = f.load_image(cam)
            assert img.dtype == np.float32
        n += 1
    return n


@pytest.fixture(scope="module")
def session_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _session(tmp_path_factory.mktemp("tmpl") / "s")


def _copy(template: Path, dst: Path) -> Path:
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(template, dst)
    return dst


@FUZZ
@given(
    data=mutated(
        yaml.safe_load((Path(__file__).parent / "data" / "session.yaml").read_text())
        if (Path(__file__).parent / "data" / "session.yaml").exists()
        else {
            "format": "flamectl-capture/1",
            "threshold_K": 373.15,
            "thermal_scale_K": 0.01,
            "cameras": {
                "cam0": {
                    "model": "pinhole",
                    "width": 160,
                    "height": 120,
                    "K": [[147.3, 0, 79.5], [0, 147.3, 59.5], [0, 0, 1]],
                    "dist": [0, 0, 0, 0, 0],
                },
                "cam1": {
                    "model": "pinhole",
                    "width": 160,
                    "height": 120,
                    "K": [[147.3, 0, 79.5], [0, 147.3, 59.5], [0, 0, 1]],
                    "dist": [0, 0, 0, 0, 0],
                },
            },
            "frames": "frames.jsonl",
        }
    )
)
def test_session_yaml_mutations(tmp_path: Path, session_template: Path, data: Any) -> None:
    root = _copy(session_template, tmp_path / "s")
    (root / "session.yaml").write_text(_dump(data))
    _expect_clean(_read_all, root)


def _frame_record(root: Path) -> dict:
    return json.loads((root / "frames.jsonl").read_text().splitlines()[0])


@FUZZ
@given(data=st.data())
def test_frame_line_mutations(tmp_path: Path, session_template: Path, data: st.DataObject) -> None:
    root = _copy(session_template, tmp_path / "s")
    rec = data.draw(mutated(_frame_record(root)))
    line = json.dumps(rec)  # Python's json writes NaN/Infinity, as a sloppy writer would
    (root / "frames.jsonl").write_text(line + "\n")
    _expect_clean(_read_all, root)


@FUZZ
@given(
    M=st.lists(st.lists(matrix_entry, min_size=4, max_size=4), min_size=4, max_size=4),
)
def test_frame_pose_nan_inf_non_rigid(tmp_path: Path, session_template: Path, M: list) -> None:
    root = _copy(session_template, tmp_path / "s")
    rec = _frame_record(root)
    rec["T_cam_nozzle"]["cam0"] = M
    (root / "frames.jsonl").write_text(json.dumps(rec) + "\n")
    out = _expect_clean(_read_all, root)
    if not isinstance(out, FlamectlError):
        A = np.asarray(M, dtype=float)
        assert np.all(np.isfinite(A))


def _png_variants() -> list[tuple[str, bytes]]:
    good = encode_thermal_png(np.full((120, 160), 300.0))
    _, png8 = cv2.imencode(".png", np.zeros((120, 160), np.uint8))
    _, png3 = cv2.imencode(".png", np.zeros((120, 160, 3), np.uint16))
    _, pngf = cv2.imencode(".png", np.zeros((60, 80), np.uint16))
    return [
        ("empty", b""),
        ("truncated-header", good[:20]),
        ("truncated-half", good[: len(good) // 2]),
        ("truncated-end", good[:-12]),
        ("8-bit", bytes(png8)),
        ("rgb-16", bytes(png3)),
        ("wrong-size", bytes(pngf)),
        ("not-png", b"GIF89a" + bytes(100)),
    ]


@pytest.mark.parametrize(("kind", "raw"), _png_variants(), ids=[k for k, _ in _png_variants()])
def test_bad_thermal_pngs(tmp_path: Path, session_template: Path, kind: str, raw: bytes) -> None:
    root = _copy(session_template, tmp_path / "s")
    img = root / _frame_record(root)["images"]["cam1"]
    img.write_bytes(raw)
    err = _expect_clean(_read_all, root)
    if kind == "truncated-end" and not isinstance(err, FlamectlError):
        return  # libpng may decode an image whose trailing chunk is cut (then it is whole)
    assert isinstance(err, FlamectlError), kind


@FUZZ
@given(cut=st.integers(0, 400), flip=st.integers(0, 399), byte=st.integers(0, 255))
def test_corrupted_png_bytes(tmp_path: Path, cut: int, flip: int, byte: int) -> None:
    good = bytearray(encode_thermal_png(np.random.default_rng(cut).uniform(280, 700, (120, 160))))
    raw = good[: max(0, len(good) - cut)]
    if raw:
        raw[flip % len(raw)] = byte
    p = tmp_path / "x.png"
    p.write_bytes(bytes(raw))
    out = _expect_clean(read_thermal_png, p, 0.01, (120, 160))
    if not isinstance(out, FlamectlError):
        assert out.shape == (120, 160)


def test_missing_session_pieces(tmp_path: Path, session_template: Path) -> None:
    root = _copy(session_template, tmp_path / "s")
    (root / _frame_record(root)["images"]["cam0"]).unlink()
    assert isinstance(_expect_clean(_read_all, root), FlamectlError)
    root = _copy(session_template, tmp_path / "s")
    (root / "frames.jsonl").unlink()
    assert isinstance(_expect_clean(_read_all, root), FlamectlError)
    root = _copy(session_template, tmp_path / "s")
    (root / "session.yaml").unlink()
    assert isinstance(_expect_clean(_read_all, root), FlamectlError)
    assert isinstance(_expect_clean(_read_all, tmp_path / "nothing"), FlamectlError)


def test_nan_threshold_in_session(tmp_path: Path, session_template: Path) -> None:
    root = _copy(session_template, tmp_path / "s")
    meta = yaml.safe_load((root / "session.yaml").read_text())
    for bad in (math.nan, math.inf, -1.0, "hot"):
        meta["threshold_K"] = bad
        (root / "session.yaml").write_text(_dump(meta))
        assert isinstance(_expect_clean(_read_all, root), FlamectlError)


# -- specific bugs the fuzzing found (kept as regression cases) ------------------------------------


@pytest.mark.parametrize(
    "upd",
    [
        {"provenance": [1, 2]},
        {"provenance": "abc"},
        {"rms_px": float("nan")},
        {"rms_px": True},
        {"K": [[10**400, 0, 1], [0, 1, 1], [0, 0, 1]]},
        {
            "extrinsics": {
                "T_ee_cam": [[10**400, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
            }
        },
        {"dist": [10**400, 0, 0, 0, 0]},
    ],
)
def test_calibration_regressions(tmp_path: Path, upd: dict) -> None:
    data = copy.deepcopy(CALIB)
    data.update(upd)
    p = tmp_path / "cal.yaml"
    p.write_text(_dump(data))
    assert isinstance(_expect_clean(load_calibration, p), FlamectlError)


@pytest.mark.parametrize(
    ("meta", "rec"),
    [
        ({"thermal_scale_K": float("inf")}, {}),
        ({"threshold_K": 10**400}, {}),
        (
            {},
            {
                "T_cam_nozzle": {
                    "cam0": [[10**400, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
                }
            },
        ),
        ({}, {"gravity_nozzle": [10**400, 0, 0]}),
        ({}, {"t": 10**400}),
        ({}, {"t": float("nan")}),
        ({}, {"images": {"cam0": "a\x00b"}}),
    ],
)
def test_capture_regressions(tmp_path: Path, session_template: Path, meta: dict, rec: dict) -> None:
    root = _copy(session_template, tmp_path / "s")
    m = yaml.safe_load((root / "session.yaml").read_text())
    m.update(meta)
    (root / "session.yaml").write_text(_dump(m))
    r = _frame_record(root)
    r.update(rec)
    (root / "frames.jsonl").write_text(json.dumps(r) + "\n")
    assert isinstance(_expect_clean(_read_all, root), FlamectlError)


def test_deeply_nested_inputs(tmp_path: Path, session_template: Path) -> None:
    deep = "a: " + "[" * 2000 + "]" * 2000 + "\n"
    p = tmp_path / "c.yaml"
    p.write_text(deep)
    assert isinstance(_expect_clean(load_config, p), FlamectlError)
    assert isinstance(_expect_clean(load_calibration, p), FlamectlError)
    root = _copy(session_template, tmp_path / "s")
    (root / "session.yaml").write_text(deep)
    assert isinstance(_expect_clean(_read_all, root), FlamectlError)
    root = _copy(session_template, tmp_path / "s")
    (root / "frames.jsonl").write_text("[" * 20000 + "]" * 20000 + "\n")
    _expect_clean(_read_all, root)


@pytest.mark.parametrize(
    ("section", "key", "value"),
    [
        ("torch", "unit_timeout_s", float("inf")),
        ("base", "walk_timeout_s", float("inf")),
        ("base", "credentials_file", "~nosuch-user-xyz/creds"),
        ("torch", "heartbeat_period_s", 10**400),
    ],
)
def test_config_regressions(tmp_path: Path, section: str, key: str, value: Any) -> None:
    data = _default_data()
    data.setdefault(section, {})[key] = value
    p = tmp_path / "c.yaml"
    p.write_text(_dump(data))
    err = _expect_clean(load_config, p)
    assert isinstance(err, FlamectlError)
    assert len(str(err)) < 300


@pytest.mark.parametrize(
    "mutate",
    [
        lambda d: d.update({"\n": None}),
        lambda d: d["base"].update({"bad\nkey": 1}),
        lambda d: d["arm"].update(calibration="/no/such\nfile.yaml"),
    ],
)
def test_config_errors_stay_on_one_line(tmp_path: Path, mutate: Any) -> None:
    data = _default_data()
    mutate(data)
    p = tmp_path / "c.yaml"
    p.write_text(_dump(data))
    assert isinstance(_expect_clean(load_config, p), FlamectlError)
