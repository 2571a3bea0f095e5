"""`flamectl report`: the trial and flame-estimation report (issue #9)."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.table import Table

from flamectl.cli.common import console, err_console, quiet

if TYPE_CHECKING:
    from flamectl.report.build import Report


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
        tab.add_column(g.capitalize() + (" wind" if g != OVERALL else ""), justify="right")
    for m in t1.shown_models:
        row = [model_title(m)]
        for g in t1.groups:
            c = t1.cell(m, g)
            failed = f" +{c.n_failed} failed" if c.n_failed else ""
            row.append(f"{fmt_pct(c.precision)} / {fmt_pct(c.iou)} ({c.n}{failed})")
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
        tab.add_row(
            r.label,
            fmt_pct(r.precision),
            fmt_cm(r.center_offset_cm),
            r.status,
            r.reason or "",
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
            console.print(f"  {s.path}: {s.reason}", highlight=False, soft_wrap=True)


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
) -> None:
    """Tables, overlays and plots of trials and flame fits: a self-contained HTML page.

    Also its Markdown twin, the figures as PNG and the numbers as CSV/JSON.

    Table I is re-computed from the fits and the session images, Table II read from result.json.

    Damaged or missing inputs are skipped and listed in the report.
    """
    from flamectl.report.build import build_report, write_report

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
    if not quiet():
        print_summary(rep)
    pages = [p for p in written if p.suffix in (".html", ".md")]
    console.print(
        f"report: {', '.join(str(p) for p in pages)} ({len(rep.figures)} figure(s), CSV/JSON in "
        f"{dest})",
        highlight=False,
        soft_wrap=True,
    )
