"""Burning through the torch controller, recording the thermal pairs seen meanwhile, fitting them.

Used by every stage that lights the torch (the flame estimate's parking burn, the sighting burn,
the flaming dwell). The gas opens only inside :meth:`TorchController.burn`, under its interlocks.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

import numpy as np

from flamectl.errors import LockoutError, SafetyError
from flamectl.hardware.interfaces import ThermalFrame
from flamectl.mission.context import StageContext
from flamectl.mission.estimate import PairFits, ThermalPair, fit_pairs
from flamectl.safety import BurnResult

OnFrames = Callable[[dict[str, ThermalFrame]], None]


def burn(
    ctx: StageContext,
    seconds: float,
    on_frames: OnFrames,
    flame_ground_xy: np.ndarray | None = None,
) -> BurnResult:
    """Arm at the current flange pose and burn; one more ignition trial if the first fails
    (the controller enforces the purge time and locks out after its limit). ``flame_ground_xy``:
    where the aimed flame is predicted to meet the ground (odom, metres), for the controller's
    heated-ground memory (:meth:`TorchController.arm`)."""
    for attempt in range(2):
        ctx.torch.arm(ctx.robot.arm.forward_kinematics(), flame_ground_xy)
        n_failed = len(ctx.ev.of("ignition_failed"))
        try:
            return ctx.torch.burn(seconds, on_frames=on_frames)
        except SafetyError:
            failed_ignition = len(ctx.ev.of("ignition_failed")) > n_failed
            if not failed_ignition or attempt == 1 or isinstance(sys.exc_info()[1], LockoutError):
                raise
            ctx.stage(ctx.ev.of("stage")[-1].get("name", "flame_fit"), "ignition failed: retrying")
    msg = "unreachable"  # pragma: no cover
    raise AssertionError(msg)


def record_pairs(ctx: StageContext, stage: str, sink: list[ThermalPair]) -> OnFrames:
    """An ``on_frames`` callback: store each complete pair (capture session + memory)."""
    ses = ctx.td.session(ctx.thermal_cams, ctx.threshold_K)
    wind = ctx.config.sim.wind if ctx.robot.sim is not None else None

    def on_frames(frames: dict[str, ThermalFrame]) -> None:
        if len(frames) < len(ctx.thermal_cams):
            return
        if any(f.ffc_in_progress for f in frames.values()):
            return
        ch = ctx.chain()
        Tcn = {n: ch.T_cam_nozzle(n) for n in frames}
        g = ch.gravity_nozzle()
        images = {n: f.temp_K for n, f in frames.items()}
        t = max(f.t for f in frames.values())
        labels: dict[str, Any] = {"stage": stage}
        if wind:
            labels["wind"] = wind
        T_body_nozzle = ch.T_body_ee @ ch.extrinsics["T_ee_nozzle"]
        fid = ses.add(
            images, Tcn, t, g, labels, T_odom_body=ch.T_odom_body, T_body_nozzle=T_body_nozzle
        )
        sink.append(ThermalPair(images, Tcn, g, t, fid))

    return on_frames


def fit(ctx: StageContext, pairs: list[ThermalPair], stage: str) -> PairFits:
    """Fit ``pairs`` (after the gas is closed); every record goes to fits.jsonl and the events."""

    def on_record(rec: dict[str, Any]) -> None:
        rec = {**rec, "stage": stage}
        ctx.td.add_fit(rec)
        if "error" in rec:
            ctx.ev.emit("flame_fit", id=rec["id"], stage=stage, error=rec["error"])
        else:
            score = rec.get("score", {})
            ctx.ev.emit(
                "flame_fit",
                id=rec["id"],
                stage=stage,
                model=rec.get("model"),
                ms=rec.get("ms"),
                tip=rec["center"][-1],
                iou={c: s.get("iou") for c, s in score.items()},
            )

    return fit_pairs(
        pairs, ctx.thermal_cams, ctx.threshold_K, ctx.flame_model, ctx.fit_params, on_record
    )


def fit_iou(rec: dict[str, Any]) -> float:
    """Mean reprojection IoU of a fit record over its views (0 if none)."""
    sc = rec.get("score") or {}
    v = [float(x.get("iou", 0.0)) for x in sc.values()]
    return float(np.mean(v)) if v else 0.0
