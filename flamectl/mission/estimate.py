"""Online flame estimation: thermal pairs with their poses → flame fits → one flame to aim with.

While the torch burns (under the safety controller) every pair of thermal frames is recorded
with the nozzle's pose in each camera (``T_cam_nozzle`` from the calibration chain) and gravity in
{H}; the pairs are fitted (the flame-fit library, :func:`flamectl.flame.fit.fit_frame`) *after*
the gas is closed, so the supervision ticks never wait for a fit. The flame used for aiming is the
point-wise median of the successful fits' tubes (robust to a gust in one frame).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flamectl.errors import FitError, GeometryError
from flamectl.flame.fit import fit_frame
from flamectl.flame.params import FitParams
from flamectl.flame.tube import Tube
from flamectl.geometry.camera import PinholeCamera
from flamectl.mission.aim import mean_tube

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class ThermalPair:
    """One synchronised pair: Kelvin images, ``T_cam_nozzle`` per camera, gravity in {H}, time."""

    images_K: dict[str, NDArray[np.float32]]
    T_cam_nozzle: dict[str, Array]
    gravity_nozzle: Array
    t: float
    frame_id: str = ""


@dataclass
class PairFits:
    """The fits of one estimation stage and their robust combination."""

    model: str
    tubes: list[Tube] = field(default_factory=list)
    records: list[dict[str, Any]] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return bool(self.tubes)

    def tube(self) -> Tube:
        """The median flame of the successful fits (FitError if there is none)."""
        if not self.tubes:
            msg = f"no thermal pair could be fitted ({'; '.join(self.errors[:3]) or 'no pairs'})"
            raise FitError(msg)
        return mean_tube(self.tubes)

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "model": self.model,
            "n_ok": len(self.tubes),
            "n_failed": len(self.errors),
        }
        if self.tubes:
            t = self.tube()
            out["tip_nozzle"] = [round(float(v), 4) for v in t.center[-1]]
            out["length_m"] = round(t.length_m, 4)
            out["max_radius_m"] = round(float(np.max(t.radius)), 4)
            ious = [
                float(np.mean([s["iou"] for s in r.get("score", {}).values()]))
                for r in self.records
                if "score" in r and r.get("score")
            ]
            if ious:
                out["mean_iou"] = round(float(np.mean(ious)), 4)
        return out


def fit_pairs(
    pairs: list[ThermalPair],
    cameras: Mapping[str, PinholeCamera],
    threshold_K: float,
    model: str,
    params: FitParams | None = None,
    on_record: Callable[[dict[str, Any]], None] | None = None,
    order: tuple[str, str] = ("cam0", "cam1"),
) -> PairFits:
    """Fit every pair; ``on_record`` gets each fits.jsonl record (errors included) as it is made."""
    est = PairFits(model)
    for pair in pairs:
        images = {n: pair.images_K[n] for n in order if n in pair.images_K}
        try:
            res = fit_frame(images, cameras, pair.T_cam_nozzle, threshold_K, params, model)
        except (FitError, GeometryError, ValueError) as err:
            rec: dict[str, Any] = {"id": pair.frame_id, "model": model, "error": str(err)}
            est.errors.append(str(err))
        else:
            rec = res.record(pair.frame_id)
            est.tubes.append(res.model.tube)
        est.records.append(rec)
        if on_record is not None:
            on_record(rec)
    return est
