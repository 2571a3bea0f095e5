"""`flamectl report`: the trial and flame-estimation report (issue #9)."""

from __future__ import annotations

import contextlib
import re
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.table import Table
from rich.text import Text

from flamectl.cli.common import JsonOpt, console, err_console, json_output, print_json, quiet

if TYPE_CHECKING:
    from flamectl.report.build import Report


_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f]")


def _printable(value: object) -> str:
    """Control characters (terminal escape sequences, backspaces, line breaks) as spaces."""
    return _CONTROL.sub(" ", str(value))


def rich_text(value: object) -> Text:
    """The terminal's escaper: ``value`` as a :class:`rich.text.Text`, which rich never parses
    as markup (``[bold]``, ``[link=...]`` from an input file stay text); control characters
    become spaces, so no escape sequence from a file reaches the terminal."""
    return Text(_printable(value))


_plain = rich_text


def default_out(paths: list[Path]) -> Path:
    """``PATH/report`` for a single folder, else ``./report``."""
    if len(paths) == 1 and paths[0].is_dir():
        return paths[0] / "report"
    return Path("report")


def _table_one(rep: Report) -> Table:
    from flamectl.report.tables import OVERALL, fmt_pct, model_title

    t1 = rep.table1
    tab = Table(title="Table I — flame estimation (re-computed): precision / IoU (frames)")
    tab.add_column("Model", style="bold")
    for g in t1.groups:
        tab.add_column(_plain(g.capitalize() + (" wind" if g != OVERALL else "")), justify="right")
    for m in t1.shown_models:
        row = [_plain(model_title(m))]
        for g in t1.groups:
            c = t1.cell(m, g)
            failed = f" +{c.n_failed} failed" if c.n_failed else ""
            row.append(_plain(f"{fmt_pct(c.precision)} / {fmt_pct(c.iou)} ({c.n}{failed})"))
        tab.add_row(*row)
    return tab


def _table_two(rep: Report) -> Table:
    from flamectl.report.tables import fmt_cm, fmt_pct

    t2 = rep.table2
    tab = Table(title="Table II — flaming trials")
    for name, just in (
        ("Trial", "right"),
        ("Precision", "right"),
        ("Center offset (cm)", "right"),
        ("Status", "left"),
        ("Reason", "left"),
    ):
        tab.add_column(name, justify=just)  # type: ignore[arg-type]
    for r in t2.rows:
        style = None if r.status == "ok" else "red"
        tab.add_row(  # every cell is Text: a reason is never read as rich markup
            _plain(r.label),
            _plain(fmt_pct(r.precision)),
            _plain(fmt_cm(r.center_offset_cm)),
            _plain(r.status),
            _plain(r.reason or ""),
            style=style,
        )
    tab.add_section()
    tab.add_row(
        "Avg.",
        fmt_pct(t2.avg_precision),
        fmt_cm(t2.avg_center_offset_cm),
        f"{t2.n_ok} ok",
        "",
        style="bold",
    )
    if t2.n_excluded:
        tab.caption = f"{t2.n_excluded} aborted/incomplete trial(s) excluded from the averages"
    return tab


def print_summary(rep: Report) -> None:
    t1 = _table_one(rep)
    if not rep.table1.models:
        t1.caption = "no fits found"
    console.print(t1)
    t2 = _table_two(rep)
    if not rep.table2.rows:
        t2.caption = "no trial results found"
    console.print(t2)
    if rep.skipped:
        console.print(f"[yellow]{len(rep.skipped)} input(s) skipped:[/yellow]")
        for s in rep.skipped:
            line = Text.assemble("  ", rich_text(s.path), ": ", rich_text(s.reason))
            console.print(line, highlight=False, soft_wrap=True)


def _check_format(value: str) -> str:
    from flamectl.report.build import FORMATS

    if value not in FORMATS:
        msg = f"expected one of {', '.join(FORMATS)}, got {value!r}"
        raise typer.BadParameter(msg)
    return value


def report(
    paths: Annotated[
        list[Path],
        typer.Argument(
            metavar="PATH",
            help="Trial folders, folders of trials (e.g. run-trial's --out) and capture sessions "
            "with fits, in any mix.",
            show_default=False,
        ),
    ],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", "-o", help="Output folder. Default: PATH/report for one folder, else ./report."
        ),
    ] = None,
    format: Annotated[
        str,
        typer.Option(
            "--format", "-f", help="Page(s) to write: html, md or both.", callback=_check_format
        ),
    ] = "both",
    samples: Annotated[
        int,
        typer.Option("--samples", min=0, help="Frames per wind label drawn in the flame figures."),
    ] = 2,
    as_json: JsonOpt = False,
) -> None:
    """Tables, overlays and plots of trials and flame fits: a self-contained HTML page.

    Also its Markdown twin, the figures as PNG and the numbers as CSV/JSON.

    Table I is re-computed from the fits and the session images, Table II read from result.json.

    Damaged or missing inputs are skipped and listed in the report.
    """
    from flamectl.report.build import build_report, report_json, write_report

    json_output(as_json)
    dest = out if out is not None else default_out(paths)
    status = (
        err_console.status("building the report…", spinner="dots")
        if not quiet()
        else contextlib.nullcontext()
    )
    with status:
        rep = build_report(paths, samples=samples)
        written = write_report(rep, dest, format)
        from flamectl.report.plot import add_plot_sections  # run-plot folders: map, table

        written += add_plot_sections(paths, written, dest)
    pages = [p for p in written if p.suffix in (".html", ".md")]
    if (
        as_json
    ):  # the summary: Tables I and II, what was skipped, what was written (all: report.json)
        doc = report_json(rep)
        keep = (
            "format",
            "flamectl",
            "created",
            "table1",
            "table2",
            "failures",
            "skipped",
            "inputs",
        )
        print_json({**{k: doc[k] for k in keep}, "out": str(dest), "written": written})
        return
    if not quiet():
        print_summary(rep)
    console.print(
        Text.assemble(
            "report: ",
            rich_text(", ".join(str(p) for p in pages)),
            f" ({len(rep.figures)} figure(s), CSV/JSON in ",
            rich_text(dest),
            ")",
        ),
        highlight=False,
        soft_wrap=True,
    )
