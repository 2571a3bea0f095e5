"""Fast start: ``--help`` (top level and every command) and ``--version`` import only what they
print; the lazy registry's help lines match the commands'; shell completion is on."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import click
import pytest

from flamectl import __version__
from flamectl.cli.main import COMMANDS, load_command

REPO = Path(__file__).resolve().parents[2]
HEAVY = ("scipy", "cv2", "numba", "matplotlib", "bosdyn", "sklearn", "mcap", "rosbags", "dask")

_PROBE = """
import json, sys
watch = set(json.loads(sys.argv[2]))
sys.argv = ["flamectl", *json.loads(sys.argv[1])]
from flamectl.cli.main import main
try:
    main()
except SystemExit as e:
    code = e.code
else:
    code = 0
heavy = sorted({m.split(".")[0] for m in sys.modules} & watch)
sys.stderr.write("PROBE " + json.dumps({"code": code, "heavy": heavy}) + "\\n")
"""


def _probe(*args: str) -> tuple[dict, str]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    r = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(list(args)), json.dumps(HEAVY)],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    line = next(ln for ln in r.stderr.splitlines() if ln.startswith("PROBE "))
    return json.loads(line[len("PROBE ") :]), r.stdout


def _help_paths() -> list[tuple[str, ...]]:
    paths: list[tuple[str, ...]] = [()]
    for entry in COMMANDS:
        paths.append((entry.name,))
        cmd = load_command(entry)
        if hasattr(cmd, "list_commands"):  # a group (typer's own click base class)
            paths += [(entry.name, sub) for sub in cmd.list_commands(click.Context(cmd))]
    return paths


@pytest.mark.parametrize("path", _help_paths(), ids=lambda p: " ".join(p) or "flamectl")
def test_help_imports_nothing_heavy(path: tuple[str, ...]) -> None:
    res, out = _probe(*path, "--help")
    assert res["code"] == 0
    assert res["heavy"] == [], f"flamectl {' '.join(path)} --help imported {res['heavy']}"
    assert "Usage" in out


def test_version_prints_the_package_version_and_imports_nothing_heavy() -> None:
    res, out = _probe("--version")
    assert res == {"code": 0, "heavy": []}
    assert out.strip() == f"flamectl {__version__}"


def test_registered_help_is_the_commands_own() -> None:
    """The help line ``flamectl --help`` shows (without importing) is the command's first line."""
    for entry in COMMANDS:
        cmd = load_command(entry)
        first = (cmd.help or "").strip().split("\n\n")[0].replace("\n", " ")
        assert entry.help == first, entry.name


def test_every_command_is_registered_once_and_listed() -> None:
    names = [c.name for c in COMMANDS]
    assert len(names) == len(set(names))
    _, out = _probe("--help")
    for name in names:
        assert name in out


def test_shell_completion_is_on() -> None:
    _, out = _probe("--help")
    assert "--install-completion" in out
