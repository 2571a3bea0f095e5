"""Install anywhere: the packaged default config and boards, per-user state, and the built wheel
run from an empty directory (no repository on the path)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from flamectl import __version__ as flamectl_version
from flamectl.calibration.boards import DEFAULT_BOARDS_DIR, parse_board_spec
from flamectl.config import DEFAULT_CONFIG, load_config
from flamectl.safety.lockout import state_dir

REPO = Path(__file__).resolve().parents[2]


def test_packaged_default_is_the_repository_config_and_what_the_loader_uses(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.delenv("FLAMECTL_CONFIG", raising=False)
    monkeypatch.chdir(tmp_path)  # found without a configs/ in the current directory
    assert "flamectl" in DEFAULT_CONFIG.parts and "data" in DEFAULT_CONFIG.parts
    # one source of truth: the packaged file *is* the repository's configs/default.yaml
    assert DEFAULT_CONFIG.resolve() == (REPO / "configs" / "default.yaml").resolve()
    assert load_config().source == DEFAULT_CONFIG.resolve()
    assert DEFAULT_BOARDS_DIR.resolve() == (REPO / "calib" / "boards").resolve()
    assert parse_board_spec("nozzle").kind == "chessboard"


def test_state_dir_is_per_user_with_env_override(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("FLAMECTL_STATE_DIR", str(tmp_path / "override"))
    assert state_dir() == tmp_path / "override"
    monkeypatch.delenv("FLAMECTL_STATE_DIR")
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "xdg"))
    monkeypatch.chdir(tmp_path)
    assert state_dir() == tmp_path / "xdg" / "flamectl"


def _copy_source(dst: Path) -> Path:
    """The repository's package sources without build leftovers (a stale build/ could leak in)."""
    ignore = shutil.ignore_patterns(
        ".git", ".venv", "build", "*.egg-info", "__pycache__", "trials", ".*_cache", "tests"
    )
    shutil.copytree(REPO, dst, symlinks=True, ignore=ignore)
    return dst


@pytest.mark.slow
def test_wheel_installs_and_runs_from_an_empty_directory(tmp_path: Path) -> None:
    src = _copy_source(tmp_path / "src")
    # no repository on any path: PYTHONPATH would show pip and python the checkout's flamectl
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in {"PYTHONPATH", "FLAMECTL_CONFIG", "FLAMECTL_STATE_DIR"}
    }
    env["XDG_STATE_HOME"] = str(tmp_path / "xdg-state")
    wheels = tmp_path / "wheels"
    pip = [sys.executable, "-m", "pip"]
    subprocess.run(
        [*pip, "wheel", "-q", "--no-deps", str(src), "-w", str(wheels)],
        env=env,
        check=True,
        timeout=300,
    )
    (wheel,) = wheels.glob(f"flamectl-{flamectl_version}-*.whl")

    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    site = Path(
        subprocess.run(
            [py, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout.strip()
    )
    # before the dependencies are visible, so pip cannot see the repository's editable install
    subprocess.run(
        [*pip, "--python", str(py), "install", "-q", "--no-deps", str(wheel)],
        env=env,
        check=True,
        timeout=300,
    )
    # The dependencies come from this interpreter's site-packages, added as a plain path: its
    # .pth files (the repository's editable-install finder among them) are not processed, so the
    # flamectl package can only come from the wheel.
    (site / "deps.pth").write_text(sysconfig.get_path("purelib") + "\n")

    work = tmp_path / "empty"
    work.mkdir()
    where = subprocess.run(
        [py, "-c", "import flamectl.config as c; print(c.__file__); print(c.DEFAULT_CONFIG)"],
        cwd=work,
        env=env,
        check=True,
        capture_output=True,
        text=True,
    ).stdout.split()
    assert all(Path(p).is_relative_to(venv) for p in where), where
    assert Path(where[1]).read_text() == (REPO / "configs" / "default.yaml").read_text()

    flamectl = venv / "bin" / "flamectl"
    version = subprocess.run(
        [flamectl, "--version"], cwd=work, env=env, capture_output=True, text=True, check=True
    )
    assert version.stdout.strip() == f"flamectl {flamectl_version}"  # the wheel's metadata version
    run = subprocess.run(
        [flamectl, "run-trial", "--trials", "1"],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    report = subprocess.run(
        [flamectl, "report", "trials"], cwd=work, env=env, capture_output=True, text=True
    )
    assert report.returncode == 0, report.stderr[-2000:]
    assert list(work.glob("trials/**/report.html")) or list(work.glob("**/report.html"))
    assert not (work / "configs").exists()
