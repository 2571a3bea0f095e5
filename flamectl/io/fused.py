"""Burn fusion of a recorded session (``fused-<model>.jsonl``, docs/fused-format.md), and the
temporal per-frame fits of its burns (``fits-<model>.jsonl`` with ``flame-fit --temporal``).

Groups the session's frames into burns (:func:`flamectl.flame.fuse.group_burns`), fits each burn
jointly (:func:`flamectl.flame.fuse.fit_burn`, with the burn's per-frame fits as extra starts when
given) and appends one record per burn, fsync'd, to ``<out>.partial``, which replaces ``out`` when
every burn is done: an interrupted run keeps what it fitted, and never leaves a half file at ``out``.
:func:`temporal_fits` writes per-frame records the same way, burn by burn
(:func:`flamectl.flame.temporal.fit_burn_frames`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from flamectl.errors import ConfigError, FitError, FlamectlError, GeometryError
from flamectl.flame.curves import model_set
from flamectl.flame.fit import FitResult
from flamectl.flame.fuse import fit_burn, fusion_params, group_burns
from flamectl.flame.model import FlameModel, model_from_fit_record
from flamectl.flame.params import FitParams
from flamectl.flame.silhouette import ViewObservation, observe
from flamectl.flame.temporal import MODES, fit_burn_frames
from flamectl.io.atomic import JsonlAppender, fsync_dir
from flamectl.io.capture import Frame, Session


def _burns(frames: list[Frame]) -> list[tuple[str, list[int]]]:
    return group_burns(
        [f.id for f in frames],
        [None if f.labels.get("burn") is None else str(f.labels["burn"]) for f in frames],
        [f.T_cam_nozzle for f in frames],
    )


def _observe(
    session: Session, f: Frame, cams: list[str], params: FitParams, threshold_K: float
) -> dict[str, ViewObservation]:
    return {
        c: observe(
            f.load_image(c), session.cameras[c], np.asarray(f.T_cam_nozzle[c]), threshold_K, params
        )
        for c in cams
        if c in f.images and c in f.T_cam_nozzle
    }


def temporal_fits(
    session: Session,
    model: str,
    out: Path,
    params: FitParams,
    threshold_K: float,
    mode: str,
    frames: list[Frame] | None = None,
    on_record: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Write ``out`` (a fits file: one record per frame, burn by burn) with each frame fitted
    with its burn's other frames as prior (``mode``: ``causal`` or ``smooth``,
    :mod:`flamectl.flame.temporal`; ``off`` fits each frame alone), and return the records.

    A frame that cannot be fitted, or whose images cannot be read, gets an error record."""
    if mode not in MODES:
        msg = f"--temporal: expected one of {', '.join(MODES)}, got {mode!r}"
        raise ConfigError(msg)
    frames = frames if frames is not None else session.frame_list()
    cams = list(session.cameras)[:2]
    partial = out.with_name(out.name + ".partial")
    partial.unlink(missing_ok=True)
    records: list[dict[str, Any]] = []
    with JsonlAppender(partial) as writer:
        for _burn, idx in _burns(frames):
            good: list[int] = []
            views: list[dict[str, ViewObservation]] = []
            failed: dict[int, str] = {}
            for i in idx:
                try:
                    views.append(_observe(session, frames[i], cams, params, threshold_K))
                    good.append(i)
                except ConfigError:
                    raise
                except FlamectlError as err:  # an unreadable image: this frame cannot be fitted
                    failed[i] = str(err)
            fitted = dict(zip(good, fit_burn_frames(views, mode, params, model), strict=True))
            for i in idx:
                res = fitted.get(i)
                rec: dict[str, Any]
                if res is None:
                    rec = {"id": frames[i].id, "model": model, "error": failed[i]}
                elif isinstance(res, FitError):
                    rec = {"id": frames[i].id, "model": model, "error": str(res)}
                else:
                    rec = res.record(frames[i].id)
                    rec["temporal"] = mode
                writer.append(rec)
                records.append(rec)
                if on_record is not None:
                    on_record(rec)
    os.replace(partial, out)
    fsync_dir(out.parent)
    return records


def fuse_session(
    session: Session,
    model: str,
    out: Path,
    params: FitParams,
    threshold_K: float,
    fits: Mapping[str, Mapping[str, Any]] | None = None,
    on_record: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Write ``out`` (one fused record per burn of ``session``) and return the records.

    The joint search of a burn starts from its frames' temporal ``smooth`` fits
    (:mod:`flamectl.flame.temporal`): taken from ``fits`` (per-frame fit records by frame id, e.g.
    the run's fits.jsonl) when every frame of the burn has a ``"temporal": "smooth"`` record,
    else computed here. A burn that cannot be fitted gets an error record.
    """
    frames = session.frame_list()
    groups = _burns(frames)
    cams = list(session.cameras)[:2]
    partial = out.with_name(out.name + ".partial")
    partial.unlink(missing_ok=True)
    records: list[dict[str, Any]] = []
    with JsonlAppender(partial) as writer:
        for burn, idx in groups:
            ids = [frames[i].id for i in idx]
            rec: dict[str, Any]
            try:
                views = [_observe(session, frames[i], cams, params, threshold_K) for i in idx]
                starts: list[FlameModel] = []
                given = [(fits or {}).get(fid) for fid in ids]
                if all(r is not None and r.get("temporal") == "smooth" for r in given):
                    for r in given:
                        if (
                            r is not None
                            and "error" not in r
                            and r.get("model") in model_set(model)
                        ):
                            starts.append(model_from_fit_record(r))
                else:  # the frames' smoothed fits start the joint search (docs/fused-format.md)
                    smooth = fit_burn_frames(views, "smooth", fusion_params(params), model)
                    starts = [r.model for r in smooth if isinstance(r, FitResult)]
                res = fit_burn(views, params, model, starts=starts)
                rec = res.record(burn, ids)
            except (FitError, GeometryError) as err:
                rec = {"burn": burn, "frames": ids, "model": model, "error": str(err)}
            except ConfigError:
                raise
            except FlamectlError as err:  # an unreadable image: this burn cannot be fitted
                rec = {"burn": burn, "frames": ids, "model": model, "error": str(err)}
            writer.append(rec)
            records.append(rec)
            if on_record is not None:
                on_record(rec)
    os.replace(partial, out)
    fsync_dir(out.parent)
    return records
