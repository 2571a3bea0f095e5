"""The report's Markdown twin (GitHub-flavoured tables; figures linked as PNG files)."""

from __future__ import annotations

from flamectl import __version__
from flamectl.report.document import Report
from flamectl.report.escape import escape_md, md_link_target
from flamectl.report.tables import OVERALL, TableOne, TableTwo, fmt_cm, fmt_pct, model_title

_cell = escape_md  # every value from an input file is shown as literal text


def table_one_md(t1: TableOne) -> str:
    cols = ["Model"]
    for g in t1.groups:
        name = g.capitalize() + (" wind" if g != OVERALL else "")
        cols += [f"{name} precision", f"{name} IoU", f"{name} frames"]
    lines = [
        "| " + " | ".join(cols) + " |",
        "|" + "|".join([":--", *["--:"] * (len(cols) - 1)]) + "|",
    ]
    for m in t1.shown_models:
        row = [model_title(m)]
        for g in t1.groups:
            c = t1.cell(m, g)
            n = f"{c.n}" + (f" (+{c.n_failed} failed)" if c.n_failed else "")
            row += [fmt_pct(c.precision), fmt_pct(c.iou), n]
        lines.append("| " + " | ".join(_cell(v) for v in row) + " |")
    empty = "" if t1.models else "\n_No fits found: Table I is empty._\n"
    return "\n".join(lines) + "\n" + empty


def table_two_md(t2: TableTwo) -> str:
    lines = [
        "| Trial | Precision | Center offset (cm) | Status | Reason |",
        "|--:|--:|--:|:--|:--|",
    ]
    for r in t2.rows:
        lines.append(
            f"| {_cell(r.label)} | {fmt_pct(r.precision)} | {fmt_cm(r.center_offset_cm)} | "
            f"{_cell(r.status)} | {_cell(r.reason or '')} |"
        )
    lines.append(
        f"| **Avg.** | **{fmt_pct(t2.avg_precision)}** | **{fmt_cm(t2.avg_center_offset_cm)}** | "
        f"{t2.n_ok} ok | |"
    )
    empty = "" if t2.rows else "\n_No trial results found: Table II is empty._\n"
    return "\n".join(lines) + "\n" + empty


def _figures(rep: Report, group: str, figdir: str, empty: str) -> list[str]:
    figs = [f for f in rep.figures if f.group == group]
    if not figs:
        return [empty, ""]
    out: list[str] = []
    for k in dict.fromkeys(f.key for f in figs):
        members = [f for f in figs if f.key == k]
        out += [f"### {_cell(members[0].heading or k)}", ""]
        for f in members:
            link = md_link_target(figdir, f.name)
            out += [f"![{_cell(f.name)}]({link})", "", f"_{_cell(f.caption)}_", ""]
    return out


def render_markdown(rep: Report, figdir: str = "figures") -> str:
    t1, t2 = rep.table1, rep.table2
    out = [
        "# Weed flaming: flame estimation and trials",
        "",
        f"flamectl {__version__} · {rep.created} · {len(rep.inputs.trials)} trial(s), "
        f"{len(rep.inputs.sessions)} capture session(s), {len(t1.scores)} fit(s) scored · "
        f"{len(rep.skipped)} input(s) skipped",
        "",
        "## Table I — Flame estimation",
        "",
        table_one_md(t1),
        "Re-computed from the fits and the session images, not copied from the fits' own scores: "
        "each fit's tube is rendered in every camera of its frame and compared with the "
        "thresholded silhouette. Precision = |I∩I_r| / |I_r|, IoU = |I∩I_r| / |I∪I_r|; mean over "
        "the views of a frame, then over frames. Frames whose fit failed are counted but not "
        "averaged."
        + (
            f" {t1.n_unlabelled} frame(s) without a wind label are in Overall only."
            if t1.n_unlabelled
            else ""
        ),
        "",
        "## Table II — Flaming trials",
        "",
        table_two_md(t2),
        "Precision: share of the flamed (hot-spot) area inside the detected weed box, in the RGB "
        "close-up. Center offset: weed centre to hot-spot centre on the ground."
        + (
            f" **{t2.n_excluded} aborted or incomplete trial(s) are listed with their reason and "
            "excluded from the averages.**"
            if t2.n_excluded
            else " No trial was aborted."
        ),
        "",
        "## Figures — flame estimation (sampled frames)",
        "",
    ]
    out += _figures(rep, "flame", figdir, "_No fitted frames to draw._")
    out += ["## Figures — flaming trials", ""]
    out += _figures(rep, "trial", figdir, "_No trial images to draw._")
    out += ["## Skipped inputs", ""]
    if rep.skipped:
        out += [f"- {_cell(s.path)}: {_cell(s.reason)}" for s in rep.skipped]
    else:
        out.append("None.")
    return "\n".join(out) + "\n"
