"""`flamectl report PLOTDIR`: the plot map, the per-weed table and the totals, self-contained."""

from __future__ import annotations

import json
from pathlib import Path

from flamectl.config.schema import PlotConfig
from flamectl.mission.plot_log import PlotDir
from flamectl.report.plot import add_plot_sections, plot_dirs


def _plot(tmp_path: Path) -> Path:
    pd = PlotDir.create(
        tmp_path / "plot-x",
        {"plot": PlotConfig.for_simulator(2, 2.0, 2).model_dump(mode="json"), "seed": 1},
        lambda: 0.0,
    )
    pd.update_header(
        map={
            "ground_z": 0.0,
            "weeds": [
                {"id": "w00", "kind": "weed", "xy": [1.0, 0.1], "top_z": 0.05, "radius_m": 0.05},
                {"id": "w01", "kind": "weed", "xy": [1.5, -0.6], "top_z": 0.05, "radius_m": 0.04},
            ],
            "crops": [
                {"id": "c00", "kind": "crop", "xy": [1.5, -0.75], "top_z": 0.2, "radius_m": 0.1}
            ],
        },
        plan={"stops": [{"index": 0, "pose": [0.4, 0.0, 0.0], "weeds": ["w00", "w01"]}]},
    )
    pd.write_result(
        {
            "status": "ok",
            "weeds_detected": 2,
            "weeds_treated": 1,
            "weeds_skipped": {"w01": "too close to crop"},
            "weeds": [
                {"weed": "w00", "stop": 0, "outcome": "treated", "precision": 0.97},
                {"weed": "w01", "stop": 0, "outcome": "skipped", "reason": "<too close> & crop"},
            ],
        }
    )
    pd.close()
    return pd.root


def test_the_report_gets_a_plot_section(tmp_path: Path) -> None:
    root = _plot(tmp_path)
    assert plot_dirs([tmp_path]) == [root]
    out = tmp_path / "report"
    out.mkdir()
    (out / "report.html").write_text("<html><body><h1>r</h1></body></html>")
    (out / "report.md").write_text("# r\n")
    extra = add_plot_sections([root], [out / "report.html", out / "report.md"], out)
    assert {p.suffix for p in extra} == {".png", ".csv"}
    page = (out / "report.html").read_text()
    assert page.index('<section class="plot">') < page.index("</body>")
    assert "data:image/png;base64," in page  # self-contained
    assert "&lt;too close&gt; &amp; crop" in page and "<too close>" not in page  # escaped
    assert "| w01 | 0 | skipped |" in (out / "report.md").read_text()
    csv = (out / f"plot-{root.name}.csv").read_text().splitlines()
    assert csv[0].startswith("weed,stop,outcome") and len(csv) == 3
    assert json.loads((root / "plot.json").read_text())["map"]  # the plot folder is only read
