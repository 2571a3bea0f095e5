"""Ground truth of simulated flame sessions (``flamectl-capture-gt/1``, e.g. flame-sample-gt/).

``gt.jsonl`` has one line per frame; ``vox/<id>.npz`` holds the voxel grid ``occ`` (np.packbits of
a C-order bool array of ``shape``, axes X_H, Y_H, Z_H), ``origin`` (centre of voxel [0,0,0] in {H}),
``voxel`` (edge, m), ``centerline`` (N, 3), ``centerline_s`` (N,), ``tip`` (3,), ``T3_K``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flamectl.errors import FormatError
from flamectl.io.atomic import read_jsonl


@dataclass(frozen=True, eq=False)
class FlameTruth:
    """One frame's ground truth (all in the nozzle frame {H}, metres)."""

    id: str
    occ: NDArray[np.bool_]
    origin: NDArray[np.float64]
    voxel: float
    centerline: NDArray[np.float64]
    tip: NDArray[np.float64]
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def wind(self) -> str | None:
        w = self.meta.get("wind")
        return str(w) if w is not None else None


def read_truth_index(gt_dir: Path | str) -> dict[str, dict[str, Any]]:
    """``gt.jsonl`` as ``{frame id: record}``."""
    p = Path(gt_dir) / "gt.jsonl"
    if not p.is_file():
        msg = f"{p}: not found"
        raise FormatError(msg)
    return {str(r["id"]): r for r in read_jsonl(p) if "id" in r}


def read_truth(gt_dir: Path | str, frame_id: str, meta: dict[str, Any] | None = None) -> FlameTruth:
    """The ground truth of one frame (its npz and, if given, its gt.jsonl record)."""
    gt_dir = Path(gt_dir)
    rel = (meta or {}).get("vox", f"vox/{frame_id}.npz")
    p = gt_dir / str(rel)
    try:
        with np.load(p) as z:
            shape = tuple(int(v) for v in z["shape"])
            occ = np.unpackbits(z["occ"])[: int(np.prod(shape))].reshape(shape).astype(bool)
            return FlameTruth(
                frame_id,
                occ,
                np.asarray(z["origin"], dtype=np.float64),
                float(z["voxel"]),
                np.asarray(z["centerline"], dtype=np.float64),
                np.asarray(z["tip"], dtype=np.float64),
                dict(meta or {}),
            )
    except (OSError, KeyError, ValueError) as err:
        msg = f"{p}: not a readable ground-truth voxel file ({err})"
        raise FormatError(msg) from err
