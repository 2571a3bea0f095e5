"""The width function w(l) of a fit, for Fig. 4c: the curve, its GP band, the surface points.

- The curve is the fit's own ``radius`` along its centre polyline (l = arc length from the nozzle).
- The surface points are re-computed from the session with the flame library: each view's observed
  silhouette and boundary rays (:func:`flamectl.flame.silhouette.observe`), the two-view and
  single-view surface points on the fit's centre polyline, and their widths
  (:func:`flamectl.flame.surface.width_samples`), with the library's default fit parameters. A fit
  record's own ``surface_points`` (``[[l, w], ...]``), if any, are used instead.
- The band is the record's ``radius_lo``/``radius_hi`` (the fit's GP envelope) when it has them;
  otherwise the thin-plate GP (:class:`flamectl.flame.width.ThinPlateGP`) fitted to the surface
  points gives mean ± 2σ.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from flamectl.errors import FlamectlError
from flamectl.io.capture import Frame
from flamectl.report.collect import SessionInput
from flamectl.report.figures import WidthData

Array = NDArray[np.float64]

GP_SIGMA = 2.0


def arc_length(center: Array) -> Array:
    """Cumulative polyline length (N,) from ``center[0]`` (m)."""
    seg = np.linalg.norm(np.diff(center, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def _arr(v: Any, n: int | None = None) -> Array | None:
    if v is None:
        return None
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    if n is not None and a.shape != (n,):
        return None
    return a if np.all(np.isfinite(a)) else None


def surface_widths(si: SessionInput, frame: Frame, center: Array) -> tuple[Array, Array] | None:
    """Surface-point widths on the polyline ``center``: (l (K,), w (K,)) metres, or None."""
    from flamectl.flame.params import FitParams
    from flamectl.flame.silhouette import observe
    from flamectl.flame.surface import Polyline, width_samples

    params = FitParams()
    cams = [c for c in frame.images if c in si.session.cameras and c in frame.T_cam_nozzle][:2]
    views = [
        observe(
            frame.load_image(c),
            si.session.cameras[c],
            frame.T_cam_nozzle[c],
            si.session.threshold_K,
            params,
        )
        for c in cams
    ]
    s = arc_length(center)
    L = float(s[-1])
    if L <= 0:
        return None
    u, w = width_samples(
        views,
        Polyline(center, s, L),
        params.d_m,
        float(np.radians(params.theta_deg)),
        float(np.radians(params.gamma_deg)),
        params.max_radius_m,
    )
    return u * L, w


def width_data(si: SessionInput, frame: Frame, rec: dict[str, Any]) -> WidthData:
    """w(l) of fit ``rec`` of ``frame`` (see the module docstring for the sources)."""
    center = np.asarray(rec["center"], dtype=np.float64)
    radius = np.asarray(rec["radius"], dtype=np.float64)
    n = radius.size
    l_m = arc_length(center)
    L = float(l_m[-1])
    notes: list[str] = []
    pl: Array | None = None
    pw: Array | None = None
    pts = _arr(rec.get("surface_points"))
    if pts is not None and pts.ndim == 2 and pts.shape[1] == 2:
        pl, pw = pts[:, 0], pts[:, 1]
        notes.append("surface points from the fit record")
    else:
        try:
            got = surface_widths(si, frame, center)
        except (FlamectlError, ValueError, IndexError) as err:
            got = None
            notes.append(f"surface points not re-computable ({err})")
        if got is not None:
            pl, pw = got
            notes.append(f"{pl.size} surface points re-computed from the session")
    lo, hi = _arr(rec.get("radius_lo"), n), _arr(rec.get("radius_hi"), n)
    gp_mean = None
    if lo is not None and hi is not None:
        notes.insert(0, "band: the fit record's radius_lo/radius_hi")
    elif pl is not None and pw is not None and pl.size >= 3 and L > 0:
        from flamectl.flame.params import FitParams
        from flamectl.flame.width import ThinPlateGP

        p = FitParams()
        gp = ThinPlateGP(p.gp_signal_std_m, p.gp_noise_std_m, p.gp_support).fit(pl / L, pw)
        u = l_m / L
        gp_mean = gp.mean(u)
        sd = np.sqrt(gp.var(u))
        lo, hi = np.maximum(gp_mean - GP_SIGMA * sd, 0.0), gp_mean + GP_SIGMA * sd
        notes.insert(0, "band: thin-plate GP re-fitted to the surface points (mean dashed)")
    else:
        notes.insert(0, "no GP band available")
    return WidthData(l_m, radius, lo, hi, pl, pw, "; ".join(notes), gp_mean)
