from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from flamectl.cli.main import app
from flamectl.config import DEFAULT_CONFIG, load_config
from flamectl.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]
runner = CliRunner()


def _write(tmp_path: Path, data: dict, name: str = "c.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return p


def _default_data() -> dict:
    data = yaml.safe_load(DEFAULT_CONFIG.read_text())
    # make calibration paths absolute so the file can live in tmp_path
    for cam in ("cam0", "cam1", "rgbd"):
        data["cameras"][cam]["calibration"] = str(
            (DEFAULT_CONFIG.parent / data["cameras"][cam]["calibration"]).resolve()
        )
    data["arm"]["calibration"] = str((DEFAULT_CONFIG.parent / data["arm"]["calibration"]).resolve())
    return data


@pytest.mark.parametrize("name", ["default.yaml", "spot-z1.yaml"])
def test_shipped_configs_validate(name: str) -> None:
    cfg = load_config(REPO / "configs" / name)
    assert cfg.cameras.cam0.calibration.is_file()
    assert cfg.arm.calibration.is_absolute()


def test_default_is_all_simulated() -> None:
    cfg = load_config(DEFAULT_CONFIG)
    assert {cfg.base.backend, cfg.arm.backend, cfg.torch.backend, cfg.cameras.cam0.backend} == {
        "sim"
    }


def test_relative_paths_resolve_against_the_config_folder(tmp_path: Path) -> None:
    (tmp_path / "cal").mkdir()
    data = _default_data()
    src = Path(data["cameras"]["cam0"]["calibration"])
    (tmp_path / "cal" / "c0.yaml").write_text(src.read_text())
    data["cameras"]["cam0"]["calibration"] = "cal/c0.yaml"
    p = _write(tmp_path, data)
    assert load_config(p).cameras.cam0.calibration == (tmp_path / "cal" / "c0.yaml").resolve()


@pytest.mark.parametrize("model", ["clothoid", "auto"])
def test_flame_models_beyond_the_arc_are_configurable(tmp_path: Path, model: str) -> None:
    """The clothoid and ``auto`` (arc or clothoid per fit), opt-in for aiming and flame-fit."""
    data = _default_data()
    data.update(mission={"flame_model": model}, flame_fit={"model": model})
    cfg = load_config(_write(tmp_path, data))
    assert (cfg.mission.flame_model, cfg.flame_fit.model) == (model, model)


@pytest.mark.parametrize(
    ("mutate", "expected"),
    [
        (lambda d: d["cameras"]["cam0"].update(mount_="x"), "cameras.cam0.mount_: unknown key"),
        (lambda d: d.update(torhc={}), "torhc: unknown key"),
        (lambda d: d["torch"].update(gas_channel="one"), "torch.gas_channel"),
        (
            lambda d: d["cameras"]["cam1"].update(calibration="/nope/cal.yaml"),
            "cameras.cam1.calibration: file not found",
        ),
        (lambda d: d["base"].update(backend="spot"), "base: backend 'spot' needs 'hostname'"),
        (
            lambda d: (
                d["safety"].__setitem__("ignition_safety_time_s", 9)
                if "safety" in d
                else d.update(safety={"ignition_safety_time_s": 9})
            ),
            "safety.ignition_safety_time_s",
        ),
        (lambda d: d.pop("arm"), "arm: required key missing"),
        (lambda d: d.update(mission={"flame_model": "spline"}), "mission.flame_model"),
    ],
)
def test_bad_configs_give_one_clear_line(tmp_path: Path, mutate, expected: str) -> None:
    data = _default_data()
    mutate(data)
    p = _write(tmp_path, data)
    with pytest.raises(ConfigError) as exc:
        load_config(p)
    msg = str(exc.value)
    assert msg.startswith(str(p))
    assert expected in msg
    assert "\n" not in msg


def test_cli_reports_typo_with_exit_2_and_no_traceback(tmp_path: Path) -> None:
    data = _default_data()
    data["cameras"]["cam0"]["calibraton"] = data["cameras"]["cam0"].pop("calibration")
    p = _write(tmp_path, data)
    proc = subprocess.run(
        [sys.executable, "-m", "flamectl", "config", "validate", str(p)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == ConfigError.exit_code  # 3 (2 is usage)
    assert "Traceback" not in proc.stderr + proc.stdout
    err_lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(err_lines) == 1
    assert "cameras.cam0.calibraton: unknown key" in err_lines[0]
    assert "did you mean 'calibration'" in err_lines[0]


def test_malformed_yaml_and_missing_file(tmp_path: Path) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text("cameras: [\n")
    with pytest.raises(ConfigError, match=r"not valid YAML at line 2"):
        load_config(p)
    p.write_text("- just\n- a list\n")
    with pytest.raises(ConfigError, match="expected a mapping"):
        load_config(p)
    with pytest.raises(ConfigError, match="config file not found"):
        load_config(tmp_path / "missing.yaml")


def test_env_var_fallback_and_show(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    data = _default_data()
    data["name"] = "from-env"
    p = _write(tmp_path, data)
    monkeypatch.setenv("FLAMECTL_CONFIG", str(p))
    assert load_config().name == "from-env"
    res = runner.invoke(app, ["config", "show"])
    assert res.exit_code == 0, res.output
    shown = yaml.safe_load(res.output)
    assert shown["name"] == "from-env"
    assert shown["torch"]["backend"] == "sim"
    assert Path(shown["cameras"]["cam0"]["calibration"]).is_absolute()


def test_help_lists_every_command() -> None:
    res = runner.invoke(app, ["--help"])
    assert res.exit_code == 0
    for cmd in (
        "calibrate",
        "capture",
        "flame-fit",
        "run-trial",
        "report",
        "config",
        "hw",
        "torch",
    ):
        assert cmd in res.output


def test_import_pulls_in_no_hardware_sdk() -> None:
    code = (
        "import sys, flamectl, flamectl.cli.main, flamectl.hardware.registry, flamectl.config;"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('bosdyn', 'pyrealsense2', 'unitree_arm_interface', 'serial')];"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
