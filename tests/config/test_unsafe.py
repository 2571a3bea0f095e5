"""Issue 19 #10: dead-man times bounded by the standards; every safety weakening acknowledged."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from flamectl.cli.main import app
from flamectl.config import DEFAULT_CONFIG, load_config
from flamectl.errors import ConfigError, HardwareError

REPO = Path(__file__).resolve().parents[2]


def _data() -> dict:
    data = yaml.safe_load(DEFAULT_CONFIG.read_text())
    for cam in ("cam0", "cam1", "rgbd"):
        data["cameras"][cam]["calibration"] = str(
            (DEFAULT_CONFIG.parent / data["cameras"][cam]["calibration"]).resolve()
        )
    data["arm"]["calibration"] = str((DEFAULT_CONFIG.parent / data["arm"]["calibration"]).resolve())
    return data


def _write(tmp_path: Path, data: dict) -> Path:
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


WEAK_VALUES = {
    "person_check": False,
    "keep_out": [],
    "purge_s": 0,
    "nozzle_min_below_horizon_deg": 0,
    "keep_out_cone_half_angle_deg": 0,
    "keep_out_reach_m": 0.2,
    "camera_keep_out_radius_m": 0,
    "arm_base_keep_out_radius_m": 0,
    "watchdog_timeout_s": 2.0,
    "estop_keepalive_max_age_s": 5.0,
    "arm_position_tol_m": 0.2,
    "arm_rotation_tol_deg": 30,
    "flame_backed_threshold_K": 400.0,
    "flame_heat_radius_m": 0.1,
    "flame_heat_height_m": 0.0,
    "flame_min_rise_K": 0.0,
}


def test_every_weakening_has_a_test_value() -> None:
    from flamectl.config.unsafe import WEAKENING

    assert set(WEAK_VALUES) == {w.field for w in WEAKENING}


@pytest.mark.parametrize("field", sorted(WEAK_VALUES))
def test_weakening_needs_an_acknowledgement(tmp_path: Path, field: str) -> None:
    data = _data()
    data.setdefault("safety", {})[field] = WEAK_VALUES[field]
    with pytest.raises(ConfigError) as err:
        load_config(_write(tmp_path, data))
    msg = str(err.value)
    assert "\n" not in msg and f"safety: {field}:" in msg and f"unsafe_ok: [{field}]" in msg
    data["safety"]["unsafe_ok"] = [field]
    cfg = load_config(_write(tmp_path, data))
    from flamectl.config.unsafe import unsafe_acknowledgements

    (line,) = unsafe_acknowledgements(cfg)
    assert f"safety.{field}" in line and "UNSAFE" in line


def test_unknown_acknowledgement_is_refused(tmp_path: Path) -> None:
    data = _data()
    data.setdefault("safety", {})["unsafe_ok"] = ["person_chek"]
    with pytest.raises(ConfigError, match="unknown setting 'person_chek'"):
        load_config(_write(tmp_path, data))


@pytest.mark.parametrize(
    ("value", "ok"),
    [(1000.0, False), (1.5, False), (0.05, False), (0.3, True), (1.0, True), (0.1, True)],
)
def test_tcu_dead_man_bounded_to_100_1000_ms(tmp_path: Path, value: float, ok: bool) -> None:
    data = _data()
    data["torch"] = {"backend": "sim", "unit_timeout_s": value, "heartbeat_period_s": 0.05}
    p = _write(tmp_path, data)
    if ok:
        assert load_config(p).torch.unit_timeout_s == value
    else:
        with pytest.raises(ConfigError, match="unit_timeout_s"):
            load_config(p)


@pytest.mark.parametrize("name", ["default.yaml", "spot-z1.yaml"])
def test_shipped_configs_weaken_nothing(name: str) -> None:
    from flamectl.config.unsafe import unsafe_acknowledgements

    assert unsafe_acknowledgements(load_config(REPO / "configs" / name)) == []


def test_hw_check_and_every_trial_start_print_the_acknowledgements(tmp_path: Path) -> None:
    from flamectl.mission.runner import run_trials

    data = _data()
    data.setdefault("safety", {}).update({"person_check": False, "unsafe_ok": ["person_check"]})
    p = _write(tmp_path, data)
    r = CliRunner().invoke(app, ["hw", "check", "-c", str(p)])
    assert "UNSAFE (acknowledged): safety.person_check = false" in r.output, r.output

    def no_robot(config, seed):  # the trial start is what is checked: no robot needed
        raise HardwareError("no robot in this test")

    res = run_trials(load_config(p), trials=2, out=tmp_path / "trials", open_robot=no_robot)
    for trial in sorted(res.run_dir.glob("trial-*")):
        events = (trial / "events.jsonl").read_text()
        assert "unsafe_setting" in events and "safety.person_check" in events
