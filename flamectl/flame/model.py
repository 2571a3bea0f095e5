"""The fitted flame: centre curve + width function (+ its variance), and the spec's fit record.

:class:`FlameModel` is what the mission and the report use. It is a :class:`Tube` (the spec's
polyline tube, which is what ``fits.jsonl`` stores and what every evaluation uses) plus, when it
came from a fit, the curve and the width function it was sampled from. :func:`model_from_fit_record`
builds one back from a record.

This is the *estimator's* flame model (circular-arc or straight centre curve, circular sections of a
GP width). The simulator's flame (:mod:`flamectl.hardware.sim.flame`: a buoyant, wind-bent jet of
Gaussian blobs with elliptical sections) is a separate model on purpose and shares no code with
this one: a simulator that made the estimator's assumptions would hide their errors.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.errors import FormatError, GeometryError
from flamectl.flame.curves import CenterCurve
from flamectl.flame.footprint import Footprint, footprint_on_plane
from flamectl.flame.tube import Mask, Tube
from flamectl.flame.width import WidthFunction
from flamectl.geometry.camera import PinholeCamera

Array = NDArray[np.float64]

ENVELOPE_SIGMA = 2.0
TIP_RADIUS_M = 0.002
"""Radius of the tube's cap ball (:meth:`FlameModel.from_curve`): the flame's tip."""


@dataclass(frozen=True, eq=False)
class FlameModel:
    """A flame volume in the nozzle frame {H}.

    Attributes
    ----------
    tube : Tube
        The polyline tube (``center`` (N, 3) in {H}, ``radius`` (N,)), metres.
    model : str
        Model name (``arc``, ``line``, ``record`` ...).
    curve : CenterCurve or None
        The centre curve it was sampled from (None when built from a record).
    width : WidthFunction or None
        The width function w(u), u = arc-length fraction (None when built from a record).
    radius_lo, radius_hi : ndarray (N,) or None
        Envelope of the radius at ∓ ``ENVELOPE_SIGMA`` GP standard deviations.
    params : dict
        The spec's model-specific record keys (``midpoint``, ``alpha``, ``beta``, ``r``).
    """

    tube: Tube
    model: str = "record"
    curve: CenterCurve | None = None
    width: WidthFunction | None = None
    radius_lo: Array | None = None
    radius_hi: Array | None = None
    params: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_curve(
        cls,
        curve: CenterCurve,
        width: WidthFunction,
        n_samples: int = 24,
        model: str = "arc",
        min_radius_m: float = 0.0,
        cap: bool = False,
    ) -> FlameModel:
        """Sample ``curve`` and ``width`` at ``n_samples`` equal arc-length steps; with ``cap``,
        at ``n_samples - 1`` and close the tube with a cap point: its last centre point is then
        (within :data:`TIP_RADIUS_M`) where the volume ends, the flame's tip in the spec's sense."""
        u = np.linspace(0.0, 1.0, max(n_samples - 1, 2) if cap else n_samples)
        center = curve.points(u * curve.length)
        mean = np.maximum(width.mean(u), min_radius_m)
        sd = np.sqrt(width.var(u))
        lo = np.maximum(mean - ENVELOPE_SIGMA * sd, 0.0)
        hi = mean + ENVELOPE_SIGMA * sd
        # the cap: a ball of the tip's radius inside the last one and tangent to it at the
        # volume's end, so the volume (and every silhouette) is unchanged but its centre line
        # now reaches where the flame ends instead of one tip radius short of it
        if not cap:
            return cls(Tube(center, mean), model, curve, width, lo, hi, curve.record_params())
        end = curve.tangents([curve.length])[0]
        r_cap = max(min(TIP_RADIUS_M, float(mean[-1])), 1e-6)
        center = np.vstack([center, center[-1] + (float(mean[-1]) - r_cap) * end])
        margin = float(hi[-1] - mean[-1])
        mean = np.append(mean, r_cap)
        lo = np.append(lo, min(float(lo[-1]), r_cap))
        hi = np.append(hi, r_cap + margin)
        return cls(Tube(center, mean), model, curve, width, lo, hi, curve.record_params())

    # geometry -------------------------------------------------------------------------------
    @property
    def center(self) -> Array:
        """Centre polyline (N, 3) in {H}, from the nozzle to the tip."""
        return self.tube.center

    @property
    def radius(self) -> Array:
        """Cross-section radius (N,) at each centre point (m)."""
        return self.tube.radius

    @property
    def tip(self) -> Array:
        """The end of the centre curve (3,) in {H} (where the ground truth's centre line ends)."""
        return np.asarray(self.tube.center[-1].copy(), dtype=np.float64)

    @property
    def curve_end(self) -> Array:
        """The end (3,) in {H} of the centre curve the tube was sampled from, before its cap
        (what a search started from this flame starts at); :attr:`tip` for a record."""
        if self.curve is None:
            return self.tip
        return np.asarray(self.curve.points([self.curve.length])[0], dtype=np.float64)

    @property
    def length(self) -> float:
        """Length of the centre polyline (m)."""
        return self.tube.length_m

    def sdf(self, points: ArrayLike) -> Array:
        """Signed distance F(X) (m) of points (N, 3) in {H}; ≤ 0 inside the flame."""
        return self.tube.sdf(points)

    def contains(self, points: ArrayLike) -> Mask:
        """Whether points (N, 3) in {H} are inside the flame."""
        return self.tube.contains(points)

    def silhouette(self, camera: PinholeCamera, T_cam_nozzle: ArrayLike, scale: int = 2) -> Mask:
        """The flame's silhouette (height, width) in ``camera`` at pose ``T_cam_nozzle`` (4, 4)."""
        return self.tube.silhouette(camera, T_cam_nozzle, scale)

    def envelope(self, which: str = "hi") -> Tube:
        """The tube at the GP envelope radius (``"lo"`` or ``"hi"``); the mean tube if none."""
        r = self.radius_hi if which == "hi" else self.radius_lo
        return self.tube if r is None else Tube(self.tube.center, r)

    def footprint(
        self,
        plane_point: ArrayLike,
        plane_normal: ArrayLike,
        cell_m: float = 0.005,
        extent_m: float | None = None,
    ) -> Footprint:
        """What the flame covers on a plane (e.g. the ground under a weed); see :func:`footprint_on_plane`."""
        return footprint_on_plane(self.tube, plane_point, plane_normal, cell_m, extent_m)

    # records --------------------------------------------------------------------------------
    def to_fit_record(self, digits: int = 5) -> dict[str, Any]:
        """The spec's model keys: ``model``, ``center``, ``radius`` (+ ``radius_lo``/``radius_hi``,
        ``midpoint``/``alpha``/``beta``/``r``). The caller adds ``id``, ``score`` and ``ms``."""

        def rnd(a: Array) -> list[Any]:
            return (np.round(np.asarray(a, dtype=np.float64), digits) + 0.0).tolist()  # type: ignore[no-any-return]

        rec: dict[str, Any] = {
            "model": self.model,
            "center": rnd(self.tube.center),
            "radius": rnd(self.tube.radius),
        }
        if self.radius_lo is not None and self.radius_hi is not None:
            rec["radius_lo"] = rnd(self.radius_lo)
            rec["radius_hi"] = rnd(self.radius_hi)
        for k in ("midpoint", "alpha", "beta", "r"):
            v = self.params.get(k)
            if isinstance(v, list):
                rec[k] = [round(float(x), digits) for x in v]
            elif isinstance(v, float) and np.isfinite(v):
                rec[k] = round(v, 6)
            else:
                rec[k] = None
        return rec


def model_from_fit_record(rec: Mapping[str, Any]) -> FlameModel:
    """A FlameModel from a fits.jsonl record (its ``center``/``radius`` tube, any model).

    Raises FormatError for an error record or a malformed tube.
    """
    if "error" in rec:
        msg = f"fit record {rec.get('id')!r} is an error record: {rec['error']}"
        raise FormatError(msg)
    try:
        c = np.asarray(rec["center"], dtype=np.float64)
        r = np.asarray(rec["radius"], dtype=np.float64)
        tube = Tube(c, r)
        lo = rec.get("radius_lo")
        hi = rec.get("radius_hi")
        lo_a = np.asarray(lo, dtype=np.float64) if lo is not None else None
        hi_a = np.asarray(hi, dtype=np.float64) if hi is not None else None
    except (KeyError, TypeError, ValueError, GeometryError) as err:
        msg = f"fit record {rec.get('id')!r}: bad center/radius ({err})"
        raise FormatError(msg) from err
    for a in (lo_a, hi_a):
        if a is not None and a.shape != r.shape:
            msg = f"fit record {rec.get('id')!r}: radius_lo/radius_hi must match radius"
            raise FormatError(msg)
    params = {k: rec.get(k) for k in ("midpoint", "alpha", "beta", "r") if rec.get(k) is not None}
    return FlameModel(tube, str(rec.get("model", "record")), None, None, lo_a, hi_a, params)
