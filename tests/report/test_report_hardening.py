"""Issue 19 #6/#7 in the report: trial paths stay inside their folder; every output escapes."""

from __future__ import annotations

import html
import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from markdown_it import MarkdownIt

from flamectl.report.collect import collect

OUTSIDE = "/usr/share/pixmaps/debian-logo.png"


def _trial(root: Path, **result: object) -> Path:
    root.mkdir(parents=True)
    (root / "trial.yaml").write_text("trial: 1\n")
    base = {"trial": 1, "status": "ok", "precision": 0.9, "center_offset_cm": 1.2}
    (root / "result.json").write_text(json.dumps({**base, **result}))
    return root


@pytest.mark.parametrize("closeup", [OUTSIDE, "../../../../../../" + OUTSIDE, "verify/link.png"])
def test_trial_closeup_outside_the_folder_is_skipped(tmp_path: Path, closeup: str) -> None:
    t = _trial(tmp_path / "trial-001", closeup=closeup, hotspot_mask=closeup)
    (t / "verify").mkdir()
    (t / "verify" / "link.png").symlink_to(OUTSIDE)
    (t / "evil_closeup.png").symlink_to(OUTSIDE)
    inputs = collect([t])
    (trial,) = inputs.trials
    assert trial.closeup is None and trial.hotspot_mask is None
    reasons = " ".join(s.reason for s in inputs.skipped)
    assert "outside its folder" in reasons and "closeup" in reasons


def test_trial_closeup_inside_the_folder_is_used(tmp_path: Path) -> None:
    t = _trial(tmp_path / "trial-001", closeup="verify/c.png")
    (t / "verify").mkdir()
    cv2.imwrite(str(t / "verify" / "c.png"), np.zeros((4, 4, 3), np.uint8))
    (trial,) = collect([t]).trials
    assert trial.closeup == (t / "verify" / "c.png").resolve()


# --- escapers: one per output, each with a property test -------------------------------------

_md = MarkdownIt("commonmark").enable("table")
_text = st.text(st.characters(blacklist_categories=("Cs",)), max_size=40) | st.sampled_from(
    [
        "<script>alert(1)</script>",
        "[x](javascript:alert(1))",
        "<img src=x onerror=alert(1)>",
        "![a](javascript:x)",
        "<javascript:alert(1)>",
        "a | b",
        "`code`",
        "&lt;b&gt;",
        "**bold** _it_",
        "# heading",
        "1. item",
        "\\",
    ]
)


def _visible(s: str) -> str:
    """What a reader sees of ``s``: control characters as spaces, whitespace collapsed."""
    s = "".join(" " if (ord(c) < 32 or 0x7F <= ord(c) < 0xA0) else c for c in s)
    return " ".join(s.split())


@settings(max_examples=400, deadline=None)
@given(s=_text)
def test_markdown_escape_renders_as_literal_text(s: str) -> None:
    from flamectl.report.escape import escape_md

    out = _md.render(escape_md(s)).strip()
    if not _visible(s):
        assert out == ""
        return
    assert out.startswith("<p>") and out.endswith("</p>"), out
    inner = out[3:-4]
    assert "<" not in inner and "href" not in inner, out  # no tag, no link survives
    assert _visible(html.unescape(inner)) == _visible(s)


@settings(max_examples=200, deadline=None)
@given(s=_text)
def test_markdown_escape_keeps_a_table_cell(s: str) -> None:
    from flamectl.report.escape import escape_md

    table = f"| h |\n|:--|\n| {escape_md(s)} |\n"
    out = _md.render(table)
    assert out.count("<td") == 1 and "<a " not in out and "<script" not in out
    (cell,) = re.findall(r"<td[^>]*>(.*?)</td>", out, re.DOTALL)
    assert "<" not in cell, out
    assert _visible(html.unescape(cell)) == _visible(s)


@settings(max_examples=300, deadline=None)
@given(s=_text)
def test_html_escape_is_inert_text(s: str) -> None:
    from flamectl.report.escape import escape_html

    e = escape_html(s)
    assert not re.search(r"[<>\"']", e)
    assert html.unescape(e) == s


@settings(max_examples=200, deadline=None)
@given(s=st.text(max_size=30))
def test_markdown_link_target_stays_a_relative_file(s: str) -> None:
    from flamectl.report.escape import md_link_target

    target = md_link_target("figures", s)
    assert re.fullmatch(r"figures/[A-Za-z0-9%._~-]*", target), target
    out = _md.render(f"![x]({target})")
    assert "javascript:" not in out.lower()


@settings(max_examples=400, deadline=None)
@given(s=_text | st.text(st.sampled_from("[]/\\ab=:"), max_size=20))
def test_rich_escape_is_literal(s: str) -> None:
    from rich.console import Console

    from flamectl.cli.report import rich_text

    shown = re.sub(r"[\x00-\x1f\x7f-\x9f]", " ", s)  # control codes never reach the terminal
    con = Console(record=True, width=1000, color_system=None, highlight=False)
    con.print(rich_text(s), soft_wrap=True, end="")
    assert con.export_text() == shown


def test_terminal_table_two_shows_a_markup_reason_as_text(tmp_path: Path) -> None:
    from rich.console import Console

    from flamectl.cli.report import _table_two
    from flamectl.report.build import build_report

    reason = "[/] [link=javascript:alert(1)]x[/link] [bold red]FAKE OK"
    _trial(tmp_path / "trial-001", status="aborted", reason=reason)
    rep = build_report([tmp_path / "trial-001"], samples=0)
    con = Console(record=True, width=400)
    con.print(_table_two(rep))  # raised MarkupError / swallowed the markup before the fix
    assert reason in con.export_text()


def test_report_md_and_html_keep_no_raw_html_or_links(tmp_path: Path) -> None:
    from flamectl.report.build import build_report, write_report

    evil = "<script>alert(1)</script> [x](javascript:alert(1)) <img src=x onerror=alert(2)>"
    _trial(tmp_path / "trial-001", status="aborted", reason=evil)
    rep = build_report([tmp_path / "trial-001"], samples=0)
    write_report(rep, tmp_path / "out", "both")
    md = (tmp_path / "out" / "report.md").read_text()
    rendered = _md.render(md)
    assert "<script" not in rendered, [x for x in rendered.splitlines() if "<script" in x]
    assert "href=" not in rendered and "<img src=x" not in rendered
    assert "javascript:alert(1)" in html.unescape(rendered)  # shown, as text
    page = (tmp_path / "out" / "report.html").read_text()
    assert "<script>alert" not in page and "<img src=x" not in page


def test_a_huge_declared_closeup_png_is_not_decoded(tmp_path: Path) -> None:
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "io"))
    from test_bounded_readers import _png_header_only

    from flamectl.report.build import _read_color

    png = tmp_path / "closeup.png"
    _png_header_only(png, 20000, 20000)
    assert _read_color(png) is None
