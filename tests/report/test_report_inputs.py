"""Missing and damaged inputs are skipped with a listed reason, never a crash."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from report_synth import write_session, write_trial

from flamectl.errors import FormatError
from flamectl.report.build import build_report, write_report
from flamectl.report.collect import collect


def reasons(rep_or_inputs) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for s in rep_or_inputs.skipped:
        out.setdefault(s.path, []).append(s.reason)
    return out


def find(skipped: dict[str, list[str]], path: Path, word: str) -> bool:
    return any(word in r for r in skipped.get(str(path), []))


@pytest.fixture(scope="module")
def damaged(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("damaged")
    run = root / "run-1"
    write_trial(run / "trial-001", 1, precision=0.9, offset_cm=4.0, seed=1)
    write_trial(run / "trial-002", 2, seed=2, with_result=False)  # killed before its result
    t3 = write_trial(run / "trial-003", 3, seed=3)
    (t3 / "result.json").write_text('{"trial": 3, "status": "ok", "precis')  # torn write
    t4 = write_trial(run / "trial-004", 4, precision=0.5, offset_cm=9.0, seed=4, n_frames=3)
    with open(t4 / "fits.jsonl", "a") as fh:  # a fits line cut by a crash
        fh.write('{"id": "000003", "model": "arc", "center": [[0, 0, 0], [0, 0')
    (t4 / "capture" / "thermal" / "000002_cam0.png").write_bytes(b"\x89PNG\r\n\x1a\nbroken")
    (t4 / "verify" / "closeup_rgb.png").write_bytes(b"not a png at all")
    t5 = write_trial(run / "trial-005", 5, precision=0.8, offset_cm=3.0, seed=5)
    (t5 / "capture" / "session.yaml").write_text("format: flamectl-capture/1\nthreshold_K: [oops\n")
    # a standalone session: a malformed frame line, fits for an unknown frame, a bad tube
    s = root / "sess"
    write_session(s, ["light", "strong"], seed=9, models=("arc",))
    with open(s / "frames.jsonl", "a") as fh:
        fh.write(json.dumps({"id": "000003", "images": {"cam0": "x.png"}}) + "\n")
    with open(s / "fits-arc.jsonl", "a") as fh:
        fh.write(
            json.dumps(
                {
                    "id": "999999",
                    "model": "arc",
                    "center": [[0, 0, 0], [0, 0, 1]],
                    "radius": [0.01, 0.01],
                }
            )
            + "\n"
        )
        fh.write(
            json.dumps({"id": "000002", "model": "arc", "center": [[0, 0, 0]], "radius": [1]})
            + "\n"
        )
    (root / "empty").mkdir()
    return root


def test_damaged_inputs_are_listed_and_the_rest_is_reported(damaged: Path, tmp_path: Path) -> None:
    run = damaged / "run-1"
    paths = [
        damaged / "run-1",
        damaged / "sess",
        damaged / "empty",
        damaged / "missing",
        damaged / "run-1" / "run.json",
    ]
    (run / "run.json").write_text("{}")
    rep = build_report(paths, samples=0)
    write_report(rep, tmp_path / "out")
    sk = reasons(rep)
    assert find(sk, run / "trial-002", "without result.json")
    assert find(sk, run / "trial-003" / "result.json", "not valid JSON")
    assert find(sk, run / "trial-004" / "fits.jsonl", "unreadable line")
    assert find(sk, run / "trial-004" / "capture", "000002 left out of Table I")
    assert find(sk, run / "trial-004" / "verify" / "closeup_rgb.png", "not a readable image")
    assert find(sk, run / "trial-005" / "capture", "not a readable capture session")
    assert find(sk, damaged / "sess" / "frames.jsonl", "missing key")
    assert find(sk, damaged / "sess" / "fits-arc.jsonl", "not in the session: 999999")
    assert find(sk, damaged / "sess" / "fits-arc.jsonl", "N >= 2")
    assert find(sk, damaged / "empty", "no trial folders or capture sessions")
    assert find(sk, damaged / "missing", "not found")
    assert find(sk, run / "run.json", "not a folder")
    # Table II: the trials with a readable result (1, 4, 5); trial 5's result still counts
    assert [r.label for r in rep.table2.rows] == ["1", "4", "5"]
    assert rep.table2.avg_precision == pytest.approx((0.9 + 0.5 + 0.8) / 3)
    # Table I: trial-001 (2 frames), trial-002 (its fits still count: 2), trial-003 (2),
    # trial-004 (3 frames, one image broken → 2), the standalone session (2)
    assert rep.table1.cell("arc", "overall").n == 2 + 2 + 2 + 2 + 2
    page = (tmp_path / "out" / "report.html").read_text()
    assert "Skipped inputs" in page and "without result.json" in page
    md = (tmp_path / "out" / "report.md").read_text()
    assert "not valid JSON" in md
    saved = json.loads((tmp_path / "out" / "report.json").read_text())
    assert len(saved["skipped"]) == len(rep.skipped)


def test_nothing_to_report_is_an_error_not_a_crash(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(FormatError, match="nothing to report"):
        build_report([tmp_path / "empty", tmp_path / "nope"])


def test_the_report_folder_is_never_an_input(tmp_path: Path) -> None:
    write_session(tmp_path / "s", ["light"], seed=1, models=("line",))
    rep = build_report([tmp_path], samples=0)
    write_report(rep, tmp_path / "report")
    again = collect([tmp_path])
    assert len(again.sessions) == 1
    assert again.skipped == []
    shutil.rmtree(tmp_path / "report")


def test_error_records_count_as_failed_fits(tmp_path: Path) -> None:
    write_session(
        tmp_path / "s", ["light", "strong", "strong"], seed=2, models=("arc",), error_frames=(1, 2)
    )
    rep = build_report([tmp_path / "s"], samples=0)
    c = rep.table1.cell("arc", "strong")
    assert (c.n, c.n_failed, c.precision) == (0, 2, None)
    assert rep.table1.cell("arc", "overall").n_failed == 2
    assert rep.table1.cell("arc", "light").n == 1


def test_error_records_without_a_model_join_their_files_model(tmp_path: Path) -> None:
    """The spec's error record is just {id, error}: it counts against the file's one model."""
    import json

    from flamectl.report.collect import Inputs, read_fits_lenient

    ok = {"id": "1", "model": "arc", "center": [[0, 0, 0], [0, 0, 0.1]], "radius": [0.01, 0.02]}
    p = tmp_path / "fits.jsonl"
    p.write_text(json.dumps(ok) + "\n" + json.dumps({"id": "2", "error": "no flame"}) + "\n")
    by_model = read_fits_lenient(p, Inputs())
    assert list(by_model) == ["arc"]
    assert [r["id"] for r in by_model["arc"]] == ["1", "2"]
