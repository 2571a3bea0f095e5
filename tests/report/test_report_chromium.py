"""The HTML page opened in headless Chromium: both tables and every figure render.

Skips only where chromium is absent and ``CI`` is unset; in CI (where ``.ci/run`` installs Debian's
chromium) a missing browser fails.
"""

from __future__ import annotations

import json
from pathlib import Path

from report_browser import assert_page_renders, chromium_or_skip, region_is_drawn


def test_page_renders_in_headless_chromium(cli_report: Path, tmp_path: Path) -> None:
    chromium_or_skip()
    out = cli_report
    meta = json.loads((out / "report.json").read_text())
    names = [Path(f["file"]).name for f in meta["figures"]]
    assert any(n.startswith("overlay-") for n in names) and any(
        n.startswith("closeup-") for n in names
    )
    pc = assert_page_renders(out / "report.html", tmp_path, names)
    # the DOM holds both tables with their rows
    assert pc.dom.count("<tr") >= 3 + 5 + 1
    assert "Circular arc" in pc.dom and "Avg." in pc.dom


def test_a_broken_image_is_detected(tmp_path: Path) -> None:
    """The page's own check works: a figure that does not decode is reported as broken."""
    chromium_or_skip()
    page = tmp_path / "p.html"
    from flamectl.report.html import _SCRIPT

    page.write_text(
        "<!DOCTYPE html><html><body><table id='table-1'><tr><td>x</td></tr></table>"
        "<table id='table-2'><tr><td>y</td></tr></table>"
        "<img data-name='bad' src='data:image/png;base64,iVBORw0KGgoAAAAbroken'>"
        f"<script>{_SCRIPT}</script></body></html>"
    )
    from report_browser import open_page

    pc = open_page(page, tmp_path)
    assert pc.broken == ["bad"]
    assert not region_is_drawn(pc.screenshot, (0, 0, 5, 5))
