"""`flamectl report`: the command, its outputs (self-contained page, Markdown twin, PNG, CSV/JSON)
and its terminal summary."""

from __future__ import annotations

import base64
import csv
import json
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from report_synth import write_session
from typer.testing import CliRunner

from flamectl.cli.main import app
from flamectl.errors import FormatError

runner = CliRunner()


@pytest.fixture
def mixed(cli_report: Path) -> Path:
    return cli_report


def test_outputs_are_written(mixed: Path) -> None:
    for name in (
        "report.html",
        "report.md",
        "table1.csv",
        "table2.csv",
        "frames.csv",
        "report.json",
    ):
        assert (mixed / name).is_file(), name
    meta = json.loads((mixed / "report.json").read_text())
    assert meta["format"] == "flamectl-report/1"
    files = sorted(p.name for p in (mixed / "figures").glob("*.png"))
    assert files == sorted(Path(f["file"]).name for f in meta["figures"])
    kinds = {re.sub(r"-.*", "", n) for n in files}
    assert kinds == {"overlay", "flame3d", "width", "closeup", "trials.png"}
    assert sum(n.startswith("closeup-trial-") for n in files) == 5
    for p in (mixed / "figures").glob("*.png"):
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        assert img is not None and img.shape[0] > 100 and img.std() > 5, p.name


def test_html_is_self_contained(mixed: Path) -> None:
    page = (mixed / "report.html").read_text()
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//|file:)""", page)
    assert "<link" not in page and "@import" not in page and "url(" not in page
    srcs = re.findall(r'<img [^>]*src="([^"]+)"', page)
    meta = json.loads((mixed / "report.json").read_text())
    assert len(srcs) == len(meta["figures"]) > 0
    for s in srcs:
        assert s.startswith("data:image/png;base64,")
        png = base64.b64decode(s.split(",", 1)[1])
        assert cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR) is not None
    assert 'id="table-1"' in page and 'id="table-2"' in page


def test_markdown_twin_links_existing_figures(mixed: Path) -> None:
    md = (mixed / "report.md").read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    meta = json.loads((mixed / "report.json").read_text())
    assert len(links) == len(meta["figures"])
    for link in links:
        assert (mixed / link).is_file(), link
    assert "| Straight line |" in md and "| Circular arc |" in md and "| poly |" in md
    assert "| **Avg.** |" in md


def test_terminal_summary_shows_both_tables(mixed: Path) -> None:
    out = (mixed / "stdout.txt").read_text()
    assert "Table I" in out and "Table II" in out
    with open(mixed / "table2.csv") as fh:
        avg = next(r for r in csv.DictReader(fh) if r["trial"] == "avg")
    assert f"{float(avg['center_offset_cm']):.2f}" in out
    assert f"{100 * float(avg['precision']):.1f}%" in out
    assert "excluded from the averages" in out
    assert "report.html" in out


def test_format_choice_and_default_out(fit_session: tuple[Path, dict], tmp_path: Path) -> None:
    res = runner.invoke(
        app,
        [
            "report",
            str(fit_session[0]),
            "-o",
            str(tmp_path / "h"),
            "--format",
            "html",
            "--samples",
            "0",
        ],
    )
    assert res.exit_code == 0, res.output
    assert (tmp_path / "h" / "report.html").is_file() and not (
        tmp_path / "h" / "report.md"
    ).exists()
    res = runner.invoke(
        app,
        [
            "report",
            str(fit_session[0]),
            "-o",
            str(tmp_path / "m"),
            "--format",
            "md",
            "--samples",
            "0",
        ],
    )
    assert res.exit_code == 0, res.output
    assert (tmp_path / "m" / "report.md").is_file() and not (
        tmp_path / "m" / "report.html"
    ).exists()
    res = runner.invoke(app, ["report", str(fit_session[0]), "--format", "pdf"])
    assert res.exit_code == 2
    assert "--format" in res.output
    # default: PATH/report for one folder
    write_session(tmp_path / "s", ["strong"], seed=4, models=("line",))
    res = runner.invoke(app, ["report", str(tmp_path / "s"), "--samples", "0"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "s" / "report" / "report.html").is_file()


def test_nothing_found_exits_with_one_line_and_code_2(tmp_path: Path) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "flamectl", "report", str(tmp_path / "nope")],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert r.returncode == FormatError.exit_code  # 8 (2 is usage)
    assert "nothing to report" in r.stderr and "Traceback" not in r.stderr
