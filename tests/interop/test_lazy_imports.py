"""The interop libraries load only in the commands that use them: `flamectl --help` (and every
command's help) stays as fast as before and works without the `interop` extra."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

HEAVY = ("mcap", "rosbags", "dask", "distributed")
REPO = Path(__file__).resolve().parents[2]

PROBE = """
import sys
from flamectl.cli.main import main
sys.argv = ["flamectl", *sys.argv[1:]]
try:
    main()
except SystemExit:
    pass
HEAVY = ("mcap", "rosbags", "dask", "distributed")
print("LOADED", sorted({m.split(".")[0] for m in sys.modules} & set(HEAVY)))
"""


@pytest.mark.parametrize(
    "args",
    [
        ["--help"],
        ["export", "--help"],
        ["import", "--help"],
        ["flame-fit", "--help"],
        ["calibrate", "export", "--help"],
    ],
)
def test_help_loads_no_interop_library(args: list[str]) -> None:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run(
        [sys.executable, "-c", PROBE, *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=True,
    ).stdout
    assert "LOADED []" in out, out[-500:]


def test_the_probe_can_see_a_loaded_library() -> None:
    """The check above is not vacuous: the same probe sees mcap once the exporter imports it."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    probe = "import mcap.writer\n" + PROBE
    out = subprocess.run(
        [sys.executable, "-c", probe, "--help"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=True,
    ).stdout
    assert "LOADED ['mcap']" in out
