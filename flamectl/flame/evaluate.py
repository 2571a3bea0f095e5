"""3-D evaluation of a fitted flame against a voxel ground truth (pure: arrays in, numbers out).

The flame-sample-gt convention: ``occ`` is a bool grid (axes X_H, Y_H, Z_H) whose voxel
(i, j, k) is centred at ``origin + voxel·(i, j, k)`` in {H}. The fit's tube is voxelised on the same
lattice (a voxel is in if its centre is); voxels of the tube outside the grid count against it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.flame.tube import Tube

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Eval3D:
    """3-D scores of one fit: ``iou`` (voxels), ``tip_error_m``, and the voxel counts."""

    iou: float
    tip_error_m: float
    n_fit: int
    n_gt: int
    n_inter: int


def voxel_iou(
    tube: Tube, occ: NDArray[np.bool_], origin: ArrayLike, voxel: float
) -> tuple[float, int, int]:
    """IoU of ``tube`` voxelised on the lattice of ``occ`` with ``occ``: (iou, n_fit, n_inter).

    Tube voxels beyond the grid are counted (estimated from the tube's volume outside the grid
    by voxelising an enlarged lattice), so a tube that runs far past the truth is penalised.
    """
    o = np.asarray(origin, dtype=np.float64).reshape(3)
    shape = np.asarray(occ.shape)
    lo, hi = tube.bounds()
    # lattice covering both the grid and the tube
    i0 = np.minimum(np.floor((lo - o) / voxel).astype(int), 0)
    i1 = np.maximum(np.ceil((hi - o) / voxel).astype(int) + 1, shape)
    big_shape = tuple(int(v) for v in (i1 - i0))
    fit = tube.voxelize(o + i0 * voxel, voxel, (big_shape[0], big_shape[1], big_shape[2]))
    n_fit = int(fit.sum())
    sl = tuple(slice(-int(i0[k]), -int(i0[k]) + int(shape[k])) for k in range(3))
    inter = int(np.count_nonzero(fit[sl] & occ))
    n_gt = int(occ.sum())
    union = n_fit + n_gt - inter
    return (inter / union if union else 0.0), n_fit, inter


def evaluate_3d(
    tube: Tube,
    tip: ArrayLike,
    occ: NDArray[np.bool_],
    origin: ArrayLike,
    voxel: float,
    gt_tip: ArrayLike,
) -> Eval3D:
    """3-D IoU and tip error (distance between ``tip`` and ``gt_tip``, both (3,) in {H})."""
    iou, n_fit, inter = voxel_iou(tube, occ, origin, voxel)
    err = float(
        np.linalg.norm(np.asarray(tip, dtype=np.float64) - np.asarray(gt_tip, dtype=np.float64))
    )
    return Eval3D(iou, err, n_fit, int(occ.sum()), inter)
