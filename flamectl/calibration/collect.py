"""``calibrate collect``: drive the arm through diverse poses and record a hand-eye dataset.

Works on the hardware interfaces (:class:`~flamectl.hardware.interfaces.Arm` and a thermal or
RGB-D camera of the :class:`~flamectl.hardware.interfaces.Robot`), so the same code drives the
simulator and the real Z1. The mode follows the camera's mount: a flange camera (``cam1``, ``rgbd``)
is *eye-in-hand* and looks at a board fixed in front of the robot; the body camera (``cam0``) is
*eye-to-hand* and looks at a board held by the flange.

Poses are planned from the believed (nominal) extrinsics: many candidate views of the board (within
a cone about its normal, a range of distances, rolls about the optical axis) are kept if the arm
reaches them and the whole board is in view, then a greedy farthest-point pick in rotation space
gives rotation spread about several axes (what hand-eye conditioning needs). The plan is stored in
``dataset.yaml``, so an interrupted run resumes exactly where it stopped.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from flamectl.calibration.boards import Board, to_gray8
from flamectl.calibration.dataset import HandEyeDataset, append_pose, create_dataset
from flamectl.errors import CalibrationError, HardwareError
from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import (
    invert,
    look_at,
    matrix_from_rotvec,
    transform_from_rt,
)
from flamectl.io.atomic import atomic_write_text
from flamectl.io.yamlfile import load_yaml_file

Array = NDArray[np.float64]

# Where the board goes (nominal; the technician places it roughly so, the simulator exactly):
# eye-in-hand: face up on a stand in front of the arm (arm frame {M}).
BOARD_CENTRE_IN_ARM = np.array([0.42, 0.0, -0.25])  # on a stand, ~0.37 m above the ground
# eye-to-hand: on a plate at the flange, 6 cm out along the flange x axis, facing along +x.
T_EE_BOARD_CENTRE: Array = transform_from_rt(
    np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]).T, [0.06, 0.0, 0.0]
)
VIEW_DISTANCE_M = {"thermal": (0.3, 0.5), "rgbd": (0.3, 0.55)}
CONE_DEG = 32.0
ROLL_RAD = 0.7
SETTLE_S = 0.5
# The torch head seen by a flange camera (nominal envelope, nozzle frame {H}): a cylinder along -Z
# from the tip; views whose board would fall behind it are not planned.
TORCH_RADIUS_M = 0.025
TORCH_LENGTH_M = 0.17


@dataclass
class CollectResult:
    root: Path
    recorded: int
    skipped: int
    resumed: int
    total: int
    warnings: list[str] = field(default_factory=list)


def board_origin_pose(board: Board, T_frame_centre: Array) -> Array:
    """``T_frame_board`` for a board whose pattern centre sits at ``T_frame_centre``."""
    return T_frame_centre @ transform_from_rt(np.eye(3), -board.object_points.mean(axis=0))


def default_board_pose(board: Board, mode: str) -> tuple[Array, str]:
    """The nominal board pose and its parent frame: ``(T_arm_board, "arm")`` for eye-in-hand
    (face up on a stand in front of the arm), ``(T_ee_board, "ee")`` for eye-to-hand."""
    if mode == "eye-in-hand":
        face_up = transform_from_rt(np.diag([1.0, -1.0, -1.0]), BOARD_CENTRE_IN_ARM)
        return board_origin_pose(board, face_up), "arm"
    return board_origin_pose(board, T_EE_BOARD_CENTRE), "ee"


def plan_poses(
    arm: Any,
    camera: PinholeCamera,
    board: Board,
    mode: str,
    T_board_parent: Array,
    T_x_nominal: Array,
    n: int,
    *,
    seed: int = 0,
    distance_m: tuple[float, float] = (0.25, 0.45),
    candidates: int = 0,
    q_seed: Array | None = None,
    blocked: NDArray[np.bool_] | None = None,
) -> list[Array]:
    """Joint targets of ``n`` diverse, reachable poses that see the whole board.

    ``T_board_parent`` is the board pose in its parent (``T_arm_board`` eye-in-hand, ``T_ee_board``
    eye-to-hand); ``T_x_nominal`` the believed camera mount (``T_ee_cam`` or ``T_arm_cam``).
    ``blocked`` (height, width) marks pixels the board must avoid (the torch in a flange camera).
    Raises :class:`CalibrationError` if fewer than ``n`` reachable views are found.
    """
    rng = np.random.default_rng(seed)
    ctr = board.object_points.mean(axis=0)
    # aim the board centre at the middle of the unblocked part of the image
    T_off = np.eye(4)
    if blocked is not None and not blocked.all():
        v, u = np.nonzero(~blocked)
        ray = camera.backproject(np.array([[u.mean(), v.mean()]]))[0]
        axis = np.cross([0.0, 0.0, 1.0], ray)
        ang = float(np.arcsin(min(1.0, np.linalg.norm(axis))))
        if ang > 1e-9:
            T_off = matrix_from_rotvec(axis / np.linalg.norm(axis) * ang).T
            T_off[3, :3] = 0.0
    views: list[tuple[Array, Array]] = []  # (T_arm_ee, T_cam_board), all in view; IK comes later
    for _ in range(candidates or 30 * n):
        th = np.radians(CONE_DEG) * np.sqrt(rng.uniform())
        ph = rng.uniform(0, 2 * np.pi)
        d = np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), -np.cos(th)])
        aim = ctr + np.r_[rng.uniform(-0.02, 0.02, 2), 0.0]
        T_board_cam = look_at(aim + rng.uniform(*distance_m) * d, aim, up=(0.0, -1.0, 0.0))
        T_board_cam = T_board_cam @ matrix_from_rotvec([0.0, 0.0, rng.uniform(-ROLL_RAD, ROLL_RAD)])
        T_board_cam = T_board_cam @ T_off
        T_cam_board = invert(T_board_cam)
        px = camera.project_from(T_cam_board, board.object_points)
        if not camera.in_image(px, 0.08 * min(camera.width, camera.height)).all():
            continue
        if blocked is not None:
            iu = np.clip(np.round(px).astype(int), 0, [camera.width - 1, camera.height - 1])
            if blocked[iu[:, 1], iu[:, 0]].any():
                continue
        if mode == "eye-in-hand":
            T_arm_ee = T_board_parent @ T_board_cam @ invert(T_x_nominal)
        else:  # T_arm_cam = T_x_nominal; board on the flange
            T_arm_ee = T_x_nominal @ T_cam_board @ invert(T_board_parent)
        views.append((T_arm_ee, T_cam_board))
    if not views:
        msg = "no candidate view shows the whole board; check the camera intrinsics and distances"
        raise CalibrationError(msg)
    # Greedy farthest-point selection on the camera's orientation relative to the board, asking
    # the arm's IK only for the view picked next (IK is the expensive part).
    rots = Rotation.from_matrix(np.array([v[1][:3, :3] for v in views]))
    alive = np.ones(len(views), bool)
    dmin = (rots.mean().inv() * rots).magnitude() * -1.0  # first pick: the most central view
    qs: list[Array] = []
    while len(qs) < n and alive.any():
        k = int(np.argmax(np.where(alive, dmin, -np.inf)))
        alive[k] = False
        q = arm.inverse_kinematics(views[k][0], q_seed)
        if q is None:
            continue
        qs.append(np.asarray(q, dtype=np.float64))
        d_k = (rots[k].inv() * rots).magnitude()
        dmin = d_k if len(qs) == 1 else np.minimum(dmin, d_k)
    if len(qs) < n:
        msg = (
            f"only {len(qs)} reachable views of the board found for {n} poses; move the board "
            "closer to the arm or ask for fewer poses"
        )
        raise CalibrationError(msg)
    # visit in nearest-neighbour order in joint space, to keep the moves short
    order = [0]
    left = set(range(1, len(qs)))
    while left:
        last = qs[order[-1]]
        nxt = min(left, key=lambda j: float(np.linalg.norm(qs[j] - last)))
        order.append(nxt)
        left.remove(nxt)
    return [qs[i] for i in order]


def torch_mask(
    camera: PinholeCamera, T_cam_nozzle: Array, margin_px: float = 0.0
) -> NDArray[np.bool_]:
    """Pixels covered by the torch head (nominal envelope, see ``TORCH_*``), grown by ``margin_px``
    plus a board-feature margin; shape (height, width)."""
    ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    zs = np.linspace(0.0, -TORCH_LENGTH_M, 12)
    ring = np.stack([TORCH_RADIUS_M * np.cos(ang), TORCH_RADIUS_M * np.sin(ang)], axis=1)
    pts = np.array([[x, y, z] for z in zs for x, y in ring])
    px = camera.project_from(T_cam_nozzle, pts)
    mask = np.zeros((camera.height, camera.width), np.uint8)
    good = px[np.isfinite(px).all(axis=1)]
    if len(good) >= 3:
        hull = cv2.convexHull(np.clip(good, -1e4, 1e4).astype(np.float32))
        cv2.fillConvexPoly(mask, np.round(hull).astype(np.int32), 1)
    grow = round(margin_px + 0.05 * min(camera.width, camera.height))
    if grow > 0:
        mask = cv2.dilate(mask, np.ones((2 * grow + 1, 2 * grow + 1), np.uint8))
    return mask.astype(bool)


def _grab(robot: Any, camera_name: str, timeout_s: float = 2.0) -> NDArray[Any]:
    if camera_name == "rgbd":
        if robot.rgbd is None:
            msg = "no rgbd camera configured"
            raise HardwareError(msg)
        return np.asarray(robot.rgbd.read(timeout_s).color_bgr)
    cam = robot.thermal[camera_name]
    for _ in range(10):
        fr = cam.read(timeout_s)
        if not fr.ffc_in_progress:
            return np.asarray(fr.temp_K, dtype=np.float32)
    msg = f"{camera_name}: every frame was a flat-field correction"
    raise HardwareError(msg)


def camera_setup(
    robot: Any, config: Any, camera_name: str
) -> tuple[PinholeCamera, str, Array, str]:
    """Believed intrinsics, mode, nominal mount transform and its name for a configured camera."""
    if camera_name not in ("cam0", "cam1", "rgbd"):
        msg = f"camera must be cam0, cam1 or rgbd, got {camera_name!r}"
        raise CalibrationError(msg)
    ex = robot.extrinsics
    if camera_name == "rgbd":
        if robot.rgbd is None:
            msg = "camera 'rgbd' is not in the config"
            raise CalibrationError(msg)
        from flamectl.io.calibfile import load_calibration

        cal = load_calibration(config.cameras.rgbd.calibration, "rgbd")
        intr = cal.camera or robot.rgbd.read(2.0).intrinsics
        return intr, "eye-in-hand", ex["T_ee_rgbd"], "T_ee_cam"
    cam = robot.thermal[camera_name]
    mount = getattr(config.cameras, camera_name).mount
    if mount == "ee":
        return cam.intrinsics, "eye-in-hand", ex[f"T_ee_{camera_name}"], "T_ee_cam"
    T_arm_cam = invert(ex["T_body_arm"]) @ ex[f"T_body_{camera_name}"]
    return cam.intrinsics, "eye-to-hand", T_arm_cam, "T_arm_cam"


def collect_dataset(
    config: Any,
    camera_name: str,
    board: Board,
    out: Path,
    n_poses: int,
    *,
    seed: int | None = None,
    robot: Any = None,
    progress: Callable[[str], None] | None = None,
) -> CollectResult:
    """Record (or resume) a hand-eye dataset at ``out`` with ``n_poses`` poses.

    ``robot`` is an opened :class:`~flamectl.hardware.interfaces.Robot`; by default the config's
    robot is opened (the simulator unless the config names real backends) and closed afterwards.
    In the simulator the board is placed in the world at its nominal pose.
    """
    say = progress or (lambda _m: None)
    seed = 0 if seed is None else int(seed)
    own = robot is None
    if own:
        from flamectl.hardware.registry import open_robot

        robot = open_robot(config, seed=seed)
    try:
        intr, mode, T_x, _x_name = camera_setup(robot, config, camera_name)
        T_board_parent, parent = default_board_pose(board, mode)
        if robot.sim is not None and hasattr(robot.sim, "place_board"):
            place_sim_board(robot.sim, board, T_board_parent, parent, robot.extrinsics)
        out = Path(out)
        kind = "rgbd" if camera_name == "rgbd" else "thermal"
        plan_file = out / "plan.yaml"
        create_dataset(
            out,
            camera_name=camera_name,
            mode=mode,
            board=board,
            intrinsics=intr,
            planned=n_poses,
            seed=seed,
            extra={"board_parent": parent, "T_parent_board": T_board_parent.tolist()},
        )
        if plan_file.is_file():
            plan = [np.asarray(q, dtype=np.float64) for q in load_yaml_file(plan_file)["q"]]
        else:
            say(f"planning {n_poses} poses ({mode}, board on {parent}) ...")
            blocked = None
            if mode == "eye-in-hand" and "T_ee_nozzle" in robot.extrinsics:
                blocked = torch_mask(intr, invert(T_x) @ robot.extrinsics["T_ee_nozzle"])
            plan = plan_poses(
                robot.arm,
                intr,
                board,
                mode,
                T_board_parent,
                T_x,
                n_poses,
                seed=seed,
                distance_m=VIEW_DISTANCE_M[kind],
                q_seed=robot.arm.joint_positions(),
                blocked=blocked,
            )
            atomic_write_text(plan_file, yaml.safe_dump({"q": [q.tolist() for q in plan]}))
        ds = HandEyeDataset.open(out)
        done = ds.done_indices
        recorded = skipped = 0
        warnings: list[str] = []
        for i, q in enumerate(plan):
            if i in done:
                continue
            try:
                robot.arm.move_joints(q)
            except HardwareError as err:
                skipped += 1
                warnings.append(f"pose {i}: move failed ({err}); skipped")
                continue
            robot.clock.sleep(SETTLE_S)
            img = _grab(robot, camera_name)
            T_arm_ee = robot.arm.forward_kinematics()
            append_pose(out, i, img, T_arm_ee, robot.arm.joint_positions(), robot.clock.now())
            found = board.detect(to_gray8(img)[0]) is not None
            recorded += 1
            say(f"pose {i + 1}/{len(plan)}: recorded{'' if found else ' (board NOT found)'}")
            if not found:
                warnings.append(f"pose {i}: board not found in the image")
        return CollectResult(out, recorded, skipped, len(done), len(done) + recorded, warnings)
    finally:
        if own:
            robot.close()


def place_sim_board(
    world: Any, board: Board, T_parent_board: Array, parent: str, extrinsics: dict[str, Array]
) -> None:
    """Put the board into the simulated world (heated and printed) at its nominal pose; a board
    given in the arm frame is fixed in the world where the arm base stands now."""
    if parent == "arm":
        T_world_body = world.T_world_body()
        world.place_board(
            board, T_world_body @ extrinsics["T_body_arm"] @ T_parent_board, parent="world"
        )
    else:
        world.place_board(board, T_parent_board, parent=parent)
