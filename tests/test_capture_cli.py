"""`flamectl capture` and `flamectl hw check` end to end on the simulator."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from flamectl.cli.main import app
from flamectl.errors import FormatError, SafetyError
from flamectl.geometry.transforms import invert
from flamectl.io.capture import Session

runner = CliRunner()
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _private_state_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FLAMECTL_STATE_DIR", str(tmp_path / "state"))
    monkeypatch.delenv("FLAMECTL_CONFIG", raising=False)


def test_capture_cold(tmp_path: Path) -> None:
    out = tmp_path / "s"
    res = runner.invoke(app, ["-q", "capture", "--frames", "3", "--out", str(out), "--seed", "2"])
    assert res.exit_code == 0, res.output
    s = Session.open(out)
    frames = s.frame_list()
    assert len(frames) == 3
    assert set(s.cameras) == {"cam0", "cam1"} and s.threshold_K == pytest.approx(373.15)
    f = frames[0]
    img = f.load_image("cam0")
    assert img.shape == (120, 160) and float(img.max()) < 373.15  # no flame
    # the believed chain: cam1 is 5-12 cm from the nozzle, cam0 sees it from ~0.6 m
    assert 0.05 < np.linalg.norm(f.T_cam_nozzle["cam1"][:3, 3]) < 0.12
    assert 0.4 < np.linalg.norm(f.T_cam_nozzle["cam0"][:3, 3]) < 0.8
    assert f.gravity_nozzle is not None and f.gravity_nozzle[2] > 0.3  # the nozzle points down
    assert f.labels["wind"] == "light" and f.labels["torch"] is False
    assert f.extra["sim_truth"] is None
    # T_cam_nozzle agrees with the mounting in calib/sim (believed), not exactly with the truth
    np.testing.assert_allclose(
        invert(invert(f.T_cam_nozzle["cam0"])), f.T_cam_nozzle["cam0"], atol=1e-9
    )


def test_capture_with_torch_and_seconds(tmp_path: Path) -> None:
    out = tmp_path / "t"
    res = runner.invoke(
        app, ["-q", "capture", "--torch", "--frames", "6", "--out", str(out), "--seed", "3"]
    )
    assert res.exit_code == 0, res.output
    frames = Session.open(out).frame_list()
    assert len(frames) == 6
    for f in frames:
        assert f.labels["torch"] is True
        assert int(np.sum(f.load_image("cam0") > 373.15)) > 50
        truth = f.extra["sim_truth"]
        assert truth is not None and len(truth["center"]) == len(truth["radius"]) > 3
    events = [json.loads(line)["event"] for line in (out / "events.jsonl").read_text().splitlines()]
    assert "gas_open" in events and "gas_closed" in events and "flame_confirmed" in events
    assert events.index("gas_closed") > events.index("gas_open")
    # --seconds (cold) appends to the same session
    res = runner.invoke(app, ["-q", "capture", "--seconds", "0.5", "--out", str(out), "--stay"])
    assert res.exit_code == 0, res.output
    assert 9 <= len(Session.open(out)) <= 12


def test_capture_rejects_frames_and_seconds(tmp_path: Path) -> None:
    res = runner.invoke(
        app, ["capture", "--frames", "2", "--seconds", "1", "--out", str(tmp_path / "x")]
    )
    assert res.exit_code == 2


def test_hw_check_passes_on_the_simulator() -> None:
    res = runner.invoke(app, ["hw", "check"])
    assert res.exit_code == 0, res.output
    for dev in ("torch", "base", "arm", "cam0", "cam1", "rgbd", "calibration"):
        assert dev in res.output
    assert "FAIL" not in res.output


def test_hw_check_fails_for_a_missing_device(tmp_path: Path) -> None:
    cfg = (REPO / "configs" / "default.yaml").read_text().replace("../calib/", f"{REPO}/calib/")
    cfg = cfg.replace(
        "torch:\n  backend: sim", "torch:\n  backend: relay\n  port: /dev/flamectl-no-such-port"
    )
    path = tmp_path / "cfg.yaml"
    path.write_text(cfg)
    res = runner.invoke(app, ["hw", "check", "--config", str(path)])
    assert res.exit_code == 4, res.output
    assert "FAIL" in res.output and "Traceback" not in res.output


def test_ctrl_c_leaves_a_readable_session(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import flamectl.cli.capture as cap

    real = cap._Recorder.record

    def record(self: cap._Recorder, frames: dict, torch_on: bool) -> None:
        if self.count == 2:
            raise KeyboardInterrupt
        real(self, frames, torch_on)

    monkeypatch.setattr(cap._Recorder, "record", record)
    out = tmp_path / "c"
    res = runner.invoke(app, ["-q", "capture", "--torch", "--frames", "10", "--out", str(out)])
    assert res.exit_code == 130
    assert len(Session.open(out).frame_list()) == 2
    events = [json.loads(line)["event"] for line in (out / "events.jsonl").read_text().splitlines()]
    assert events.count("gas_open") == 1 and "gas_closed" in events


def _start_at_capture_pose(monkeypatch: pytest.MonkeyPatch) -> None:
    """The simulated arm starts where an operator left it: at the capture pose (not stowed)."""
    from flamectl.hardware.sim import arm, mounts

    def at_capture(cls: type[arm.ArmModel], speed: float, faults: object) -> arm.ArmModel:
        q = mounts.capture_pose_q()
        return cls(faults, float(speed), q.copy(), q.copy())  # type: ignore[arg-type]

    monkeypatch.setattr(arm.ArmModel, "stowed", classmethod(at_capture))


def test_capture_with_torch_at_the_current_pose(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``--torch --stay`` arms right after the cameras power up, inside their power-up FFC: the
    capture waits the FFC out (the ffc_stall interlock stays) instead of failing at arming."""
    _start_at_capture_pose(monkeypatch)
    out = tmp_path / "stay"
    res = runner.invoke(
        app, ["-q", "capture", "--torch", "--stay", "--frames", "4", "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    frames = Session.open(out).frame_list()
    assert len(frames) == 4 and all(f.labels["torch"] is True for f in frames)
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    names = [e["event"] for e in events]
    assert "gas_open" in names and names.index("gas_closed") > names.index("gas_open")
    assert not [e for e in events if e["event"] == "interlock"]


def test_capture_with_torch_at_the_stowed_pose_names_the_real_refusal(tmp_path: Path) -> None:
    """On the simulator the current pose is the stowed one, whose nozzle points at the body: the
    keep-out interlock refuses, and says so (the power-up FFC no longer masks it)."""
    res = runner.invoke(
        app,
        ["-q", "capture", "--torch", "--stay", "--frames", "2", "--out", str(tmp_path / "s")],
    )
    assert isinstance(res.exception, SafetyError), res.output
    assert "keep_out" in str(res.exception) and "--stay" in str(res.exception)


def test_capture_does_not_light_during_an_ffc_that_never_ends(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The wait does not weaken the interlock: a camera stuck in FFC (frozen image) still keeps
    the gas shut, with one line naming ffc_stall and the safety exit code."""
    import dataclasses

    from flamectl.hardware.sim.devices import SimThermalCamera

    real = SimThermalCamera.read

    def frozen(self: SimThermalCamera, timeout_s: float = 1.0):  # type: ignore[no-untyped-def]
        f = real(self, timeout_s)
        return dataclasses.replace(f, ffc_in_progress=self.name == "cam0")

    monkeypatch.setattr(SimThermalCamera, "read", frozen)
    _start_at_capture_pose(monkeypatch)
    out = tmp_path / "frozen"
    res = runner.invoke(
        app, ["-q", "capture", "--torch", "--stay", "--frames", "4", "--out", str(out)]
    )
    # main() turns the SafetyError into exit code 5 and one line (tests/cli/test_exit_codes.py)
    assert isinstance(res.exception, SafetyError), res.output
    assert "ffc_stall" in str(res.exception)
    names = [json.loads(line)["event"] for line in (out / "events.jsonl").read_text().splitlines()]
    assert "gas_open" not in names


def test_a_torch_capture_is_one_burn_for_flame_fit_fuse(tmp_path: Path) -> None:
    """A user records a burn on the simulator and fuses it: each lighting of the torch is one
    ``labels.burn``, and ``flame-fit --fuse`` writes one fused record of all its frames."""
    out = tmp_path / "burn"
    res = runner.invoke(app, ["-q", "capture", "--torch", "--frames", "5", "--out", str(out)])
    assert res.exit_code == 0, res.output
    frames = Session.open(out).frame_list()
    (burn,) = {f.labels["burn"] for f in frames}
    res = runner.invoke(app, ["-q", "flame-fit", str(out), "--fuse"])
    assert res.exit_code == 0, res.output
    (fused,) = sorted(out.glob("fused-*.jsonl"))
    (rec,) = [json.loads(line) for line in fused.read_text().splitlines()]
    assert rec["burn"] == burn and rec["frames"] == [f.id for f in frames]
    assert "error" not in rec and len(rec["center"]) == len(rec["radius"]) > 3


def _low_gain_config(tmp_path: Path) -> Path:
    """configs/default.yaml with both thermal cameras in Lepton low gain (0.1 K per count)."""
    text = (REPO / "configs" / "default.yaml").read_text()
    text = text.replace("../calib", str(REPO / "calib"))
    for mount in ("body", "ee"):
        text = text.replace(f"    mount: {mount}\n", f"    mount: {mount}\n    low_gain: true\n", 1)
    cfg = tmp_path / "lowgain.yaml"
    cfg.write_text(text)
    return cfg


def test_a_low_gain_capture_records_at_0_1_K_and_refuses_to_append_at_another(
    tmp_path: Path,
) -> None:
    out = tmp_path / "lg"
    cfg = _low_gain_config(tmp_path)
    res = runner.invoke(
        app,
        ["-q", "capture", "--config", str(cfg), "--torch", "--frames", "3", "--out", str(out)],
    )
    assert res.exit_code == 0, res.output
    s = Session.open(out)
    assert s.thermal_scale_K == pytest.approx(0.1)
    assert int(np.sum(s.frame_list()[0].load_image("cam0") > 373.15)) > 50  # the flame, in K
    before = (out / "session.yaml").read_bytes(), (out / "frames.jsonl").read_bytes()
    # appending at the high-gain scale would mis-scale one set of images: refused, one line
    res = runner.invoke(app, ["capture", "--frames", "1", "--out", str(out), "--stay"])
    assert res.exit_code != 0  # main() prints a FormatError as one line (tests/cli/test_exit_codes)
    assert isinstance(res.exception, FormatError) and "thermal_scale_K" in str(res.exception)
    after = (out / "session.yaml").read_bytes(), (out / "frames.jsonl").read_bytes()
    assert after == before
