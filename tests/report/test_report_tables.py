"""Table I and Table II numbers, checked against values computed here from the same files.

The expected Table I comes from reading the session and fits files directly (yaml/json/cv2) and
an independent ray–ball test of each fit's tube (``report_synth.oracle_silhouette``), not from
flamectl's renderer or readers.
"""

from __future__ import annotations

import csv
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from report_synth import GROUPS, expected_table_one

from flamectl.report.build import build_report, write_report
from flamectl.report.tables import mask_scores


def _num(v: str) -> float | None:
    return float(v) if v != "" else None


def read_table1_csv(
    path: Path,
) -> dict[tuple[str, str], tuple[int, int, float | None, float | None]]:
    out = {}
    with open(path) as fh:
        for row in csv.DictReader(fh):
            out[(row["model"], row["wind"])] = (
                int(row["frames"]),
                int(row["failed"]),
                _num(row["precision"]),
                _num(row["iou"]),
            )
    return out


def test_mask_scores_definitions() -> None:
    obs = np.zeros((4, 4), bool)
    ren = np.zeros((4, 4), bool)
    assert mask_scores(obs, ren) == (0.0, 1.0)  # nothing rendered: precision 0; empty union: IoU 1
    obs[0, :] = True
    ren[0, :2] = True
    ren[1, :2] = True
    assert mask_scores(obs, ren) == pytest.approx((2 / 4, 2 / 6))


def test_table_one_is_recomputed_and_matches_an_independent_oracle(
    fit_session: tuple[Path, dict], tmp_path: Path
) -> None:
    root, _ = fit_session
    rep = build_report([root], samples=0)
    write_report(rep, tmp_path / "out")
    got = read_table1_csv(tmp_path / "out" / "table1.csv")
    want, per_frame = expected_table_one([(root, sorted(root.glob("fits-*.jsonl")), None)])
    assert rep.table1.models == ["line", "arc", "poly"]  # the paper's order, then any other model
    assert set(got) == {(m, g) for m in ("line", "arc", "poly") for g in GROUPS}
    for key, (n, nf, p, i) in want.items():
        gn, gnf, gp, gi = got[key]
        assert (gn, gnf) == (n, nf), key
        assert gp == pytest.approx(p, abs=0.02), key
        assert gi == pytest.approx(i, abs=0.02), key
        # the fits' own (deliberately wrong) score is not what the table shows
        assert abs(gp - 0.1615) > 0.1
    # per frame, too (frames.csv)
    with open(tmp_path / "out" / "frames.csv") as fh:
        rows = [r for r in csv.DictReader(fh) if r["precision"]]
    assert len(rows) == len(per_frame)
    for r in rows:
        p, i = per_frame[(r["model"], str(root), r["frame"])]
        assert float(r["precision"]) == pytest.approx(p, abs=0.03)
        assert float(r["iou"]) == pytest.approx(i, abs=0.03)
        assert float(r["own_precision"]) == pytest.approx((0.123 + 0.2) / 2)
    # the unlabelled frame counts in overall only; the failed fit is counted, not averaged
    assert got[("arc", "overall")][0] == got[("arc", "light")][0] + got[("arc", "strong")][0] + 1
    assert got[("arc", "strong")][1] == 1
    # the page shows the same numbers
    page = (tmp_path / "out" / "report.html").read_text()
    t1 = page[page.index('id="table-1"') : page.index("</table>", page.index('id="table-1"'))]
    for m, title in (("line", "Straight line"), ("arc", "Circular arc")):
        row = re.search(rf"<tr><td class=\"l\">{title}</td>(.*?)</tr>", t1).group(1)
        cells = re.findall(r"<td>([^<]*)</td>", row)
        for k, g in enumerate(GROUPS):
            _, _, p, i = want[(m, g)]
            assert abs(float(cells[3 * k].rstrip("%")) - 100 * p) <= 2.1
            assert abs(float(cells[3 * k + 1].rstrip("%")) - 100 * i) <= 2.1


def test_table_one_on_the_flame_sample(
    flame_sample: Path, flame_sample_gt: Path, tmp_path: Path
) -> None:
    """Real two-view thermal frames (distortion, burner head, noise) with fits written here."""
    sess = tmp_path / "flame-sample"
    sess.mkdir()
    shutil.copy(flame_sample / "session.yaml", sess)
    shutil.copy(flame_sample / "frames.jsonl", sess)
    # copied, not symlinked: a session's images must resolve inside its folder (issue 19 #6)
    shutil.copytree(flame_sample / "thermal", sess / "thermal")
    with open(sess / "fits-line.jsonl", "w") as fl, open(sess / "fits-arc.jsonl", "w") as fa:
        for npz in sorted((flame_sample_gt / "vox").glob("*.npz"))[::2]:  # 12 of the 24 frames
            c = np.load(npz)["centerline"]
            c = c[np.linspace(0, len(c) - 1, 12).round().astype(int)]
            fa.write(
                json.dumps(
                    {
                        "id": npz.stem,
                        "model": "arc",
                        "center": c.tolist(),
                        "radius": np.linspace(0.01, 0.03, 12).tolist(),
                    }
                )
                + "\n"
            )
            z = np.linspace(0.0, 0.25, 3)
            fl.write(
                json.dumps(
                    {
                        "id": npz.stem,
                        "model": "line",
                        "center": np.column_stack([0 * z, 0 * z, z]).tolist(),
                        "radius": [0.025] * 3,
                    }
                )
                + "\n"
            )
    rep = build_report([sess], samples=0)
    want, _ = expected_table_one(
        [(sess, [sess / "fits-arc.jsonl", sess / "fits-line.jsonl"], None)]
    )
    assert rep.table1.cell("arc", "light").n == 4
    assert rep.table1.cell("arc", "strong").n == 8
    for (m, g), (n, nf, p, i) in want.items():
        c = rep.table1.cell(m, g)
        assert (c.n, c.n_failed) == (n, nf)
        assert c.precision == pytest.approx(p, abs=0.02), (m, g)
        assert c.iou == pytest.approx(i, abs=0.02), (m, g)
    assert rep.skipped == []


def test_table_two_matches_the_results(run_folder: Path, tmp_path: Path) -> None:
    rep = build_report([run_folder], samples=0)
    write_report(rep, tmp_path / "out")
    results = [json.loads(p.read_text()) for p in sorted(run_folder.rglob("result.json"))]
    ok = [r for r in results if r["status"] == "ok"]
    with open(tmp_path / "out" / "table2.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["trial"] for r in rows] == ["1", "2", "3", "4", "5", "avg"]
    for r, res in zip(rows[:-1], results, strict=True):
        assert r["status"] == res["status"]
        if res["status"] == "ok":
            assert float(r["precision"]) == pytest.approx(res["precision"], rel=1e-5)
            assert float(r["center_offset_cm"]) == pytest.approx(res["center_offset_cm"], rel=1e-5)
        else:
            assert r["reason"] == res["reason"]
            assert r["precision"] == ""
    avg = rows[-1]
    assert float(avg["precision"]) == pytest.approx(np.mean([r["precision"] for r in ok]), rel=1e-5)
    assert float(avg["center_offset_cm"]) == pytest.approx(
        np.mean([r["center_offset_cm"] for r in ok]), rel=1e-5
    )
    assert rep.table2.n_excluded == 1
    page = (tmp_path / "out" / "report.html").read_text()
    assert "interlock: flame lost during burn" in page
    assert "excluded from the averages" in page
    t2 = page[page.index('id="table-2"') :]
    avg_row = re.search(r'<tr class="avg"><td>Avg.</td><td>([^<]*)</td><td>([^<]*)</td>', t2)
    assert avg_row.group(1) == f"{100 * np.mean([r['precision'] for r in ok]):.1f}%"
    assert avg_row.group(2) == f"{np.mean([r['center_offset_cm'] for r in ok]):.2f}"
    md = (tmp_path / "out" / "report.md").read_text()
    assert f"**{np.mean([r['center_offset_cm'] for r in ok]):.2f}**" in md
    # the trials' capture sessions feed Table I (arc only, the run's model; wind from the trial)
    assert rep.table1.models == ["arc"]
    assert rep.table1.cell("arc", "overall").n == 10
    assert rep.table1.cell("arc", "light").n == 4
