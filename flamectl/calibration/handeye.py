"""Hand-eye calibration: every OpenCV method, scored by leave-one-out pose prediction.

Modes (the camera frame is ``cam``, the arm base {M} is ``arm``, the flange {E} is ``ee``):

- ``eye-in-hand``: the camera rides on the flange and looks at a fixed board. Unknowns
  ``X = T_ee_cam`` and ``Y = T_arm_board``.
- ``eye-to-hand``: the camera is fixed (e.g. on Spot's body) and the board rides on the flange.
  Unknowns ``X = T_arm_cam`` and ``Y = T_ee_board``.

With ``G_i = T_arm_ee_i`` (eye-in-hand) or its inverse (eye-to-hand) and ``C_i = T_cam_board_i`` from
PnP, every pose satisfies ``Y = G_i X C_i``. OpenCV solves it: ``calibrateHandEye`` (Tsai, Park, Horaud,
Andreff, Daniilidis; ``Y`` then from a robust mean of ``G_i X C_i``) and ``calibrateRobotWorldHandEye``
(Shah, Li; ``X`` and ``Y`` together). Each method is scored by leave-one-out prediction: calibrate
without pose i, predict ``C_i = X⁻¹ G_i⁻¹ Y``, reproject the board and compare with the detected
points (pixels). The best (lowest RMS over the held-out poses) wins.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from flamectl.calibration.boards import Detection
from flamectl.calibration.pose import robust_mean_pose
from flamectl.errors import CalibrationError
from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import (
    invert,
    transform_from_rt,
)

Array = NDArray[np.float64]

MODES = ("eye-in-hand", "eye-to-hand")
HAND_EYE_METHODS: dict[str, int] = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
ROBOT_WORLD_METHODS: dict[str, int] = {
    "rwhe-shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH,
    "rwhe-li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI,
}
METHODS = (*HAND_EYE_METHODS, *ROBOT_WORLD_METHODS)

MIN_POSES = 4
MIN_ROTATION_DEG = 5.0  # refuse: largest rotation between two poses below this
MIN_SECOND_AXIS_DEG = 2.0  # refuse: rotation spread about the second principal axis below this
WARN_ROTATION_DEG = 20.0
WARN_SECOND_AXIS_DEG = 5.0
OUTLIER_FACTOR = 3.0  # a pose is flagged if its leave-one-out error exceeds this × the median ...
OUTLIER_FLOOR_PX = 1.0  # ... and this many pixels


@dataclass(frozen=True, eq=False)
class HandEyeSample:
    """One arm pose: the flange pose from forward kinematics and the board seen by the camera.

    ``T_arm_ee``: (4, 4), flange in the arm base; ``T_cam_board``: (4, 4) from PnP; ``detection``:
    the board points (for reprojection scores), optional.
    """

    name: str
    T_arm_ee: Array
    T_cam_board: Array
    detection: Detection | None = None


@dataclass(frozen=True)
class PoseDiversity:
    """How well a pose set conditions hand-eye calibration.

    ``max_rotation_deg``: the largest rotation between two poses; ``axis_spread_deg``: the RMS
    relative rotation about each principal axis (largest first) — near zero on the second axis means
    all rotations are about one axis; ``problem``: why the set is unusable (None if it is fine).
    """

    n_poses: int
    max_rotation_deg: float
    axis_spread_deg: tuple[float, float, float]
    max_translation_m: float
    problem: str | None
    warnings: list[str] = field(default_factory=list)


@dataclass(frozen=True, eq=False)
class MethodResult:
    """One method's solution and scores.

    ``rot_res_deg``/``trans_res_mm``: per-pose difference between measured and predicted
    ``T_cam_board`` (all poses used; translation at the board centre); ``loo_px``: per-pose
    leave-one-out reprojection RMS; ``loo_rot_deg``/``loo_trans_mm``: leave-one-out pose errors.
    """

    name: str
    X: Array | None
    Y: Array | None
    rot_res_deg: Array = field(default_factory=lambda: np.zeros(0))
    trans_res_mm: Array = field(default_factory=lambda: np.zeros(0))
    loo_px: Array = field(default_factory=lambda: np.zeros(0))
    loo_rot_deg: Array = field(default_factory=lambda: np.zeros(0))
    loo_trans_mm: Array = field(default_factory=lambda: np.zeros(0))
    error: str = ""

    @property
    def ok(self) -> bool:
        return self.X is not None and not self.error

    @property
    def score(self) -> float:
        """RMS leave-one-out reprojection error, pixels (inf if the method failed on any fold)."""
        if not self.ok or self.loo_px.size == 0:
            return float("inf")
        return float(np.sqrt(np.mean(np.square(self.loo_px))))


@dataclass(frozen=True, eq=False)
class HandEyeResult:
    mode: str
    best: MethodResult
    methods: list[MethodResult]
    sample_names: list[str]
    outliers: list[tuple[str, str]]
    diversity: PoseDiversity
    warnings: list[str] = field(default_factory=list)

    @property
    def x_name(self) -> str:
        return "T_ee_cam" if self.mode == "eye-in-hand" else "T_arm_cam"

    @property
    def y_name(self) -> str:
        return "T_arm_board" if self.mode == "eye-in-hand" else "T_ee_board"


# ---------------------------------------------------------------------- conditioning
def pose_diversity(T_arm_ee: Sequence[Array]) -> PoseDiversity:
    """Rotation and translation spread of a pose set, and whether it can be calibrated at all."""
    G = np.asarray(T_arm_ee, dtype=np.float64)
    n = len(G)
    R = Rotation.from_matrix(G[:, :3, :3])
    rel: list[Array] = []
    for i in range(n):
        for j in range(i + 1, n):
            rel.append((R[i].inv() * R[j]).as_rotvec())
    if not rel:
        return PoseDiversity(n, 0.0, (0.0, 0.0, 0.0), 0.0, f"only {n} pose(s); need {MIN_POSES}")
    V = np.degrees(np.asarray(rel))
    max_rot = float(np.max(np.linalg.norm(V, axis=1)))
    s = np.linalg.svd(V, compute_uv=False) / np.sqrt(len(V))
    spread = (float(s[0]), float(s[1]) if len(s) > 1 else 0.0, float(s[2]) if len(s) > 2 else 0.0)
    t = G[:, :3, 3]
    max_t = float(np.max(np.linalg.norm(t[:, None] - t[None], axis=2)))
    problem = None
    warnings: list[str] = []
    if n < MIN_POSES:
        problem = (
            f"only {n} poses; hand-eye calibration needs at least {MIN_POSES} (15+ recommended)"
        )
    elif max_rot < MIN_ROTATION_DEG:
        problem = (
            f"too little rotation: the largest rotation between two poses is {max_rot:.1f} deg; "
            "rotate the flange 20-40 deg about at least two different axes"
        )
    elif spread[1] < MIN_SECOND_AXIS_DEG:
        problem = (
            f"degenerate pose set: all rotations are about one axis (spread {spread[0]:.1f} deg "
            f"about it, {spread[1]:.1f} deg about any other); hand-eye is unobservable - "
            "add poses tilted about a second axis"
        )
    else:
        if max_rot < WARN_ROTATION_DEG:
            warnings.append(
                f"small rotations (largest {max_rot:.1f} deg): expect a poor translation estimate"
            )
        if spread[1] < WARN_SECOND_AXIS_DEG:
            warnings.append(
                f"rotations are nearly about one axis (second-axis spread {spread[1]:.1f} deg)"
            )
        if n < 10:
            warnings.append(f"only {n} poses; 15-20 give a more reliable calibration")
    return PoseDiversity(n, max_rot, spread, max_t, problem, warnings)


# ---------------------------------------------------------------------- solvers
def _split(Ts: Sequence[Array]) -> tuple[list[Array], list[Array]]:
    return [T[:3, :3].copy() for T in Ts], [T[:3, 3].reshape(3, 1).copy() for T in Ts]


def _solve(method: str, G: Sequence[Array], C: Sequence[Array]) -> tuple[Array, Array]:
    """``X`` and ``Y`` from ``Y = G_i X C_i`` by one OpenCV method."""
    if method in HAND_EYE_METHODS:
        Rg, tg = _split(G)
        Rc, tc = _split(C)
        R, t = cv2.calibrateHandEye(Rg, tg, Rc, tc, method=HAND_EYE_METHODS[method])
        X = transform_from_rt(R, t)
        if not _check(X):
            raise ValueError("non-rigid X")
        Y, _, _, _ = robust_mean_pose([g @ X @ c for g, c in zip(G, C, strict=True)])
        return X, Y
    Rc, tc = _split(C)
    Rb, tb = _split([invert(g) for g in G])
    # OpenCV: T_cam_world = T_cam_gripper · T_gripper_base · T_base_world, with world = the board
    R_bw, t_bw, R_gc, t_gc = cv2.calibrateRobotWorldHandEye(
        Rc, tc, Rb, tb, method=ROBOT_WORLD_METHODS[method]
    )
    X = invert(transform_from_rt(R_gc, t_gc))
    Y = invert(transform_from_rt(R_bw, t_bw))
    return X, Y


def _check(T: Array) -> bool:
    if not np.all(np.isfinite(T)):
        return False
    R = T[:3, :3]
    return bool(np.allclose(R.T @ R, np.eye(3), atol=1e-4) and np.linalg.det(R) > 0)


def _pose_error(C_pred: Array, C_meas: Array, centre: Array) -> tuple[float, float]:
    rot = float(
        np.degrees(
            (
                Rotation.from_matrix(C_pred[:3, :3]).inv() * Rotation.from_matrix(C_meas[:3, :3])
            ).magnitude()
        )
    )
    p_pred = C_pred[:3, :3] @ centre + C_pred[:3, 3]
    p_meas = C_meas[:3, :3] @ centre + C_meas[:3, 3]
    return rot, float(np.linalg.norm(p_pred - p_meas) * 1e3)


def _reproj_px(camera: PinholeCamera, C_pred: Array, det: Detection | None) -> float:
    if det is None:
        return float("nan")
    px = camera.project_from(C_pred, det.object_points)
    d = np.linalg.norm(px - det.pixels, axis=1)
    return float(np.sqrt(np.nanmean(d**2))) if np.isfinite(d).any() else float("inf")


def _run_method(
    method: str,
    G: list[Array],
    C: list[Array],
    samples: Sequence[HandEyeSample],
    camera: PinholeCamera,
    centre: Array,
) -> MethodResult:
    def solve(idx: list[int]) -> tuple[Array, Array]:
        return _solve(method, [G[j] for j in idx], [C[j] for j in idx])

    try:
        X, Y = solve(list(range(len(G))))
    except (cv2.error, ValueError, np.linalg.LinAlgError) as err:
        return MethodResult(method, None, None, error=str(err).strip().splitlines()[-1])
    if not (_check(X) and _check(Y)):
        return MethodResult(
            method, None, None, error="returned a non-rigid or non-finite transform"
        )
    n = len(G)
    rot = np.zeros(n)
    trans = np.zeros(n)
    for i in range(n):
        rot[i], trans[i] = _pose_error(invert(X) @ invert(G[i]) @ Y, C[i], centre)
    loo_px = np.full(n, np.inf)
    loo_rot = np.full(n, np.inf)
    loo_trans = np.full(n, np.inf)
    for i in range(n):
        keep = [j for j in range(n) if j != i]
        try:
            Xi, Yi = solve(keep)
        except (cv2.error, ValueError, np.linalg.LinAlgError):
            continue
        if not (_check(Xi) and _check(Yi)):
            continue
        C_pred = invert(Xi) @ invert(G[i]) @ Yi
        loo_rot[i], loo_trans[i] = _pose_error(C_pred, C[i], centre)
        loo_px[i] = _reproj_px(camera, C_pred, samples[i].detection)
    if np.all(np.isnan(loo_px)):  # no detections kept: score by pose error in mm
        loo_px = loo_trans.copy()
    return MethodResult(method, X, Y, rot, trans, loo_px, loo_rot, loo_trans)


def calibrate_hand_eye(
    samples: Sequence[HandEyeSample],
    camera: PinholeCamera,
    mode: str = "eye-in-hand",
    *,
    methods: Sequence[str] = METHODS,
    allow_degenerate: bool = False,
    progress: Callable[[str], None] | None = None,
) -> HandEyeResult:
    """Run every method, score by leave-one-out, pick the best.

    Raises :class:`CalibrationError` for an unknown mode or method, a degenerate pose set (unless
    ``allow_degenerate``), or when every method fails.
    """
    if mode not in MODES:
        msg = f"mode must be one of {', '.join(MODES)}, got {mode!r}"
        raise CalibrationError(msg)
    bad = [m for m in methods if m not in METHODS]
    if bad:
        msg = f"unknown hand-eye method(s) {', '.join(bad)} (known: {', '.join(METHODS)})"
        raise CalibrationError(msg)
    G_arm = [np.asarray(s.T_arm_ee, dtype=np.float64) for s in samples]
    div = pose_diversity(G_arm)
    if div.problem is not None and (not allow_degenerate or len(samples) < MIN_POSES):
        msg = f"refusing to calibrate: {div.problem}"
        raise CalibrationError(msg)
    G = G_arm if mode == "eye-in-hand" else [invert(g) for g in G_arm]
    C = [np.asarray(s.T_cam_board, dtype=np.float64) for s in samples]
    dets = [s.detection for s in samples if s.detection is not None]
    centre = dets[0].object_points.mean(axis=0) if dets else np.zeros(3)
    results: list[MethodResult] = []
    for m in methods:
        if progress:
            progress(m)
        results.append(_run_method(m, G, C, samples, camera, centre))
    ok = [r for r in results if r.ok]
    if not ok:
        msg = "every hand-eye method failed: " + "; ".join(f"{r.name}: {r.error}" for r in results)
        raise CalibrationError(msg)
    best = min(ok, key=lambda r: r.score)
    names = [s.name for s in samples]
    med = float(np.median(best.loo_px[np.isfinite(best.loo_px)]))
    limit = max(OUTLIER_FACTOR * med, OUTLIER_FLOOR_PX)
    outliers = [
        (
            names[i],
            f"leave-one-out error {best.loo_px[i]:.2f} px > {limit:.2f} px "
            f"({best.loo_trans_mm[i]:.1f} mm, {best.loo_rot_deg[i]:.2f} deg)",
        )
        for i in range(len(names))
        if not best.loo_px[i] <= limit
    ]
    warnings = list(div.warnings)
    if div.problem is not None:
        warnings.insert(0, f"calibrated anyway (--allow-degenerate): {div.problem}")
    if outliers:
        warnings.append(
            f"{len(outliers)} outlier pose(s) ({', '.join(n for n, _ in outliers)}): a bad board "
            "detection or the arm moved during the shot - re-run with --drop-outliers"
        )
    return HandEyeResult(mode, best, results, names, outliers, div, warnings)
