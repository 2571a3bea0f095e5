"""Assemble the report: collect inputs, compute Tables I/II, draw figures, write every output.

Output folder (``OUT``)::

    report.html      self-contained page (figures as base64 data URIs, no network)
    report.md        its Markdown twin (figures linked from figures/)
    figures/*.png    every figure
    table1.csv       model, wind, frames, failed, precision, iou
    table2.csv       trial, precision, center_offset_cm, status, reason (+ the avg row)
    frames.csv       per fit: re-computed precision/IoU per view and mean, the fit's own score
    report.json      all of the above as numbers (``format: flamectl-report/1``), skipped inputs
"""

from __future__ import annotations

import contextlib
import csv
import datetime as _dt
import io
import json
import logging
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from flamectl import __version__
from flamectl.errors import FlamectlError, FormatError
from flamectl.io.atomic import atomic_write_bytes, to_jsonable
from flamectl.io.thermal import png_header
from flamectl.report import figures as fig
from flamectl.report.collect import (
    REPORT_MARKER,
    Inputs,
    SessionInput,
    collect,
    is_report_dir,
)
from flamectl.report.document import Report
from flamectl.report.html import render_html
from flamectl.report.markdown import render_markdown
from flamectl.report.tables import (
    OVERALL,
    FrameScore,
    Renderer,
    TableOne,
    TableTwo,
    fmt_cm,
    fmt_pct,
    render_fit,
    table_one,
    table_two,
)
from flamectl.report.width import width_data

log = logging.getLogger(__name__)

FORMATS = ("html", "md", "both")


def _slug(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", s).strip("-") or "x"


def sample_frames(scores: list[FrameScore], per_label: int) -> list[tuple[str, str]]:
    """Up to ``per_label`` frames per wind label, evenly spread, as (session, frame id)."""
    seen: dict[str | None, list[tuple[str, str]]] = {}
    for s in scores:
        key = (s.session, s.frame_id)
        lst = seen.setdefault(s.wind, [])
        if key not in lst:
            lst.append(key)
    out: list[tuple[str, str]] = []
    order = ["light", "strong", *sorted(k for k in seen if k not in ("light", "strong", None))]
    if None in seen:
        order.append(None)  # type: ignore[arg-type]
    for label in order:
        lst = seen.get(label, [])
        if not lst or per_label <= 0:
            continue
        idx = np.unique(np.linspace(0, len(lst) - 1, min(per_label, len(lst))).round().astype(int))
        out.extend(lst[i] for i in idx)
    return out


def _fill_model(models: list[str]) -> str | None:
    if "arc" in models:
        return "arc"
    others = [m for m in models if m != "line"]
    return others[0] if others else None


def frame_figures(
    si: SessionInput,
    frame_id: str,
    models: list[str],
    inputs: Inputs,
    render: Renderer = render_fit,
) -> list[fig.FigureFile]:
    """Fig. 5 overlay, 3D view and Fig. 4c width plot of one frame."""
    frame = si.frame(frame_id)
    if frame is None:
        return []
    recs = {
        m: si.fits[m].records[frame_id]
        for m in models
        if m in si.fits
        and frame_id in si.fits[m].records
        and "error" not in si.fits[m].records[frame_id]
    }
    if not recs:
        return []
    fill = _fill_model(list(recs))
    wind = si.wind_of(frame) or "unlabelled"
    tag = _slug(f"{si.label}-{frame_id}")
    title = f"{si.label} · frame {frame_id} · {wind} wind"
    out: list[fig.FigureFile] = []
    views = []
    try:
        for cam in frame.images:
            if cam not in si.session.cameras or cam not in frame.T_cam_nozzle:
                continue
            temp = frame.load_image(cam)
            masks = {
                m: render(r, si.session.cameras[cam], frame.T_cam_nozzle[cam])
                for m, r in recs.items()
            }
            views.append((cam, temp, masks))
    except (FlamectlError, ValueError) as err:
        inputs.skip(si.path, f"frame {frame_id}: no overlay figure: {err}")
        views = []
    if views:
        out.append(
            fig.FigureFile(
                f"overlay-{tag}.png",
                f"{title}: thermal views; red = {fill or '—'} model re-projected, white = "
                f"thresholded (> {si.session.threshold_K:.1f} K), outlines = other models "
                "(blue: straight line).",
                fig.overlay_figure(title, views, si.session.threshold_K, fill),
                "flame",
                tag,
                title,
            )
        )
    tubes = {
        m: (np.asarray(r["center"], dtype=np.float64), np.asarray(r["radius"], dtype=np.float64))
        for m, r in recs.items()
    }
    main = fill or next(iter(recs))
    out.append(
        fig.FigureFile(
            f"flame3d-{tag}.png",
            f"{title}: reconstructed flame ({main} model, surface; other models wireframe) in the "
            "nozzle frame {H}, cm; axes X red, Y green, Z blue; g = gravity.",
            fig.flame3d_figure(title, tubes, main, frame.gravity_nozzle),
            "flame",
            tag,
            title,
        )
    )
    try:
        wd = width_data(si, frame, recs[main])
    except (FlamectlError, ValueError, np.linalg.LinAlgError) as err:
        inputs.skip(si.path, f"frame {frame_id}: no width figure: {err}")
        wd = None
    if wd is not None:
        parts = [f"{title}: cross-section width w(l) of the {main} model (red line)"]
        if wd.lo is not None:
            parts.append("its GP band (±2σ, shaded)")
        if wd.points_l is not None and wd.points_l.size:
            parts.append("the surface-point widths (black dots)")
        out.append(
            fig.FigureFile(
                f"width-{tag}.png",
                ", ".join(parts) + f". Source: {wd.source}.",
                fig.width_figure(f"{title} · {main}", wd),
                "flame",
                tag,
                title,
            )
        )
    return out


_MAX_IMAGE_BYTES = 64 * 1024 * 1024
_MAX_IMAGE_PIXELS = 8192 * 8192  # a close-up is a few megapixels


def _image_bytes(path: Path) -> np.ndarray | None:
    """The file's bytes if it is a plausible image: bounded size, and a PNG's declared size
    (read from its header, before anything is decoded) within :data:`_MAX_IMAGE_PIXELS`."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read(_MAX_IMAGE_BYTES + 1)
    except OSError:
        return None
    if not raw or len(raw) > _MAX_IMAGE_BYTES:
        return None
    if raw[:8] == b"\x89PNG\r\n\x1a\n":
        try:
            width, height, _, _ = png_header(raw[:33], path)
        except FormatError:
            return None
        if width * height > _MAX_IMAGE_PIXELS:
            return None
    return np.frombuffer(raw, dtype=np.uint8)


def _read_color(path: Path) -> np.ndarray | None:
    data = _image_bytes(path)
    return cv2.imdecode(data, cv2.IMREAD_COLOR) if data is not None else None


def _read_mask(path: Path) -> np.ndarray | None:
    data = _image_bytes(path)
    img = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE) if data is not None else None
    return None if img is None else img > 0


def _bbox(v: Any) -> list[float] | None:
    try:
        a = np.asarray(v, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        return None
    return [float(x) for x in a[:4]] if a.size >= 4 and np.all(np.isfinite(a[:4])) else None


def _point(v: Any) -> list[float] | None:
    try:
        a = np.asarray(v, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        return None
    return [float(x) for x in a[:2]] if a.size >= 2 and np.all(np.isfinite(a[:2])) else None


def trial_figures(inputs: Inputs, t2: TableTwo) -> list[fig.FigureFile]:
    out: list[fig.FigureFile] = []
    for t in inputs.trials:
        if t.closeup is None:
            if t.status == "ok":
                inputs.skip(t.path, "no RGB close-up image found: no Fig. 7 panel")
            continue
        bgr = _read_color(t.closeup)
        if bgr is None:
            inputs.skip(t.closeup, "not a readable image (corrupt or truncated): no Fig. 7 panel")
            continue
        mask = None
        if t.hotspot_mask is not None:
            mask = _read_mask(t.hotspot_mask)
            if mask is None:
                inputs.skip(t.hotspot_mask, "hot-spot mask not readable: drawn as its centre only")
            elif mask.shape != bgr.shape[:2]:
                inputs.skip(
                    t.hotspot_mask,
                    f"hot-spot mask is {mask.shape[1]}x{mask.shape[0]}, the close-up "
                    f"{bgr.shape[1]}x{bgr.shape[0]}: drawn as its centre only",
                )
                mask = None
        bbox = _bbox(t.result.get("weed_bbox"))
        centre = _point(t.result.get("hotspot_center"))
        rgb = fig.closeup_image(bgr, bbox, mask, centre)
        if t.status == "ok":
            note = f"precision {fmt_pct(t.precision)}, offset {fmt_cm(t.center_offset_cm)} cm"
        else:
            note = f"{t.status}: {t.reason or 'no reason given'}"
        out.append(
            fig.FigureFile(
                f"closeup-trial-{_slug(t.label)}.png",
                f"Trial {t.label}: RGB close-up; green = weed box, red = re-projected post-flame "
                f"hot spot. {note}.",
                fig.closeup_figure(f"Trial {t.label}", rgb, note),
                "trial",
                "closeups",
                "Fig. 7 — RGB close-ups",
            )
        )
    if t2.rows:
        out.append(
            fig.FigureFile(
                "trials.png",
                "Precision (bars) and centre offset (line) per trial; aborted trials hatched.",
                fig.trials_figure(
                    [r.label for r in t2.rows],
                    [r.precision for r in t2.rows],
                    [r.center_offset_cm for r in t2.rows],
                    [r.status for r in t2.rows],
                ),
                "trial",
                "trials",
                "Across trials",
            )
        )
    return out


def build_report(
    paths: list[Path],
    samples: int = 2,
    render: Renderer = render_fit,
    progress: Callable[[str], None] | None = None,
) -> Report:
    """Collect, compute and draw (nothing is written; see :func:`write_report`)."""
    say = progress or (lambda msg: log.info(msg))
    say("collecting inputs")
    inputs = collect(paths)
    if not inputs.trials and not inputs.sessions:
        reasons = "; ".join(f"{s.path}: {s.reason}" for s in inputs.skipped[:5])
        msg = f"nothing to report: no trial folders or capture sessions found ({reasons})"
        raise FormatError(msg)
    say(f"scoring fits of {len(inputs.sessions)} session(s)")
    t1 = table_one(inputs, render)
    t2 = table_two(inputs.trials)
    rep = Report(
        inputs, t1, t2, created=_dt.datetime.now().astimezone().isoformat(timespec="seconds")
    )
    by_label = {s.label: s for s in inputs.sessions}
    say("drawing figures")
    for sess, fid in sample_frames(t1.scores, samples):
        rep.figures.extend(frame_figures(by_label[sess], fid, t1.models, inputs, render))
    rep.figures.extend(trial_figures(inputs, t2))
    return rep


# --- writing ------------------------------------------------------------------------------


def _csv(rows: list[list[Any]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    for r in rows:
        w.writerow(["" if v is None else (f"{v:.6g}" if isinstance(v, float) else v) for v in r])
    return buf.getvalue()


def table1_rows(t1: TableOne) -> list[list[Any]]:
    rows: list[list[Any]] = [["model", "wind", "frames", "failed", "precision", "iou"]]
    for m in t1.models:
        for g in t1.groups:
            c = t1.cell(m, g)
            rows.append([m, g, c.n, c.n_failed, c.precision, c.iou])
    return rows


def table2_rows(t2: TableTwo) -> list[list[Any]]:
    rows: list[list[Any]] = [["trial", "precision", "center_offset_cm", "status", "reason", "path"]]
    for r in t2.rows:
        rows.append([r.label, r.precision, r.center_offset_cm, r.status, r.reason, r.path])
    rows.append(["avg", t2.avg_precision, t2.avg_center_offset_cm, f"{t2.n_ok} ok", "", ""])
    return rows


def frames_rows(t1: TableOne) -> list[list[Any]]:
    cams = sorted({v.cam for s in t1.scores for v in s.views})
    head = ["session", "trial", "frame", "wind", "model", "precision", "iou"]
    for c in cams:
        head += [f"{c}_precision", f"{c}_iou", f"{c}_observed_px", f"{c}_rendered_px"]
    head += ["own_precision", "own_iou"]
    rows: list[list[Any]] = [head]
    for s in t1.scores:
        v = {x.cam: x for x in s.views}
        row: list[Any] = [s.session, s.trial, s.frame_id, s.wind, s.model, s.precision, s.iou]
        for c in cams:
            x = v.get(c)
            row += [x.precision, x.iou, x.observed_px, x.rendered_px] if x else [None] * 4
        row += [s.own_precision, s.own_iou]
        rows.append(row)
    for f in t1.failures:
        rows.append([f.session, None, f.frame_id, f.wind, f.model, None, None])
    return rows


def report_json(rep: Report) -> dict[str, Any]:
    t1, t2 = rep.table1, rep.table2
    return {
        "format": REPORT_MARKER,
        "flamectl": __version__,
        "created": rep.created,
        "table1": {
            "models": t1.models,
            "groups": t1.groups,
            "cells": [
                {"model": m, "wind": g, **vars(t1.cell(m, g))} for m in t1.models for g in t1.groups
            ],
            "n_unlabelled_frames": t1.n_unlabelled,
            "method": "re-rendered tube silhouettes vs thresholded images; mean over views, "
            "then over frames; failed fits not in the means",
        },
        "table2": {
            "rows": [vars(r) for r in t2.rows],
            "avg_precision": t2.avg_precision,
            "avg_center_offset_cm": t2.avg_center_offset_cm,
            "n_ok": t2.n_ok,
            "n_excluded": t2.n_excluded,
        },
        "frames": [
            {
                "session": s.session,
                "trial": s.trial,
                "frame": s.frame_id,
                "wind": s.wind,
                "model": s.model,
                "precision": s.precision,
                "iou": s.iou,
                "views": [vars(v) for v in s.views],
                "own_precision": s.own_precision,
                "own_iou": s.own_iou,
            }
            for s in t1.scores
        ],
        "failures": [vars(f) for f in t1.failures],
        "figures": [
            {"file": f"figures/{f.name}", "caption": f.caption, "group": f.group}
            for f in rep.figures
        ],
        "skipped": [vars(s) for s in rep.skipped],
        "inputs": {
            "trials": [str(t.path) for t in rep.inputs.trials],
            "sessions": [str(s.path) for s in rep.inputs.sessions],
        },
    }


def _write(path: Path, data: bytes | str) -> None:
    """Atomic write, then the usual read-for-all mode (a report is meant to be shared)."""
    atomic_write_bytes(path, data.encode("utf-8") if isinstance(data, str) else data)
    with contextlib.suppress(OSError):
        os.chmod(path, 0o644)


def write_report(rep: Report, out: Path, fmt: str = "both") -> list[Path]:
    """Write every output into ``out``; returns the files written (page(s) first)."""
    if fmt not in FORMATS:
        msg = f"--format: expected one of {', '.join(FORMATS)}, got {fmt!r}"
        raise FormatError(msg)
    out = Path(out)
    figdir = out / "figures"
    if is_report_dir(out):  # an earlier report here: drop its figures that this one does not have
        names = {f.name for f in rep.figures}
        for old in figdir.glob("*.png"):
            if old.name not in names:
                old.unlink(missing_ok=True)
    figdir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    if fmt in ("html", "both"):
        p = out / "report.html"
        _write(p, render_html(rep))
        written.append(p)
    if fmt in ("md", "both"):
        p = out / "report.md"
        _write(p, render_markdown(rep, "figures"))
        written.append(p)
    for f in rep.figures:
        _write(figdir / f.name, f.png)
        written.append(figdir / f.name)
    for name, rows in (
        ("table1.csv", table1_rows(rep.table1)),
        ("table2.csv", table2_rows(rep.table2)),
        ("frames.csv", frames_rows(rep.table1)),
    ):
        _write(out / name, _csv(rows))
        written.append(out / name)
    _write(out / "report.json", json.dumps(to_jsonable(report_json(rep)), indent=1) + "\n")
    written.append(out / "report.json")
    rep.out = out
    rep.written = written
    return written


__all__ = ["FORMATS", "OVERALL", "Report", "build_report", "write_report"]
