"""The report's figures (matplotlib, Agg backend; PNG bytes).

- :func:`overlay_figure` — Fig. 5 (a, b): a frame's thermal views with the arc model's re-projected
  silhouette filled red, the thresholded region white and the straight-line model's outline blue
  (other models: outlines in other colours).
- :func:`flame3d_figure` — Fig. 5 (c, d): the reconstructed tube of a fit in {H}.
- :func:`width_figure` — Fig. 4 (c): the width function w(l) with its GP band and the surface-point
  measurements.
- :func:`closeup_figure` — Fig. 7: a trial's RGB close-up, the weed box green, the re-projected
  post-flame hot spot red.
- :func:`trials_figure` — centre offset and precision across trials.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from numpy.typing import NDArray

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]

DPI = 120
UPSCALE = 4  # thermal pixels are drawn 4×4 so that outlines are crisp
RED = (0.86, 0.12, 0.10)
BLUE = (0.10, 0.35, 1.00)
GREEN = (0.10, 0.85, 0.20)
_OTHER = [(1.0, 0.85, 0.0), (0.0, 0.9, 0.9), (0.9, 0.3, 0.9), (1.0, 0.55, 0.0)]


@dataclass(frozen=True)
class FigureFile:
    """A rendered figure: file ``name`` (``*.png``), caption, PNG bytes, its group (``flame`` or
    ``trial``) and ``key`` (figures of one frame or trial share it; ``heading`` names it)."""

    name: str
    caption: str
    png: bytes
    group: str
    key: str = ""
    heading: str = ""


def to_png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight", facecolor="white")
    plt.close(fig)
    return buf.getvalue()


# --- Fig. 5: overlays ---------------------------------------------------------------------


def _stretch(temp_K: NDArray[np.floating], threshold_K: float) -> Array:
    """Thermal image → grey in [0, 0.55] (ambient range stretched, above-threshold saturated)."""
    t = np.asarray(temp_K, dtype=np.float64)
    cold = t[t <= threshold_K]
    lo = float(np.percentile(cold, 1)) if cold.size else float(t.min())
    hi = float(threshold_K)
    if hi - lo < 1e-6:
        lo = hi - 1.0
    return np.clip((t - lo) / (hi - lo), 0.0, 1.0) * 0.55


def _up(a: NDArray[np.generic]) -> NDArray[np.generic]:
    return np.repeat(np.repeat(a, UPSCALE, axis=0), UPSCALE, axis=1)


def overlay_image(
    temp_K: NDArray[np.floating],
    threshold_K: float,
    filled: Mask | None,
    outlines: Sequence[tuple[Mask, tuple[float, float, float]]] = (),
) -> NDArray[np.uint8]:
    """RGB uint8 (UPSCALE·H, UPSCALE·W, 3): grey thermal, white threshold, red fill, outlines."""
    grey = _up(_stretch(temp_K, threshold_K))
    rgb = np.repeat(grey[..., None], 3, axis=2)
    observed = _up(np.asarray(temp_K) > threshold_K)
    rgb[observed] = 1.0
    if filled is not None:
        f = _up(filled)
        rgb[f] = 0.35 * rgb[f] + 0.65 * np.asarray(RED)
    img = np.ascontiguousarray((rgb * 255).round().astype(np.uint8))
    for mask, colour in outlines:
        m = _up(mask).astype(np.uint8)
        contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        bgr = tuple(int(255 * c) for c in colour)
        cv2.drawContours(img, contours, -1, bgr, 2)
    return img


def overlay_figure(
    title: str,
    views: Sequence[tuple[str, NDArray[np.floating], dict[str, Mask]]],
    threshold_K: float,
    fill_model: str | None,
) -> bytes:
    """One panel per view: ``(camera name, temperatures, {model: rendered mask})``.

    ``fill_model`` (the arc, normally) is filled red; ``line`` is outlined blue, others in yellow,
    cyan, ….
    """
    n = len(views)
    fig, axes = plt.subplots(1, n, figsize=(3.3 * n, 2.9), squeeze=False)
    legend: list[Patch] = [Patch(facecolor="white", edgecolor="0.3", label="thresholded")]
    colours: dict[str, tuple[float, float, float]] = {}
    others = iter(_OTHER * 4)
    for _, _, masks in views:
        for m in masks:
            if m != fill_model and m not in colours:
                colours[m] = BLUE if m == "line" else next(others)
    if fill_model is not None:
        legend.append(Patch(facecolor=RED, label=f"{fill_model} (re-projected)"))
    for m, c in colours.items():
        legend.append(Patch(facecolor="none", edgecolor=c, linewidth=2, label=f"{m} (outline)"))
    for ax, (cam, temp, masks) in zip(axes[0], views, strict=True):
        filled = masks.get(fill_model) if fill_model else None
        outl = [(masks[m], colours[m]) for m in masks if m in colours]
        ax.imshow(overlay_image(temp, threshold_K, filled, outl), interpolation="none")
        ax.set_title(cam, fontsize=9)
        ax.set_axis_off()
    fig.suptitle(title, fontsize=10)
    fig.legend(handles=legend, loc="lower center", ncol=len(legend), fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    return to_png(fig)


# --- Fig. 5: 3D flame ---------------------------------------------------------------------


def tube_mesh(center: Array, radius: Array, n_phi: int = 24) -> tuple[Array, Array, Array]:
    """Surface grid (X, Y, Z each (N, n_phi+1)) of circles of ``radius`` around the polyline."""
    c = np.asarray(center, dtype=np.float64)
    r = np.asarray(radius, dtype=np.float64)
    t = np.gradient(c, axis=0)
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
    # a rotation-minimising frame along the curve, started from the X axis of {H}
    e1 = np.zeros_like(c)
    ref = np.array([1.0, 0.0, 0.0]) if abs(t[0, 0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    prev = ref - (ref @ t[0]) * t[0]
    for i in range(c.shape[0]):
        v = prev - (prev @ t[i]) * t[i]
        prev = v / max(float(np.linalg.norm(v)), 1e-12)
        e1[i] = prev
    e2 = np.cross(t, e1)
    phi = np.linspace(0.0, 2 * np.pi, n_phi + 1)
    P = (
        c[:, None, :]
        + r[:, None, None] * np.cos(phi)[None, :, None] * e1[:, None, :]
        + r[:, None, None] * np.sin(phi)[None, :, None] * e2[:, None, :]
    )
    return P[..., 0], P[..., 1], P[..., 2]


def flame3d_figure(
    title: str,
    tubes: dict[str, tuple[Array, Array]],
    main_model: str | None,
    gravity_nozzle: Array | None = None,
) -> bytes:
    """The tube of ``main_model`` as a surface (red), others as wireframes, in {H} (cm)."""
    fig = plt.figure(figsize=(3.6, 3.6))
    ax = fig.add_subplot(111, projection="3d")
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    others = iter([BLUE, *_OTHER])
    handles: list[Patch] = []
    for m, (center, radius) in tubes.items():
        X, Y, Z = (100 * a for a in tube_mesh(center, radius))
        if m == main_model:
            ax.plot_surface(X, Y, Z, color=RED, alpha=0.75, linewidth=0, shade=True)
            ax.plot(*(100 * np.asarray(center)).T, color="k", lw=1, ls="--")
            handles.insert(0, Patch(facecolor=RED, label=m))
        else:
            col = BLUE if m == "line" else next(others)
            ax.plot_wireframe(X, Y, Z, color=col, linewidth=0.4, rstride=3, cstride=4)
            handles.append(Patch(facecolor="none", edgecolor=col, label=m))
        pts = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
        lo = np.minimum(lo, pts.min(axis=0))
        hi = np.maximum(hi, pts.max(axis=0))
    lo = np.minimum(lo, 0.0)
    hi = np.maximum(hi, 0.0)
    span = float(np.max(hi - lo)) or 1.0
    mid = (hi + lo) / 2
    L = 0.15 * span
    for k, axis_col in enumerate(("r", "g", "b")):
        d = np.zeros(3)
        d[k] = L
        ax.plot([0, d[0]], [0, d[1]], [0, d[2]], color=axis_col, lw=1.5)
    if gravity_nozzle is not None:
        g = np.asarray(gravity_nozzle, dtype=np.float64) * 0.3 * span
        ax.quiver(*mid, *g, color="0.3", lw=1)
        ax.text(*(mid + g), "g", color="0.3", fontsize=8)
    for k, setter in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
        setter(mid[k] - span / 2, mid[k] + span / 2)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("X_H (cm)", fontsize=7)
    ax.set_ylabel("Y_H (cm)", fontsize=7)
    ax.set_zlabel("Z_H (cm)", fontsize=7)
    ax.tick_params(labelsize=6)
    ax.view_init(elev=20, azim=-60)
    ax.set_title(title, fontsize=9)
    ax.legend(handles=handles, fontsize=7, loc="upper left", frameon=False)
    return to_png(fig)


# --- Fig. 4c: width function --------------------------------------------------------------


@dataclass(frozen=True)
class WidthData:
    """w(l) of one fit: ``l_m`` (M,) arc length (m), ``mean`` (M,) radius (m), optional band
    ``lo``/``hi`` (M,), surface-point measurements ``points_l``/``points_w`` (K,), and where the
    band came from (``source``); ``gp_mean`` (M,) when the band is a GP re-fitted here."""

    l_m: Array
    mean: Array
    lo: Array | None = None
    hi: Array | None = None
    points_l: Array | None = None
    points_w: Array | None = None
    source: str = ""
    gp_mean: Array | None = None


def width_figure(title: str, data: WidthData) -> bytes:
    fig, ax = plt.subplots(figsize=(4.2, 2.8))
    if data.lo is not None and data.hi is not None:
        ax.fill_between(
            100 * data.l_m, 100 * data.lo, 100 * data.hi, color=RED, alpha=0.2, label="GP ±2σ"
        )
    if data.gp_mean is not None:
        ax.plot(100 * data.l_m, 100 * data.gp_mean, color=RED, lw=1, ls="--", label="GP mean")
    if data.points_l is not None and data.points_w is not None and data.points_l.size:
        ax.plot(100 * data.points_l, 100 * data.points_w, "k.", ms=3, label="surface points")
    ax.plot(100 * data.l_m, 100 * data.mean, color=RED, lw=2, label="w(l)")
    ax.set_xlabel("arc length l (cm)")
    ax.set_ylabel("width w (cm)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    ax.set_title(title, fontsize=8)
    fig.tight_layout()
    return to_png(fig)


# --- Fig. 7: trial close-ups --------------------------------------------------------------


def closeup_image(
    bgr: NDArray[np.uint8],
    weed_bbox: Sequence[float] | None,
    hotspot: Mask | None,
    hotspot_center: Sequence[float] | None,
) -> NDArray[np.uint8]:
    """RGB uint8: the close-up, the hot spot red (blended), the weed box green."""
    rgb = np.ascontiguousarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    if hotspot is not None and hotspot.shape == rgb.shape[:2]:
        red = np.array([int(255 * c) for c in RED], dtype=np.float64)
        rgb[hotspot] = (0.3 * rgb[hotspot] + 0.7 * red).astype(np.uint8)
        contours, _ = cv2.findContours(
            hotspot.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE
        )
        cv2.drawContours(rgb, contours, -1, tuple(int(v) for v in red), 1)
    th = max(1, round(max(rgb.shape[:2]) / 240))
    if hotspot_center is not None:
        u, v = (round(float(x)) for x in hotspot_center[:2])
        cv2.drawMarker(
            rgb,
            (u, v),
            tuple(int(255 * c) for c in RED),
            cv2.MARKER_CROSS,
            8 * th,
            th,
        )
    if weed_bbox is not None:  # pixel-edge coordinates: the box covers columns u0 .. u1 - 1
        u0, v0, u1, v1 = (round(float(x)) for x in weed_bbox[:4])
        colour = tuple(int(255 * c) for c in GREEN)
        cv2.rectangle(rgb, (u0, v0), (max(u1 - 1, u0), max(v1 - 1, v0)), colour, th + 1)
    return np.asarray(rgb, dtype=np.uint8)


def closeup_figure(title: str, rgb: NDArray[np.uint8], note: str = "") -> bytes:
    h, w = rgb.shape[:2]
    fig, ax = plt.subplots(figsize=(3.6, 3.6 * h / max(w, 1) + 0.4))
    ax.imshow(rgb)
    ax.set_axis_off()
    ax.set_title(title + (f"\n{note}" if note else ""), fontsize=8)
    fig.legend(
        handles=[
            Patch(facecolor="none", edgecolor=GREEN, linewidth=2, label="weed box"),
            Patch(facecolor=RED, label="hot spot"),
        ],
        loc="lower center",
        ncol=2,
        fontsize=7,
        frameon=False,
    )
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    return to_png(fig)


def trials_figure(
    labels: Sequence[str],
    precision: Sequence[float | None],
    offset_cm: Sequence[float | None],
    status: Sequence[str],
) -> bytes:
    """Bars: precision (%) per trial; line: centre offset (cm). Aborted trials are marked."""
    x = np.arange(len(labels))
    fig, ax = plt.subplots(figsize=(max(4.0, 0.6 * len(labels) + 2), 3.0))
    p = np.array([np.nan if v is None else 100 * v for v in precision])
    o = np.array([np.nan if v is None else v for v in offset_cm])
    ok = np.array([s == "ok" for s in status])
    ax.bar(x[ok], np.nan_to_num(p[ok]), color=(0.3, 0.55, 0.85), label="precision (%)")
    if np.any(~ok):  # aborted: a hatched placeholder, no number
        ax.bar(x[~ok], 100.0, color="none", edgecolor="0.6", hatch="//", label="aborted")
        for xi in x[~ok]:
            ax.text(xi, 50, "aborted", rotation=90, ha="center", va="center", fontsize=7)
    ax.set_ylim(0, 105)
    ax.set_ylabel("precision (%)")
    ax.set_xticks(x, [str(v) for v in labels], fontsize=7)
    ax.set_xlabel("trial")
    ax2 = ax.twinx()
    ax2.plot(x, o, "o-", color=RED, label="centre offset (cm)")
    finite = o[np.isfinite(o)]
    ax2.set_ylim(0, max(1.0, float(finite.max()) * 1.2) if finite.size else 1.0)
    ax2.set_ylabel("centre offset (cm)", color=RED)
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="lower left")
    ax.set_title("Flaming trials: precision and centre offset", fontsize=9)
    fig.tight_layout()
    return to_png(fig)
