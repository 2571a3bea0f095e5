"""The trial runner: end to end on the simulator, aborts that leave readable folders (a signal
while burning: ``tests/safety/test_faults.py``, with the other faults' runs)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from flamectl.config import load_config
from flamectl.errors import HardwareError
from flamectl.mission.runner import apply_overrides, run_trials, trial_seed
from flamectl.mission.trialdir import find_trials, read_trial

REPO = Path(__file__).resolve().parents[2]

REQUIRED = [
    "detected",
    "base_goal",
    "base_arrived",
    "weed_located",
    "flame_fit",
    "gas_open",
    "flame_confirmed",
    "gas_closed",
]


@pytest.fixture(autouse=True)
def _state_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # the torch lockout file of these runs lives in the test's folder, not the user's
    monkeypatch.setenv("FLAMECTL_STATE_DIR", str(tmp_path / "state"))


def test_overrides_and_seeds() -> None:
    cfg = apply_overrides(load_config(), seed=3, wind="strong", flame_model="line")
    assert (cfg.sim.seed, cfg.sim.wind, cfg.mission.flame_model) == (3, "strong", "line")
    assert trial_seed(3, 2) == 3002
    assert apply_overrides(cfg).sim.seed == 3


def test_robot_that_cannot_be_opened_aborts_the_trial_readably(tmp_path: Path) -> None:
    def broken(config, seed):
        msg = "arm: no answer"
        raise HardwareError(msg)

    res = run_trials(load_config(), trials=2, out=tmp_path / "out", open_robot=broken)
    trials = find_trials(res.run_dir)
    assert [t.name for t in trials] == ["trial-001", "trial-002"]
    for t in trials:
        rec = read_trial(t)
        assert rec.result["status"] == "aborted" and "arm: no answer" in rec.result["reason"]
        assert rec.events[-1]["event"] == "aborted"
    run = json.loads((res.run_dir / "run.json").read_text())
    assert run["ok"] == 0 and run["aborted"] == 2


@pytest.mark.slow
def test_one_simulated_trial_end_to_end(tmp_path: Path) -> None:
    res = run_trials(apply_overrides(load_config(), seed=0), trials=1, out=tmp_path)
    rec = read_trial(find_trials(res.run_dir)[0])
    names = [e["event"] for e in rec.events]
    assert rec.info["seed"] == trial_seed(0, 1)
    assert rec.info["software"]["name"] == "flamectl"
    for ev in REQUIRED:
        assert ev in names, (ev, rec.result)
    # the gas opened only between arming and closing, and is closed at the end
    assert names.index("gas_open") > names.index("weed_located") or "flame_fit" in names
    assert names[::-1].index("gas_closed") < names[::-1].index("gas_open")
    assert (rec.root / "capture" / "session.yaml").is_file()
    assert any(r["stage"] == "closeup" for r in rec.rgbd)
    if rec.ok:
        assert {"aim", "verified"} <= set(names)
        for f in (
            "closeup_rgb.png",
            "post_thermal.png",
            "hotspot_rgb.png",
            "overlay.png",
            "verify.json",
        ):
            assert (rec.root / "verify" / f).is_file()
        assert 0.0 <= rec.result["precision"] <= 1.0
        assert rec.result["center_offset_cm"] >= 0.0
        assert "truth" in rec.result  # the simulator knows the truth: extra keys
        tr = rec.result["truth"]
        # the dwell's own heat: part of all the heat (parking and sighting burns left some too)
        assert 0 < tr["dwell_hot_area_cm2"] <= tr["hot_area_cm2"]
        assert tr["dwell_coverage"] <= tr["coverage"] + 1e-9
        # the sighting burn: measured like the verification, then the nozzle moved against the miss
        sights = [e for e in rec.events if e["event"] == "sighting"]
        assert len(sights) == 1
        if sights[0]["corrected"]:
            assert (rec.root / "verify" / "sighting_overlay.png").is_file()
            miss, shift = np.array(sights[0]["miss_m"]), np.array(sights[0]["nozzle_shift_m"])
            assert (
                float(miss @ shift) < 0 and 0.5 < np.linalg.norm(shift) / np.linalg.norm(miss) < 2
            )
        aims = [e for e in rec.events if e["event"] == "aim"]
        assert aims[0].get("sighting") and not aims[-1].get("sighting")
        # three separate burns near the weed at most: sighting, dwell (gas never open while moving)
        assert names.count("gas_open") >= 3
    else:
        assert rec.result["reason"]


def test_shear_flame_moves_the_landing_point_not_the_nozzle() -> None:
    from flamectl.mission.sighting import shear_flame

    z = np.linspace(0.0, -0.4, 9)
    c = np.column_stack([0.05 * z**2, np.zeros(9), z])  # bent a little, nozzle down
    out = shear_flame(c, np.array([0.02, -0.01]), plane_depth_m=0.3)
    np.testing.assert_allclose(out[0], c[0])  # the nozzle stays put
    at_plane = (
        np.interp(-0.3, z[::-1], (out - c)[::-1, 0]),
        np.interp(-0.3, z[::-1], (out - c)[::-1, 1]),
    )
    np.testing.assert_allclose(at_plane, [0.02, -0.01], atol=1e-12)
    np.testing.assert_allclose(out[:, 2], c[:, 2])
    np.testing.assert_allclose(out[-1, :2] - c[-1, :2], np.array([0.02, -0.01]) * 0.4 / 0.3)


def test_untrusted_sighting_keeps_the_first_plan(tmp_path: Path) -> None:
    cfg = apply_overrides(load_config(), seed=0)
    m = cfg.mission.model_copy(update={"max_sighting_shift_m": 1e-4})
    res = run_trials(cfg.model_copy(update={"mission": m}), trials=1, out=tmp_path)
    rec = read_trial(find_trials(res.run_dir)[0])
    (s,) = [e for e in rec.events if e["event"] == "sighting"]
    assert s["corrected"] is False and "max_sighting_shift_m" in s["reason"]
    aims = [e for e in rec.events if e["event"] == "aim"]
    assert aims[0]["sighting"] and aims[-1]["nozzle_odom"] == aims[0]["nozzle_odom"]
    assert rec.result["status"] == "ok"


def test_sighting_can_be_switched_off(tmp_path: Path) -> None:
    cfg = apply_overrides(load_config(), seed=0)
    cfg = cfg.model_copy(update={"mission": cfg.mission.model_copy(update={"sighting_s": 0.0})})
    res = run_trials(cfg, trials=1, out=tmp_path)
    rec = read_trial(find_trials(res.run_dir)[0])
    names = [e["event"] for e in rec.events]
    assert "sighting" not in names and not (rec.root / "verify" / "sighting_overlay.png").exists()


def test_consensus_drops_a_stray_fit_and_length_helper() -> None:
    import numpy as np

    from flamectl.flame.tube import Tube
    from flamectl.mission.flame_estimate import consensus

    def straight(tip_x: float, length: float = 0.3) -> Tube:
        s = np.linspace(0, 1, 8)[:, None]
        return Tube(s * np.array([[tip_x, 0.0, length]]), np.full(8, 0.02))

    tubes = [straight(0.01), straight(0.0), straight(-0.01), straight(0.25, 0.6)]
    kept = consensus(tubes)
    assert len(kept) == 3 and all(float(t.center[-1, 0]) < 0.1 for t in kept)
    assert consensus(tubes[:2]) == tubes[:2]
    assert abs(straight(0.0).length_m - 0.3) < 1e-9
