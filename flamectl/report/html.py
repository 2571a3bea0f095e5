"""The report as one self-contained HTML page: inline CSS, figures as base64 PNG data URIs.

Nothing is fetched from the network. A tiny inline script, run on ``load``, records on ``<body>``
how many images there are, which failed to decode, where each image and table is laid out and the
page height (``data-images``, ``data-broken-images``, ``data-rects``, ``data-height``,
``data-ready``), so a headless browser's DOM dump (and a screenshot cropped to those boxes) tells
whether every figure and table rendered.
"""

from __future__ import annotations

import base64

from flamectl import __version__
from flamectl.report.document import Report
from flamectl.report.escape import escape_html
from flamectl.report.tables import OVERALL, TableOne, TableTwo, fmt_cm, fmt_pct, model_title

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;margin:24px auto;
max-width:1180px;color:#1b1b1b;line-height:1.4;padding:0 16px}
h1{font-size:1.6em;margin-bottom:0}h2{margin-top:1.8em;border-bottom:1px solid #ccc}
.meta{color:#666;font-size:.9em}
table{border-collapse:collapse;margin:.6em 0}
th,td{border:1px solid #bbb;padding:4px 10px;text-align:center}
th{background:#f0f0f0}td.l,th.l{text-align:left}
tr.avg td{font-weight:bold;border-top:2px solid #555}
tr.aborted td{color:#8a1c1c;background:#fff4f4}
.note{font-size:.9em;color:#444;max-width:60em}
figure{display:inline-block;margin:8px;vertical-align:top;max-width:540px}
h3{font-size:1em;margin:.4em 0}
figure img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:.8em;color:#444}
.frame{border-top:1px dashed #ccc;padding-top:6px}
ul.skipped li{font-size:.9em}code{font-size:.9em}
"""

_SCRIPT = """
window.addEventListener('load', function () {
  var imgs = document.images, bad = [], rects = [];
  function box(el, name) {
    var r = el.getBoundingClientRect();
    rects.push([name, Math.round(r.left + window.scrollX), Math.round(r.top + window.scrollY),
                Math.round(r.width), Math.round(r.height)]);
  }
  for (var i = 0; i < imgs.length; i++) {
    var im = imgs[i], name = im.getAttribute('data-name') || String(i);
    if (!im.complete || im.naturalWidth === 0) { bad.push(name); }
    box(im, name);
  }
  var tables = document.getElementsByTagName('table');
  for (var j = 0; j < tables.length; j++) { box(tables[j], tables[j].id || 'table' + j); }
  document.body.setAttribute('data-images', String(imgs.length));
  document.body.setAttribute('data-broken-images', bad.join(' '));
  document.body.setAttribute('data-rects', JSON.stringify(rects));
  document.body.setAttribute('data-height', String(document.documentElement.scrollHeight));
  document.body.setAttribute('data-ready', '1');
});
"""


e = escape_html


def table_one_html(t1: TableOne) -> str:
    head1 = '<tr><th class="l" rowspan="2">Model</th>' + "".join(
        f'<th colspan="3">{e(g.capitalize() + (" wind" if g != OVERALL else ""))}</th>'
        for g in t1.groups
    )
    head2 = "<tr>" + "<th>Precision</th><th>IoU</th><th>Frames</th>" * len(t1.groups) + "</tr>"
    body = []
    for m in t1.shown_models:
        cells = []
        for g in t1.groups:
            c = t1.cell(m, g)
            n = f"{c.n}" + (f" (+{c.n_failed} failed)" if c.n_failed else "")
            cells.append(f"<td>{fmt_pct(c.precision)}</td><td>{fmt_pct(c.iou)}</td><td>{n}</td>")
        body.append(f'<tr><td class="l">{e(model_title(m))}</td>{"".join(cells)}</tr>')
    empty = "" if t1.models else '<p class="note">No fits found: Table I is empty.</p>'
    return f'<table id="table-1" class="table-1">{head1}</tr>{head2}{"".join(body)}</table>{empty}'


def table_two_html(t2: TableTwo) -> str:
    rows = []
    for r in t2.rows:
        cls = "" if r.status == "ok" else ' class="aborted"'
        rows.append(
            f"<tr{cls}><td>{e(r.label)}</td><td>{fmt_pct(r.precision)}</td>"
            f"<td>{fmt_cm(r.center_offset_cm)}</td><td>{e(r.status)}</td>"
            f'<td class="l">{e(r.reason or "")}</td></tr>'
        )
    rows.append(
        f'<tr class="avg"><td>Avg.</td><td>{fmt_pct(t2.avg_precision)}</td>'
        f"<td>{fmt_cm(t2.avg_center_offset_cm)}</td><td>{t2.n_ok} ok</td><td></td></tr>"
    )
    head = (
        "<tr><th>Trial</th><th>Precision</th><th>Center offset (cm)</th><th>Status</th>"
        '<th class="l">Reason</th></tr>'
    )
    empty = "" if t2.rows else '<p class="note">No trial results found: Table II is empty.</p>'
    return f'<table id="table-2" class="table-2">{head}{"".join(rows)}</table>{empty}'


def _img(name: str, png: bytes, alt: str) -> str:
    b64 = base64.b64encode(png).decode("ascii")
    return f'<img data-name="{e(name)}" alt="{e(alt)}" src="data:image/png;base64,{b64}">'


def _figures(rep: Report, group: str, empty: str) -> list[str]:
    figs = [f for f in rep.figures if f.group == group]
    if not figs:
        return [f'<p class="note">{e(empty)}</p>']
    out: list[str] = []
    keys = list(dict.fromkeys(f.key for f in figs))
    for k in keys:
        members = [f for f in figs if f.key == k]
        out.append(f'<div class="frame"><h3>{e(members[0].heading or k)}</h3>')
        out.extend(
            f"<figure>{_img(f.name, f.png, f.caption)}<figcaption>{e(f.caption)}</figcaption>"
            "</figure>"
            for f in members
        )
        out.append("</div>")
    return out


def render_html(rep: Report) -> str:
    t1, t2 = rep.table1, rep.table2
    parts: list[str] = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        "<title>flamectl report</title>",
        f"<style>{_CSS}</style></head><body>",
        "<h1>Weed flaming: flame estimation and trials</h1>",
        f'<p class="meta">flamectl {e(__version__)} · {e(rep.created)} · '
        f"{len(rep.inputs.trials)} trial(s), {len(rep.inputs.sessions)} capture session(s), "
        f"{len(t1.scores)} fit(s) scored · {len(rep.skipped)} input(s) skipped</p>",
        "<h2>Table I — Flame estimation</h2>",
        table_one_html(t1),
        '<p class="note">Re-computed from the fits and the session images, not copied from the '
        "fits' own scores: each fit's tube (its <code>center</code>/<code>radius</code> polyline) "
        "is rendered in every camera of its frame and compared with the thresholded silhouette "
        "(pixels above the session's <code>threshold_K</code>). Precision = |I∩I<sub>r</sub>| / "
        "|I<sub>r</sub>|, IoU = |I∩I<sub>r</sub>| / |I∪I<sub>r</sub>|; mean over the views of a "
        "frame, then over frames. Frames whose fit failed are counted but not averaged."
        + (
            f" {t1.n_unlabelled} frame(s) without a wind label are in Overall only."
            if t1.n_unlabelled
            else ""
        )
        + "</p>",
        "<h2>Table II — Flaming trials</h2>",
        table_two_html(t2),
        '<p class="note">Precision: share of the flamed (hot-spot) area inside the detected weed '
        "box, in the RGB close-up. Center offset: weed centre to hot-spot centre on the ground."
        + (
            f" <b>{t2.n_excluded} aborted or incomplete trial(s) are listed with their reason and "
            "excluded from the averages.</b>"
            if t2.n_excluded
            else " No trial was aborted."
        )
        + "</p>",
    ]
    parts.append("<h2>Figures — flame estimation (sampled frames)</h2>")
    parts.extend(_figures(rep, "flame", "No fitted frames to draw."))
    parts.append("<h2>Figures — flaming trials</h2>")
    parts.extend(_figures(rep, "trial", "No trial images to draw."))
    parts.append("<h2>Skipped inputs</h2>")
    if rep.skipped:
        parts.append('<ul class="skipped" id="skipped">')
        parts.extend(f"<li><code>{e(s.path)}</code>: {e(s.reason)}</li>" for s in rep.skipped)
        parts.append("</ul>")
    else:
        parts.append('<p class="note" id="skipped">None.</p>')
    parts.append(f"<script>{_SCRIPT}</script></body></html>")
    return "\n".join(parts) + "\n"
