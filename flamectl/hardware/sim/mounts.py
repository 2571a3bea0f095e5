"""The simulated robot's design: where every device sits (the simulator's *nominal* truth).

``calib/sim/*.yaml`` hold exactly these values (what the software believes before any calibration);
:func:`write_calibration_files` regenerates them and ``tests/hardware/sim/test_mounts.py`` keeps them
in sync. The simulator's true mounting is this design perturbed by ``sim.calib_error_*`` (see
:class:`flamectl.hardware.sim.rig.Rig`), so believed and true differ a little, as on
a real robot.

Frames (``T_a_b`` maps b-points into a): body {B} (Spot: x forward, y left, z up, origin at the body
centre, ``BODY_HEIGHT_M`` above the ground when standing), arm base {M} (Z1 ``link00``), flange {E}
(Z1 ``link06``), nozzle {H} (origin at the nozzle tip, +Z along the nozzle), cameras (OpenCV: x right,
y down, z forward).

Run ``python -m flamectl.hardware.sim.mounts calib/sim`` to rewrite the calibration files.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import compose, invert, look_at, transform_from_rt
from flamectl.hardware.kinematics import z1

Array = NDArray[np.float64]

BODY_HEIGHT_M = 0.52
"""Height of the body frame origin above flat ground when standing."""
SIT_HEIGHT_M = 0.18

# --- the arm and the torch ------------------------------------------------------------------
T_BODY_ARM: Array = transform_from_rt(np.eye(3), [0.15, 0.0, 0.10])
"""Z1 base on top of the body, 15 cm ahead of the body centre."""

TORCH_WAND_M = 0.26
TORCH_DROP_M = 0.04
TORCH_BEND_DEG = 25.0


def _t_ee_nozzle() -> Array:
    # a straight wand along the flange x axis ending in a neck bent 25° down (a weed-burner torch)
    b = np.radians(TORCH_BEND_DEG)
    z = np.array([np.cos(b), 0.0, -np.sin(b)])
    y = np.array([0.0, 1.0, 0.0])
    return transform_from_rt(
        np.column_stack([np.cross(y, z), y, z]), [TORCH_WAND_M, 0.0, -TORCH_DROP_M]
    )


T_EE_NOZZLE: Array = _t_ee_nozzle()

BURNER_RADIUS_M = 0.021
BURNER_LENGTH_M = 0.085
"""The burner head: a steel cylinder along -Z of {H} ending at the nozzle tip (it gets hot)."""

# --- poses -------------------------------------------------------------------------------------
CAPTURE_Q: Array = np.array([1.2684, 2.5809, -0.7977, -0.4390, -0.5420, -2.0021])
"""Joint angles of the flame-capture pose: nozzle ~0.38 m above the ground at the front-left of the
body, pointing forward and 31° down, seen side-on by cam0 and along the flame by cam1."""

CAPTURE_NOZZLE_IN_BODY = np.array([0.45, 0.32, -0.14])
CAPTURE_DIRECTION_IN_BODY = np.array([0.85, 0.05, -0.52]) / np.linalg.norm([0.85, 0.05, -0.52])

STOW_Q: Array = z1.HOME_Q.copy()


def capture_pose_q() -> Array:
    """The capture pose's joint angles, refined by IK onto the exact design nozzle pose."""
    d = CAPTURE_DIRECTION_IN_BODY
    x = np.cross([0.0, 0.0, 1.0], d)
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(d, x), d])
    c, s = np.cos(np.pi / 2), np.sin(np.pi / 2)
    R = R @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    T_body_nozzle = transform_from_rt(R, CAPTURE_NOZZLE_IN_BODY)
    T_arm_ee = compose(invert(T_BODY_ARM), T_body_nozzle, invert(T_EE_NOZZLE))
    q = z1.inverse_kinematics(T_arm_ee, CAPTURE_Q)
    return CAPTURE_Q.copy() if q is None else q


# --- cameras -----------------------------------------------------------------------------------
def _lepton(
    fx: float, fy: float, cx: float, cy: float, dist: list[float], name: str
) -> PinholeCamera:
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return PinholeCamera(K, np.array(dist), 160, 120, name)


# Lepton 3.5: 160×120, 57° HFOV (f = 80 / tan 28.5° ≈ 147.3 px), a little barrel distortion.
CAM0_INTRINSICS = _lepton(146.9, 147.2, 80.4, 60.7, [-0.075, 0.018, 0.0, 0.0, 0.0], "cam0")
CAM1_INTRINSICS = _lepton(148.0, 148.3, 79.1, 59.3, [-0.105, 0.028, 0.0, 0.0, 0.0], "cam1")
RGBD_INTRINSICS = PinholeCamera(
    np.array([[615.0, 0.0, 319.5], [0.0, 615.0, 239.5], [0.0, 0.0, 1.0]]),
    np.zeros(5),
    640,
    480,
    "rgbd",
)

CAM0_POSITION_IN_BODY = np.array([0.47, -0.14, 0.02])
"""cam0 sits at the front-right corner of the body and looks across, at the flame's middle."""


def _t_body_cam0() -> Array:
    target = CAPTURE_NOZZLE_IN_BODY + 0.19 * CAPTURE_DIRECTION_IN_BODY + np.array([0.0, 0.0, 0.02])
    return look_at(CAM0_POSITION_IN_BODY, target, up=(0.0, 0.0, 1.0))


def _up_in_ee_at_capture() -> Array:
    # the flange side that faces the sky in the capture pose: cam1 and the D435 are mounted there
    T_body_ee = compose(T_BODY_ARM, z1.forward_kinematics(CAPTURE_Q))
    return np.asarray(T_body_ee[:3, :3].T @ np.array([0.0, 0.0, 1.0]))


def _t_ee_cam1() -> Array:
    # beside the burner head: 5 cm off the nozzle axis (sideways, a little up), 4 cm behind the tip
    # (6.5 cm from it), turned ~25° inward to look along the flame; the burner head shows at the
    # image's side. Upright in the capture pose.
    R_h_ee = invert(T_EE_NOZZLE)[:3, :3]
    up_h = R_h_ee @ _up_in_ee_at_capture()
    up_h = up_h - up_h[2] * np.array([0.0, 0.0, 1.0])
    up_h /= np.linalg.norm(up_h)
    side_h = np.cross([0.0, 0.0, 1.0], up_h)
    eye_h = 0.048 * side_h + 0.016 * up_h + np.array([0.0, 0.0, -0.040])
    target_h = np.array([0.0, 0.0, 0.065]) + 0.012 * up_h
    T_nozzle_cam = look_at(eye_h, target_h, up=up_h)
    return compose(T_EE_NOZZLE, T_nozzle_cam)


def _t_ee_rgbd() -> Array:
    # D435 on the flange's upper side, 9 cm out along the wand, looking along the wand and 40° down
    # (at the ground ahead of the nozzle) in the capture pose.
    up = _up_in_ee_at_capture()
    fwd = np.array([1.0, 0.0, 0.0]) - up[0] * up
    fwd /= np.linalg.norm(fwd)
    a = np.radians(40.0)
    eye = np.array([0.09, 0.0, 0.0]) + 0.07 * up
    return look_at(eye, eye + np.cos(a) * fwd - np.sin(a) * up, up=up)


T_BODY_CAM0: Array = _t_body_cam0()
T_EE_CAM1: Array = _t_ee_cam1()
T_EE_RGBD: Array = _t_ee_rgbd()


def nominal_extrinsics() -> dict[str, Array]:
    """The design transforms by the names :class:`flamectl.hardware.interfaces.Robot` uses."""
    return {
        "T_body_arm": T_BODY_ARM.copy(),
        "T_ee_nozzle": T_EE_NOZZLE.copy(),
        "T_body_cam0": T_BODY_CAM0.copy(),
        "T_ee_cam1": T_EE_CAM1.copy(),
        "T_ee_rgbd": T_EE_RGBD.copy(),
    }


def nominal_intrinsics() -> dict[str, PinholeCamera]:
    return {"cam0": CAM0_INTRINSICS, "cam1": CAM1_INTRINSICS, "rgbd": RGBD_INTRINSICS}


def write_calibration_files(folder: Path | str) -> list[Path]:
    """Write ``cam0.yaml``, ``cam1.yaml``, ``rgbd.yaml`` and ``arm.yaml`` of the design into ``folder``."""
    from flamectl.io.calibfile import CalibrationFile, save_calibration

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    prov = {
        "method": "simulator design values (flamectl.hardware.sim.mounts)",
        "note": "the simulator's nominal mounting; regenerate with "
        "`python -m flamectl.hardware.sim.mounts calib/sim`; replace by running `flamectl calibrate`",
    }
    files = {
        "cam0.yaml": CalibrationFile(CAM0_INTRINSICS, 0.0, {"T_body_cam": T_BODY_CAM0}, prov),
        "cam1.yaml": CalibrationFile(CAM1_INTRINSICS, 0.0, {"T_ee_cam": T_EE_CAM1}, prov),
        "rgbd.yaml": CalibrationFile(RGBD_INTRINSICS, 0.0, {"T_ee_cam": T_EE_RGBD}, prov),
        "arm.yaml": CalibrationFile(
            None, None, {"T_body_arm": T_BODY_ARM, "T_ee_nozzle": T_EE_NOZZLE}, prov
        ),
    }
    out = []
    for name, calib in files.items():
        save_calibration(folder / name, calib)
        out.append(folder / name)
    return out


if __name__ == "__main__":  # pragma: no cover - a maintenance script
    for p in write_calibration_files(sys.argv[1] if len(sys.argv) > 1 else "calib/sim"):
        print(p)
