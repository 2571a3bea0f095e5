"""View sets: several cameras' rasters and poses stacked into one flat index, so that a tube's
silhouette in all of them is one set of runs, and per-view sums over it are differences of one
prefix-sum table (what the fit's objectives score).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flamectl.flame import frame_jit
from flamectl.flame.raster import Mask, ViewRaster

Array = NDArray[np.float64]

# rasters (by identity) → their flat pixel index; a few camera pairs × fidelities
_PIXEL_INDEX: dict[tuple[int, ...], tuple[tuple[ViewRaster, ...], NDArray[np.int64]]] = {}
_PIXEL_INDEX_SIZE = 16


@dataclass(frozen=True, eq=False)
class _Layout:
    """The part of a ViewSet that depends on its rasters only (not the poses), shared by every
    ViewSet over the same rasters (two per frame, the same rasters every frame): never written.
    Not flagged read-only: numba types a read-only array apart, and would compile every kernel
    that takes these a second time."""

    rasters: tuple[ViewRaster, ...]
    f: Array
    c: Array
    heights: NDArray[np.int64]
    widths: NDArray[np.int64]
    block_rows: float
    block_cols: float
    stride: int
    row_base: NDArray[np.int64]
    flat_base: NDArray[np.int64]
    size: int


_LAYOUTS: dict[tuple[int, ...], _Layout] = {}


def _layout(rasters: Sequence[ViewRaster]) -> _Layout:
    """The cached :class:`_Layout` of ``rasters`` (by identity; a stale id is rebuilt)."""
    key = tuple(id(r) for r in rasters)
    hit = _LAYOUTS.get(key)
    if hit is not None and all(a is b for a, b in zip(hit.rasters, rasters, strict=True)):
        return hit
    heights = np.array([ras.size[0] for ras in rasters], dtype=np.int64)
    widths = np.array([ras.size[1] for ras in rasters], dtype=np.int64)
    stride = int(widths.max()) + 1
    row_base = np.arange(len(rasters) + 1, dtype=np.int64) * int(heights.max())
    flat_base = row_base * stride
    arrays = (
        np.stack([ras.f for ras in rasters]),
        np.stack([ras.c for ras in rasters]),
        heights,
        widths,
        row_base,
        flat_base,
    )
    hit = _Layout(
        tuple(rasters),
        arrays[0],
        arrays[1],
        heights,
        widths,
        float(heights.max()),
        float(widths.max()),
        stride,
        row_base,
        flat_base,
        int(flat_base[-1]),
    )
    _LAYOUTS[key] = hit
    while len(_LAYOUTS) > _PIXEL_INDEX_SIZE:
        _LAYOUTS.pop(next(iter(_LAYOUTS)))
    return hit


class ViewSet:
    """Several views (rasters + poses) stacked for :func:`tube_runs`.

    The views' rasters are laid out one below the other in one flat row-major index of
    ``stride`` columns (every raster's width + 1): a run of any view is a range of that index, and
    per-view sums of per-pixel weights are differences of one prefix-sum table (:meth:`table`).
    """

    def __init__(self, rasters: Sequence[ViewRaster], T_cam_nozzle: Sequence[Array]) -> None:
        self.rasters = list(rasters)
        T = np.array(T_cam_nozzle, dtype=np.float64)  # (V, 4, 4): one copy of every pose
        self.Rs = np.ascontiguousarray(T[:, :3, :3])
        self.ts = np.ascontiguousarray(T[:, :3, 3])
        lay = _layout(self.rasters)
        self.f, self.c = lay.f, lay.c  # (V, 2) each; shared, never written
        self.heights, self.widths = lay.heights, lay.widths
        # every view gets a block of the same size (padding has no pixels): scalar clipping
        self.block_rows = lay.block_rows
        self.block_cols = lay.block_cols
        self.stride = lay.stride
        self.row_base = lay.row_base
        self.flat_base = lay.flat_base  # (V + 1,)
        self.size = lay.size
        self._jit_args: tuple[Any, ...] | None = None  # tube_jit's packed copy of the arrays

    # the numpy renderer's forms of the poses and intrinsics (:mod:`.outline`), built on first
    # use: the compiled path (two ViewSets per frame) never reads them
    @cached_property
    def RsT(self) -> Array:
        """The rotations, transposed (V, 3, 3)."""
        return np.ascontiguousarray(self.Rs.transpose(0, 2, 1))

    @cached_property
    def KT(self) -> Array:
        """The rasters' camera matrices, transposed (V, 3, 3)."""
        K = np.zeros((len(self.rasters), 3, 3))
        K[:, 0, 0] = self.f[:, 0]
        K[:, 1, 1] = self.f[:, 1]
        K[:, 0, 2] = self.c[:, 0]
        K[:, 1, 2] = self.c[:, 1]
        K[:, 2, 2] = 1.0
        return np.ascontiguousarray(K.transpose(0, 2, 1))

    @cached_property
    def RKT(self) -> Array:
        """{H} → homogeneous raster coordinates: ``X @ RKT + tKT`` (V, 3, 3)."""
        out: Array = self.RsT @ self.KT
        return out

    @cached_property
    def tKT(self) -> Array:
        """The translation part of :attr:`RKT` (V, 3)."""
        out: Array = np.einsum("vk,vkj->vj", self.ts, self.KT)
        return out

    def table(self, masks: Sequence[Mask]) -> Array:
        """Prefix sums (size + 1,) of per-raster-pixel counts of the real-image ``masks`` (one
        per view): the count of mask pixels reading the flat range [a, b) is ``T[b] − T[a]``."""
        pix = self.pixel_index()
        if frame_jit.available():
            flat = np.concatenate([np.asarray(m, dtype=np.bool_).reshape(-1) for m in masks])
            if flat.size == pix.size:
                out: Array = frame_jit.count_table(pix, flat, self.size)
                return out
        idx = np.concatenate(
            [
                ix[np.asarray(m, dtype=np.bool_).reshape(-1)]
                for ix, m in zip(self._pixel_index_per_view(), masks, strict=True)
            ]
        )
        out = np.zeros(self.size + 1)
        np.cumsum(np.bincount(idx, minlength=self.size), out=out[1:])
        return out

    def tables(self, mask_sets: Sequence[Sequence[Mask]]) -> Array:
        """:meth:`table` of each set of masks (one mask per view), stacked: (T, size + 1) — the
        same counts, in one compiled pass and one allocation when :mod:`.frame_jit` is there."""
        pix = self.pixel_index()
        if frame_jit.available():
            rows = [
                np.concatenate([np.asarray(m, dtype=np.bool_).reshape(-1) for m in masks])
                for masks in mask_sets
            ]
            if all(r.size == pix.size for r in rows):
                out: Array = frame_jit.count_tables(pix, np.stack(rows), self.size)
                return out
        return np.stack([self.table(m) for m in mask_sets])

    def pixel_index(self) -> NDArray[np.int64]:
        """The flat index (Σ H·W,) each real pixel of each view reads, views concatenated.

        It depends on the rasters only (not the poses), so it is cached across ViewSets (every
        frame of a session builds new ones over the same cached rasters)."""
        key = tuple(id(r) for r in self.rasters)
        hit = _PIXEL_INDEX.get(key)
        if hit is None or any(a is not b for a, b in zip(hit[0], self.rasters, strict=True)):
            per = [
                self.flat_base[i]
                + (ras.index // ras.size[1]) * self.stride
                + (ras.index % ras.size[1])
                for i, ras in enumerate(self.rasters)
            ]
            flat = np.ascontiguousarray(np.concatenate(per), dtype=np.int64)
            flat.setflags(write=False)
            hit = (tuple(self.rasters), flat)
            _PIXEL_INDEX[key] = hit
            while len(_PIXEL_INDEX) > _PIXEL_INDEX_SIZE:
                _PIXEL_INDEX.pop(next(iter(_PIXEL_INDEX)))
        return hit[1]

    def _pixel_index_per_view(self) -> list[NDArray[np.int64]]:
        pix = self.pixel_index()
        ends = np.cumsum([r.index.size for r in self.rasters])
        return np.split(pix, ends[:-1])

    def union_sums(
        self, pos: NDArray[np.int64], sign: NDArray[np.int64], tables: Sequence[Array] | Array
    ) -> list[list[float]]:
        """Per table (each a prefix-sum array of :meth:`table`; a 2-D array of them stacked is
        fastest) and view, the sum over the union of the events' runs: ``out[t][v]``."""
        nv = len(self.rasters)
        if pos.size == 0:
            return [[0.0] * nv for _ in tables]
        key = np.sort(pos * 2 + (sign > 0))  # by position; a −1 before a +1 at the same one
        p = key >> 1
        pc = np.empty(p.size + 1, dtype=np.bool_)
        pc[0] = False
        np.greater(np.cumsum((key & 1) * 2 - 1), 0, out=pc[1:])
        # the coverage turns positive (a union run starts) and back (it ends), alternately
        tr = p[np.flatnonzero(pc[1:] != pc[:-1])]
        starts = tr[0::2]
        split = np.empty(nv + 1, dtype=np.int64)
        split[0] = 0
        split[1:-1] = np.searchsorted(starts, self.flat_base[1:-1])
        split[-1] = starts.size
        tabs = tables if isinstance(tables, np.ndarray) else np.stack(tables)
        run = tabs[:, tr[1::2]]
        run -= tabs[:, starts]
        cs = np.zeros((run.shape[0], run.shape[1] + 1))
        np.cumsum(run, axis=1, out=cs[:, 1:])
        sums = cs[:, split[1:]] - cs[:, split[:-1]]
        out: list[list[float]] = sums.tolist()
        return out

    def masks(self, pos: NDArray[np.int64], sign: NDArray[np.int64]) -> list[Mask]:
        """The real-image masks of the events' union, one per view."""
        if pos.size:
            cov = np.cumsum(np.bincount(pos, weights=sign, minlength=self.size + 1))
            flat = cov[: self.size] > 0.5
        else:
            flat = np.zeros(self.size, dtype=np.bool_)
        return self.read(flat)

    def read(self, flat: Mask) -> list[Mask]:
        """The real-image masks (one per view) of a flat raster mask (size,)."""
        grid = flat.reshape(-1, self.stride)
        out = []
        for i, ras in enumerate(self.rasters):
            h, w = ras.size
            r0 = int(self.row_base[i])
            out.append(ras.read(np.ascontiguousarray(grid[r0 : r0 + h, :w])))
        return out


def union_sums_batch(
    views: ViewSet, pos: NDArray[np.int64], sign: NDArray[np.int64], tables: Array, K: int
) -> Array:
    """Per table, candidate and view (``out[t, k, v]``), the sum over the union of candidate k's
    events (offset by ``k · views.size``, as :func:`tube_runs_batch` gives)."""
    nv = len(views.rasters)
    T = tables.shape[0]
    if pos.size == 0:
        return np.zeros((T, K, nv))
    key = np.sort(pos * 2 + (sign > 0))
    p = key >> 1
    pc = np.empty(p.size + 1, dtype=np.bool_)
    pc[0] = False
    np.greater(np.cumsum((key & 1) * 2 - 1), 0, out=pc[1:])
    tr = p[np.flatnonzero(pc[1:] != pc[:-1])]
    starts = tr[0::2]
    bounds = (
        np.arange(K, dtype=np.int64)[:, None] * views.size + views.flat_base[None, :nv]
    ).ravel()
    split = np.empty(K * nv + 1, dtype=np.int64)
    split[:-1] = np.searchsorted(starts, bounds)
    split[-1] = starts.size
    loc = tr % views.size
    run = tables[:, loc[1::2]]
    run -= tables[:, loc[0::2]]
    cs = np.zeros((T, run.shape[1] + 1))
    np.cumsum(run, axis=1, out=cs[:, 1:])
    sums = cs[:, split[1:]] - cs[:, split[:-1]]
    return sums.reshape(T, K, nv)
