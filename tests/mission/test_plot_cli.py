"""run-plot's bad inputs: one line, a non-zero exit, and the existing plot log untouched."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from flamectl.config.loader import config_to_yaml, load_config
from flamectl.errors import ConfigError
from flamectl.mission.plot_log import PlotDir

REPO = Path(__file__).resolve().parents[2]


class _Res:
    def __init__(self, p: subprocess.CompletedProcess[str]) -> None:
        self.exit_code = p.returncode
        self.output = p.stdout + p.stderr


def flamectl(*args: str) -> _Res:
    """The real command line (main() turns errors into one line and an exit code)."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "COLUMNS": "200"}
    p = subprocess.run(
        [sys.executable, "-m", "flamectl", "-q", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        cwd=REPO,
    )
    return _Res(p)


def _config_with_plot(tmp_path: Path, plot: dict) -> Path:
    data = yaml.safe_load(config_to_yaml(load_config(None)))
    data.pop("source", None)
    data["plot"] = plot
    p = tmp_path / "plot.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def _one_line_error(res, *needles: str) -> None:
    assert res.exit_code != 0
    out = res.output.strip()
    assert "Traceback" not in out
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert len(lines) <= 2, out  # typer/rich may wrap one message
    for n in needles:
        assert n in " ".join(out.split()), out


def _digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def test_a_plot_polygon_that_does_not_close(tmp_path: Path) -> None:
    cfg = _config_with_plot(tmp_path, {"boundary": [[0, -1], [3, -1], [3, 1], [0, 1]]})
    res = flamectl("run-plot", "--config", str(cfg))
    _one_line_error(res, "plot.boundary", "does not close")
    assert res.exit_code == ConfigError.exit_code


def test_rows_outside_the_plot(tmp_path: Path) -> None:
    cfg = _config_with_plot(
        tmp_path,
        {
            "boundary": [[0, -1], [3, -1], [3, 1], [0, 1], [0, -1]],
            "rows": [[[0.5, 0.0], [2.5, 0.0]], [[0.5, 1.5], [2.5, 1.5]]],
        },
    )
    res = flamectl("run-plot", "--config", str(cfg))
    _one_line_error(res, "rows[1]", "outside the plot boundary")
    assert res.exit_code == ConfigError.exit_code


def test_resume_on_a_folder_that_is_not_a_plot(tmp_path: Path) -> None:
    (tmp_path / "trial-001").mkdir()
    (tmp_path / "trial-001" / "result.json").write_text("{}")
    res = flamectl("run-plot", "--resume", str(tmp_path / "trial-001"))
    _one_line_error(res, "not a plot folder")
    res = flamectl("run-plot", "--resume", str(tmp_path / "nowhere"))
    _one_line_error(res, "no such plot folder")


def _plot_dir(tmp_path: Path) -> Path:
    from flamectl.config.schema import PlotConfig

    pd = PlotDir.create(
        tmp_path / "plot-1",
        {"plot": PlotConfig.for_simulator(1, 1.5, 2).model_dump(mode="json"), "seed": 3},
        lambda: 0.0,
    )
    pd.events.emit("plot_start", run=1)
    pd.events.emit("dwell_start", weed="w00")
    pd.close()
    return pd.root


@pytest.mark.parametrize("damage", ["plot_json", "events_middle", "map_field"])
def test_a_damaged_plot_log_is_refused_and_left_alone(tmp_path: Path, damage: str) -> None:
    root = _plot_dir(tmp_path)
    if damage == "plot_json":
        (root / "plot.json").write_text('{"format": "flamectl-plot/1", "plot": {')
    elif damage == "events_middle":
        lines = (root / "events.jsonl").read_text().splitlines()
        lines.insert(1, '{"t": 1.0, "event": "weed_')
        (root / "events.jsonl").write_text("\n".join(lines) + "\n")
    else:
        head = json.loads((root / "plot.json").read_text())
        head["map"] = {"weeds": "w00"}
        (root / "plot.json").write_text(json.dumps(head))
    before = _digest(root)
    res = flamectl("run-plot", "--resume", str(root))
    _one_line_error(res, "damaged plot log")
    assert _digest(root) == before  # nothing written, nothing appended


def test_a_torn_last_line_is_no_damage(tmp_path: Path) -> None:
    """A kill mid-write leaves a partial last line: the log stays readable (the line skipped)."""
    from flamectl.mission.plot_log import state_of

    root = _plot_dir(tmp_path)
    with open(root / "events.jsonl", "a") as fh:
        fh.write('{"t": 2.0, "event": "weed_en')
    st = state_of(root)
    assert st.dwelled == {"w00"} and st.done("w00")
