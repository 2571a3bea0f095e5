"""Fixtures of the report tests: synthetic sessions, trial folders and one full report, each built
once per test session."""

from __future__ import annotations

from pathlib import Path

import pytest
from report_synth import write_session, write_trial

TRIALS = [  # index, status, reason, precision, offset, wind
    (1, "ok", None, 0.967, 10.49, "light"),
    (2, "ok", None, 0.925, 5.72, "strong"),
    (3, "aborted", "interlock: flame lost during burn", None, None, "strong"),
    (4, "ok", None, 1.0, 2.54, "light"),
    (5, "ok", None, 0.826, 7.32, "strong"),
]


@pytest.fixture(scope="session")
def run_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder of trials as run-trial writes it (OUT/run-*/trial-NNN), 5 trials, one aborted."""
    out = tmp_path_factory.mktemp("trials")
    run = out / "run-20260101-000000"
    for i, status, reason, p, o, wind in TRIALS:
        write_trial(
            run / f"trial-{i:03d}",
            i,
            status=status,
            reason=reason,
            precision=p,
            offset_cm=o,
            wind=wind,
            seed=i,
        )
    (run / "run.json").write_text("{}")
    return out


@pytest.fixture(scope="session")
def fit_session(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """A capture session with arc, line and a third model's fits, light/strong/unlabelled frames."""
    root = tmp_path_factory.mktemp("sess") / "session-a"
    winds = ["light", "strong", "light", "strong", "light", "strong", None, "light"]
    fits = write_session(root, winds, seed=7, models=("arc", "line", "poly"), error_frames=(5,))
    return root, fits


@pytest.fixture(scope="session")
def cli_report(
    run_folder: Path, fit_session: tuple[Path, dict], tmp_path_factory: pytest.TempPathFactory
) -> Path:
    """``flamectl report RUNS SESSION --out OUT --samples 1`` (both formats); returns OUT, with the
    command's output in ``OUT/stdout.txt``."""
    from typer.testing import CliRunner

    from flamectl.cli.main import app

    out = tmp_path_factory.mktemp("cli") / "out"
    args = ["report", str(run_folder), str(fit_session[0]), "--out", str(out), "--samples", "1"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    (out / "stdout.txt").write_text(res.output)
    return out
