"""The plot section of ``flamectl report PLOTDIR``: a plot map and the per-weed table with totals.

The map (odom, metres): the boundary, the crop rows, crops (green disks), weeds coloured by
outcome (treated blue, skipped orange, failed red, interrupted purple, pending grey), weeds the
survey missed (simulator truth, black ×), the base stops (triangles) and the walked path (every
``base_arrived`` in the folders' order), each treated weed's measured hot spot (red dot).

:func:`add_plot_sections` is called after the report pages are written: for every plot folder among
the inputs it writes ``plot-<name>.png`` and ``plot-<name>.csv`` next to the pages and inserts the
section (the figure inlined as base64, so the HTML stays self-contained; every text escaped) before
the HTML page's ``</body>`` and at the end of the Markdown page.
"""

from __future__ import annotations

import base64
import csv
import html
import io
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from flamectl.io.atomic import atomic_write_bytes, atomic_write_text, read_jsonl

COLOURS = {
    "treated": "#1f77b4",
    "skipped": "#ff7f0e",
    "failed": "#d62728",
    "interrupted": "#9467bd",
    "pending": "#7f7f7f",
}


def is_plot_dir(path: Path) -> bool:
    p = Path(path) / "plot.json"
    if not p.is_file():
        return False
    try:
        return bool(json.loads(p.read_text(encoding="utf-8")).get("format") == "flamectl-plot/1")
    except (OSError, ValueError):
        return False


def plot_dirs(paths: Iterable[Path]) -> list[Path]:
    """The plot folders among ``paths`` and their direct sub-folders."""
    out: list[Path] = []
    for p in (Path(x) for x in paths):
        if is_plot_dir(p):
            out.append(p)
        elif p.is_dir():
            out.extend(c for c in sorted(p.iterdir()) if c.is_dir() and is_plot_dir(c))
    return out


def _read(root: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    head = json.loads((root / "plot.json").read_text(encoding="utf-8"))
    try:
        result = json.loads((root / "result.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        result = {}
    return head, result


def _path(root: Path) -> list[tuple[float, float]]:
    pts: list[tuple[float, float, float]] = []
    for d in root.iterdir():
        if d.is_dir() and (d / "events.jsonl").exists():
            for e in read_jsonl(d / "events.jsonl"):
                if e.get("event") == "base_arrived" and isinstance(e.get("pose"), dict):
                    pts.append((float(e.get("wall", 0.0)), e["pose"]["x"], e["pose"]["y"]))
    pts.sort()
    return [(0.0, 0.0)] + [(x, y) for _, x, y in pts]


def plot_map_png(root: Path) -> bytes:
    """The plot map as a PNG (see the module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    head, result = _read(root)
    pmap = head.get("map") or {}
    plot = head.get("plot") or {}
    fig, ax = plt.subplots(figsize=(10, 4.5), dpi=110)
    b = plot.get("boundary") or []
    if b:
        ax.plot([p[0] for p in b], [p[1] for p in b], "k-", lw=0.8, label="boundary")
    for a, c in plot.get("rows") or []:
        ax.plot([a[0], c[0]], [a[1], c[1]], color="#2ca02c", lw=0.6, ls="--")
    for c in pmap.get("crops", []):
        ax.add_patch(Circle(c["xy"], c["radius_m"], color="#2ca02c", alpha=0.45, lw=0))
    outcome = {r["weed"]: r for r in result.get("weeds", [])}
    for w in pmap.get("weeds", []):
        r = outcome.get(w["id"], {})
        col = COLOURS.get(r.get("outcome", "pending"), "#7f7f7f")
        ax.add_patch(Circle(w["xy"], w["radius_m"], color=col, alpha=0.6, lw=0))
        ax.annotate(w["id"], w["xy"], fontsize=6, ha="center", va="center")
    ends = [e for e in _events(root) if e.get("event") == "weed_end"]
    hx = [e["hotspot_center_odom"] for e in ends if e.get("hotspot_center_odom")]
    if hx:
        ax.plot([h[0] for h in hx], [h[1] for h in hx], "r.", ms=4, label="hot spot")
    stops = (head.get("plan") or {}).get("stops", [])
    if stops:
        ax.plot(
            [s["pose"][0] for s in stops], [s["pose"][1] for s in stops], "k^", ms=6, label="stop"
        )
    path = _path(root)
    ax.plot([p[0] for p in path], [p[1] for p in path], "-", color="#555", lw=0.6, label="walk")
    truth = result.get("truth") or {}
    missed = truth.get("weeds_missed_xy") or []
    if missed:
        ax.plot([m[0] for m in missed], [m[1] for m in missed], "kx", ms=6, label="missed")
    for name, col in COLOURS.items():
        ax.plot([], [], "o", color=col, label=name)
    ax.set_aspect("equal")
    ax.set_xlabel("odom x (m)")
    ax.set_ylabel("odom y (m)")
    ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.set_title(f"plot {root.name}")
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def _events(root: Path) -> list[dict[str, Any]]:
    p = root / "events.jsonl"
    return read_jsonl(p) if p.exists() else []


COLUMNS = ("weed", "stop", "outcome", "precision", "center_offset_cm", "burn_s", "reason")


def _fmt(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)


def totals(result: dict[str, Any]) -> list[tuple[str, str]]:
    keys = (
        "status",
        "weeds_detected",
        "weeds_treated",
        "crops_damaged",
        "time_s",
        "time_per_weed_s",
        "gas_open_s",
        "propane_g",
        "walk_m",
        "stops",
        "mean_precision",
        "mean_center_offset_cm",
    )
    out = [(k, _fmt(result.get(k))) for k in keys]
    out.append(("weeds_skipped", _fmt(len(result.get("weeds_skipped") or {}))))
    out.append(("weeds_failed", _fmt(len(result.get("weeds_failed") or {}))))
    tr = result.get("truth") or {}
    for k in ("weeds_total", "weeds_killed", "crop_plants_heated", "crop_hot_cm2"):
        if k in tr:
            out.append((f"truth.{k}", _fmt(tr[k])))
    if "weeds_missed" in tr:
        out.append(("truth.weeds_missed", _fmt(len(tr["weeds_missed"]))))
    return out


def section_html(root: Path, png: bytes) -> str:
    _, result = _read(root)
    e = html.escape
    rows = "".join(
        "<tr>" + "".join(f"<td>{e(_fmt(r.get(c)))}</td>" for c in COLUMNS) + "</tr>"
        for r in result.get("weeds", [])
    )
    tot = "".join(f"<tr><th>{e(k)}</th><td>{e(v)}</td></tr>" for k, v in totals(result))
    img = base64.b64encode(png).decode("ascii")
    return (
        f'<section class="plot"><h2>Plot {e(root.name)}</h2>'
        f'<img alt="plot map" src="data:image/png;base64,{img}" style="max-width:100%">'
        f"<table><thead><tr>{''.join(f'<th>{e(c)}</th>' for c in COLUMNS)}</tr></thead>"
        f"<tbody>{rows}</tbody></table><h3>Totals</h3><table>{tot}</table></section>\n"
    )


def section_md(root: Path, png_name: str) -> str:
    _, result = _read(root)

    def cell(v: Any) -> str:
        return _fmt(v).replace("|", "\\|").replace("\n", " ")

    lines = [f"## Plot {cell(root.name)}", "", f"![plot map]({png_name})", ""]
    lines.append("| " + " | ".join(COLUMNS) + " |")
    lines.append("|" + "---|" * len(COLUMNS))
    for r in result.get("weeds", []):
        lines.append("| " + " | ".join(cell(r.get(c)) for c in COLUMNS) + " |")
    lines += ["", "| total | value |", "|---|---|"]
    lines += [f"| {cell(k)} | {cell(v)} |" for k, v in totals(result)]
    return "\n".join(lines) + "\n"


def add_plot_sections(paths: Iterable[Path], written: list[Path], out: Path) -> list[Path]:
    """Add each plot folder's section to the written pages (see the module docstring)."""
    roots = plot_dirs(paths)
    if not roots:
        return []
    extra: list[Path] = []
    html_parts, md_parts = [], []
    for root in roots:
        png = plot_map_png(root)
        name = f"plot-{root.name}"
        atomic_write_bytes(out / f"{name}.png", png)
        _, result = _read(root)
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(COLUMNS)
        for r in result.get("weeds", []):
            w.writerow([r.get(c) for c in COLUMNS])
        atomic_write_text(out / f"{name}.csv", buf.getvalue())
        extra += [out / f"{name}.png", out / f"{name}.csv"]
        html_parts.append(section_html(root, png))
        md_parts.append(section_md(root, f"{name}.png"))
    for page in written:
        if page.suffix == ".html":
            text = page.read_text(encoding="utf-8")
            k = text.rfind("</body>")
            k = len(text) if k < 0 else k
            atomic_write_text(page, text[:k] + "".join(html_parts) + text[k:])
        elif page.suffix == ".md":
            text = page.read_text(encoding="utf-8")
            atomic_write_text(page, text.rstrip("\n") + "\n\n" + "\n".join(md_parts))
    return extra
