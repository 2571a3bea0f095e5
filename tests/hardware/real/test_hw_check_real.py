"""`flamectl hw check` with the real-robot config on a machine without the devices."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]
CONFIG = REPO / "configs" / "spot-z1.yaml"

pytestmark = pytest.mark.timeout(90)


def _devices_present() -> list[str]:
    return [p for p in ("/dev/ttyUSB0", "/dev/video0", "/dev/video2") if os.path.exists(p)]


def test_hw_check_lists_every_device_unavailable_without_traceback() -> None:
    if present := _devices_present():
        pytest.skip(f"this machine has real devices attached ({', '.join(present)})")
    env = {k: v for k, v in os.environ.items() if not k.startswith("BOSDYN_CLIENT_")}
    env.pop("FLAMECTL_CONFIG", None)
    env["COLUMNS"] = "400"  # no wrapping by rich
    proc = subprocess.run(
        [sys.executable, "-m", "flamectl", "hw", "check", "--config", str(CONFIG)],
        capture_output=True,
        text=True,
        timeout=80,
        cwd=REPO,
        env=env,
    )
    out = proc.stdout + proc.stderr
    if proc.returncode == 3 and "not implemented" in out.lower():
        pytest.skip("`flamectl hw check` is not implemented yet (issue #4)")
    assert "Traceback" not in out, out
    assert proc.returncode != 0, out
    for device in ("cam0", "cam1", "rgbd", "base", "arm", "torch"):
        assert device in out, f"{device} not listed:\n{out}"
    # the reasons come from the real backends' factories
    for reason in (
        "serial port /dev/ttyUSB0 not found",
        "Spot at 192.168.80.3",
        "unitree_arm_interface",
        "/dev/video0",
        "/dev/video2",
        "pyrealsense2",
        "'realsense' extra",
    ):
        assert reason in " ".join(out.split()), f"{reason!r} missing:\n{out}"
