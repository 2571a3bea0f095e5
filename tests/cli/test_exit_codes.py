"""Exit codes: one per error kind, distinct, click's usage code unused, all listed in the README;
and the CLI exits with them (one line on stderr, no traceback)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import click

from flamectl import errors
from flamectl.errors import (
    USAGE_EXIT_CODE,
    CalibrationError,
    ConfigError,
    FlamectlError,
    FormatError,
)

REPO = Path(__file__).resolve().parents[2]


def _kinds() -> dict[str, int]:
    """Every error class directly under FlamectlError (a kind) and its code."""
    return {
        name: obj.exit_code
        for name, obj in vars(errors).items()
        if isinstance(obj, type) and FlamectlError in obj.__bases__
    }


def test_each_kind_has_its_own_code_and_none_is_usage() -> None:
    kinds = _kinds()
    assert {
        "ConfigError",
        "CalibrationError",
        "FormatError",
        "HardwareError",
        "SafetyError",
    } <= set(kinds)
    assert "MissionAborted" in kinds
    assert len(set(kinds.values())) == len(kinds), kinds
    assert click.UsageError.exit_code == USAGE_EXIT_CODE
    assert USAGE_EXIT_CODE not in kinds.values()
    assert FlamectlError.exit_code not in kinds.values()  # 1 stays "unexpected"
    assert errors.LockoutError.exit_code == errors.SafetyError.exit_code  # a kind of safety error


def test_readme_lists_every_code() -> None:
    text = (REPO / "README.md").read_text()
    section = text[text.index("### Exit codes") :]
    listed = {int(m) for m in re.findall(r"^\| (\d+)", section, flags=re.MULTILINE)}
    assert {0, 1, USAGE_EXIT_CODE, *_kinds().values()} <= listed


def _flamectl(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run(
        [sys.executable, "-m", "flamectl", *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        timeout=120,
    )


def _one_line_error(r: subprocess.CompletedProcess[str], code: int, needle: str) -> None:
    assert r.returncode == code, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr + r.stdout
    assert needle in r.stderr


def test_cli_exits_with_the_kinds_code(tmp_path: Path) -> None:
    r = _flamectl("hw", "check", "--no-such-option", cwd=tmp_path)
    assert r.returncode == USAGE_EXIT_CODE and "Traceback" not in r.stderr

    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\ncameras: {cam0: {backend: sim, calibraton: a.yaml}}\n")
    _one_line_error(
        _flamectl("config", "validate", str(bad), cwd=tmp_path), ConfigError.exit_code, "bad.yaml"
    )

    not_a_session = tmp_path / "empty"
    not_a_session.mkdir()
    _one_line_error(
        _flamectl("flame-fit", str(not_a_session), cwd=tmp_path), FormatError.exit_code, "empty"
    )

    img = tmp_path / "a.png"
    img.write_bytes(b"")
    _one_line_error(
        _flamectl(
            "calibrate", "intrinsics", str(img), "--board", "chessboard:9x6:x", "--out", str(tmp_path / "o.yaml"),
            cwd=tmp_path,
        ),
        CalibrationError.exit_code,
        "board",
    )  # fmt: skip
