"""The import contracts of ``pyproject.toml`` ([tool.importlinter]; docs/ARCHITECTURE.md "Layers")
hold, and they catch what they are for: a back-edge across layers, and a cycle between siblings.

``lint-imports`` runs in a subprocess (as CI would run it), with its cache off so that a stale graph
cannot pass. The negative tests copy the package to a temporary folder and break it there.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# import-linter 2.x has no ``python -m`` entry; this is what its ``lint-imports`` script runs
_LINT = "import sys; from importlinter.cli import lint_imports_command; sys.exit(lint_imports_command())"


def _lint(cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", _LINT, "--no-cache", "--no-logo"],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def _copy_tree(tmp_path: Path) -> Path:
    shutil.copytree(
        REPO / "flamectl", tmp_path / "flamectl", ignore=shutil.ignore_patterns("__pycache__")
    )
    shutil.copy(REPO / "pyproject.toml", tmp_path / "pyproject.toml")
    return tmp_path


def test_import_contracts_are_kept() -> None:
    r = _lint(REPO)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    assert re.search(r"Contracts: \d+ kept, 0 broken", out), out


@pytest.mark.parametrize(
    ("files", "broken"),
    [
        # geometry (the bottom layer but errors) reaching up into the mission
        (
            {"geometry/_probe.py": "import flamectl.mission.runner\n"},
            "flamectl.geometry._probe -> flamectl.mission.runner",
        ),
        # the simulator using a real backend (independent siblings inside hardware)
        (
            {"hardware/sim/_probe.py": "from flamectl.hardware.real import relay\n"},
            "flamectl.hardware.sim._probe -> flamectl.hardware.real.relay",
        ),
        # a cycle hidden in a function-level import, inside one layer
        (
            {
                "io/_probe_a.py": "def f():\n    from flamectl.io import _probe_b  # noqa\n",
                "io/_probe_b.py": "from flamectl.io import _probe_a  # noqa\n",
            },
            "._probe_a",
        ),
    ],
    ids=["back-edge", "sibling-backends", "cycle"],
)
def test_a_broken_contract_fails(tmp_path: Path, files: dict[str, str], broken: str) -> None:
    root = _copy_tree(tmp_path)
    for rel, text in files.items():
        (root / "flamectl" / rel).write_text(text)
    r = _lint(root)
    out = r.stdout + r.stderr
    assert r.returncode != 0, out
    assert "BROKEN" in out, out
    assert broken in out, out
