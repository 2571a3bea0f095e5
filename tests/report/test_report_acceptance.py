"""Acceptance (issue #9): ``flamectl run-trial --trials N --out T && flamectl report T`` produces
the page; it renders in headless Chromium; its tables' numbers match values computed here from
the trial folders (result.json for Table II; capture sessions + fits with an independent
silhouette oracle for Table I).

Two trials, not the Quick start's five: every table row and average is still checked against
more than one trial, and the Quick start itself (run by ``.ci/run`` before the tests) is the
five-trial run.

Skips (with the reason) only while ``run-trial`` is still the not-implemented stub (exit 3).
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from report_browser import assert_page_renders
from report_synth import expected_table_one

N_TRIALS = 2


def _flamectl(*args: str, timeout: float) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "flamectl", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
        env={**os.environ, "COLUMNS": "160"},
    )


def _trial_wind(trial: Path) -> str | None:
    res = json.loads((trial / "result.json").read_text())
    w = res.get("wind")
    if w is None:
        w = (yaml.safe_load((trial / "trial.yaml").read_text()) or {}).get("wind")
    return w


@pytest.mark.slow
def test_run_trial_then_report(tmp_path: Path) -> None:
    T = tmp_path / "T"
    r = _flamectl("run-trial", "--trials", str(N_TRIALS), "--out", str(T), timeout=1200)
    if r.returncode == 3 and "not implemented" in r.stderr:
        pytest.skip("`flamectl run-trial` is not built yet (issue #7): " + r.stderr.strip())
    # run-trial exits 6 (MissionAborted) when a trial aborted; its folders are complete, and an
    # aborted trial is exactly what the report must list: both codes are accepted
    assert r.returncode in (0, 6), (
        f"run-trial failed ({r.returncode}):\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    )
    r = _flamectl("report", str(T), timeout=600)
    assert r.returncode == 0, (
        f"report failed ({r.returncode}):\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    )
    out = T / "report"
    page = out / "report.html"
    assert page.is_file() and (out / "report.md").is_file()
    assert "Table I" in r.stdout and "Table II" in r.stdout

    # Table II against the result.json files
    trials = sorted(p.parent for p in T.rglob("result.json") if "report" not in p.parts)
    assert len(trials) == N_TRIALS
    results = [json.loads((t / "result.json").read_text()) for t in trials]
    with open(out / "table2.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == N_TRIALS + 1 and rows[-1]["trial"] == "avg"
    by_index = {r["trial"]: r for r in rows[:-1]}
    for res in results:
        row = by_index[str(res["trial"])]
        assert row["status"] == res["status"]
        if res["status"] == "ok":
            assert float(row["precision"]) == pytest.approx(res["precision"], rel=1e-5, abs=1e-6)
            assert float(row["center_offset_cm"]) == pytest.approx(
                res["center_offset_cm"], rel=1e-5, abs=1e-6
            )
        else:
            assert row["reason"] == (res.get("reason") or "")
    ok = [x for x in results if x["status"] == "ok"]
    if ok:
        assert float(rows[-1]["precision"]) == pytest.approx(
            np.mean([x["precision"] for x in ok]), rel=1e-5
        )
        assert float(rows[-1]["center_offset_cm"]) == pytest.approx(
            np.mean([x["center_offset_cm"] for x in ok]), rel=1e-5
        )

    # Table I against the trials' capture sessions and fits, computed independently
    sources = []
    for t in trials:
        fits = sorted(t.glob("fits*.jsonl")) + sorted((t / "capture").glob("fits*.jsonl"))
        if (t / "capture" / "session.yaml").is_file() and fits:
            sources.append((t / "capture", fits, _trial_wind(t)))
    want, _ = expected_table_one(sources)
    with open(out / "table1.csv") as fh:
        got = {(r["model"], r["wind"]): r for r in csv.DictReader(fh)}
    for key, (n, nf, p, i) in want.items():
        g = got[key]
        assert (int(g["frames"]), int(g["failed"])) == (n, nf), key
        if p is not None:
            assert float(g["precision"]) == pytest.approx(p, abs=0.02), key
            assert float(g["iou"]) == pytest.approx(i, abs=0.02), key

    # the page in headless Chromium: both tables and every figure render
    meta = json.loads((out / "report.json").read_text())
    names = [Path(f["file"]).name for f in meta["figures"]]
    assert sum(n.startswith("closeup-trial-") for n in names) >= len(ok)
    assert_page_renders(page, tmp_path, names)
