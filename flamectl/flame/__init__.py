"""The flame model and its online estimation (pure: numpy/scipy/OpenCV, no I/O).

- :class:`FlameModel` — centre curve + width function (+ variance) as the spec's tube: signed
  distance, containment, tip, silhouette in any camera, footprint on a plane, fit record.
- :func:`fit_frame` — the paper's pipeline (silhouettes → X_M → surface points → GP widths →
  joint IoU refinement), :class:`FitParams` its parameters.
- :func:`model_from_fit_record` — a FlameModel back from a fits.jsonl record.
- Pluggable parts: curve families (:data:`CURVES`), width models (:class:`WidthModel`),
  objectives (:data:`OBJECTIVES`).
"""

from flamectl.flame.curves import CURVES, ArcCurve, CenterCurve, CurveFamily, LineCurve
from flamectl.flame.evaluate import Eval3D, evaluate_3d, voxel_iou
from flamectl.flame.fit import FitResult, fit_frame, fit_views
from flamectl.flame.footprint import Footprint, footprint_on_plane
from flamectl.flame.model import FlameModel, model_from_fit_record
from flamectl.flame.objective import OBJECTIVES, Objective, precision_iou
from flamectl.flame.outline import render_silhouette
from flamectl.flame.params import FitParams
from flamectl.flame.silhouette import ViewObservation, observe
from flamectl.flame.tube import Tube
from flamectl.flame.width import GPWidth, ThinPlateGP, WidthFunction, WidthModel

__all__ = [
    "CURVES",
    "OBJECTIVES",
    "ArcCurve",
    "CenterCurve",
    "CurveFamily",
    "Eval3D",
    "FitParams",
    "FitResult",
    "FlameModel",
    "Footprint",
    "GPWidth",
    "LineCurve",
    "Objective",
    "ThinPlateGP",
    "Tube",
    "ViewObservation",
    "WidthFunction",
    "WidthModel",
    "evaluate_3d",
    "fit_frame",
    "fit_views",
    "footprint_on_plane",
    "model_from_fit_record",
    "observe",
    "precision_iou",
    "render_silhouette",
    "voxel_iou",
]
