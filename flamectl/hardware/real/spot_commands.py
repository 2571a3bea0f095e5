"""Spot walk commands and feedback, as pure functions on the SDK's real protobufs.

:func:`build_walk_command` (a trajectory goal in the odom frame), :func:`goal_in_odom`,
:func:`walk_progress` (arrival needs ``STATUS_STOPPED`` *and* ``FINAL_GOAL_STATUS_ACHIEVABLE`` and a
small remaining pose error: ``STATUS_AT_GOAL`` is a deprecated alias of ``STATUS_STOPPED``, which
also means "cannot reach"), :func:`health_from_state`. No network, no robot: tested offline.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flamectl.errors import HardwareError
from flamectl.hardware.interfaces import BaseHealth, Pose2D

log = logging.getLogger(__name__)

SPOT_EXTRA = "pip install 'flamectl[spot]'"
ODOM = "odom"
BODY = "body"
#: Body speeds below these count as standing still (m/s, rad/s).
STILL_LINEAR_MPS = 0.03
STILL_ANGULAR_RAD_S = 0.05


def import_bosdyn() -> Any:
    """Import bosdyn.client, or HardwareError naming the extra to install."""
    # gRPC's C core logs TLS handshake failures on stderr at INFO unless told otherwise.
    os.environ.setdefault("GRPC_VERBOSITY", "ERROR")
    try:
        import bosdyn.client
        import bosdyn.client.frame_helpers
        import bosdyn.client.math_helpers
        import bosdyn.client.robot_command
    except ImportError as err:
        msg = (
            "the Spot backend needs bosdyn-client, which is not installed: install the 'spot' "
            f"extra ({SPOT_EXTRA})"
        )
        raise HardwareError(msg) from err
    return bosdyn.client


# -- pure command building / feedback interpretation --------------------------------------------


def goal_in_odom(goal: Pose2D, snapshot: Any) -> tuple[float, float, float]:
    """An SE(2) goal as (x, y, yaw) in the odom frame.

    ``goal.frame`` is ``odom`` (returned as is) or ``body`` / ``flat_body``: then it is composed with
    the body's gravity-aligned pose in odom taken from the frame tree ``snapshot``
    (``bosdyn.api.FrameTreeSnapshot``).
    """
    if goal.frame == ODOM:
        return float(goal.x), float(goal.y), float(goal.yaw)
    if goal.frame not in (BODY, "flat_body"):
        msg = f"Spot goals must be in the odom or body frame, got {goal.frame!r}"
        raise HardwareError(msg)
    bosdyn = import_bosdyn()
    fh, mh = bosdyn.frame_helpers, bosdyn.math_helpers
    odom_T_body = fh.get_se2_a_tform_b(snapshot, fh.ODOM_FRAME_NAME, fh.BODY_FRAME_NAME)
    if odom_T_body is None:
        msg = "Spot frame tree has no odom → body transform"
        raise HardwareError(msg)
    odom_T_goal = odom_T_body * mh.SE2Pose(goal.x, goal.y, goal.yaw)
    return float(odom_T_goal.x), float(odom_T_goal.y), float(odom_T_goal.angle)


def build_walk_command(
    goal_odom: tuple[float, float, float],
    *,
    max_speed_mps: float,
    max_yaw_rate_rad_s: float,
    end_time_local_s: float,
    time_converter: Any,
) -> Any:
    """The ``RobotCommand`` walking to ``goal_odom`` = (x, y, yaw) in odom, speed-limited.

    ``end_time_local_s`` is the local wall-clock time (``time.time()``) by which the robot must
    stop trying; ``time_converter`` (``bosdyn.util.RobotTimeConverter``, from the time sync) turns
    it into robot time for the trajectory's ``end_time``.
    """
    bosdyn = import_bosdyn()
    from bosdyn.api import geometry_pb2
    from bosdyn.api.spot import robot_command_pb2 as spot_command_pb2

    builder = bosdyn.robot_command.RobotCommandBuilder
    limit = geometry_pb2.SE2VelocityLimit(
        max_vel=geometry_pb2.SE2Velocity(
            linear=geometry_pb2.Vec2(x=max_speed_mps, y=max_speed_mps), angular=max_yaw_rate_rad_s
        ),
        min_vel=geometry_pb2.SE2Velocity(
            linear=geometry_pb2.Vec2(x=-max_speed_mps, y=-max_speed_mps),
            angular=-max_yaw_rate_rad_s,
        ),
    )
    params = builder.mobility_params()
    params.vel_limit.CopyFrom(limit)
    params.locomotion_hint = spot_command_pb2.HINT_AUTO
    x, y, yaw = goal_odom
    cmd = builder.synchro_se2_trajectory_point_command(
        goal_x=x,
        goal_y=y,
        goal_heading=yaw,
        frame_name=bosdyn.frame_helpers.ODOM_FRAME_NAME,
        params=params,
    )
    request = cmd.synchronized_command.mobility_command.se2_trajectory_request
    request.end_time.CopyFrom(time_converter.robot_timestamp_from_local_secs(end_time_local_s))
    return cmd


@dataclass(frozen=True)
class ArrivalTolerance:
    """How close a stopped walk must end to its goal to count as arrived (m, rad)."""

    position_m: float = 0.10
    yaw_rad: float = 0.10


def walk_progress(
    feedback: Any,
    remaining: tuple[float, float] | None = None,
    tolerance: ArrivalTolerance = ArrivalTolerance(),
) -> tuple[bool, str | None]:
    """Interpret a ``RobotCommandFeedbackResponse`` of a walk: (arrived, failure reason or None).

    Arrived = the trajectory is ``STATUS_STOPPED`` (whose deprecated alias is ``STATUS_AT_GOAL``),
    the body settled, the final goal ``FINAL_GOAL_STATUS_ACHIEVABLE``, and the remaining
    (distance m, |yaw| rad) to the goal — ``remaining``, from the robot state — within
    ``tolerance``. ``STATUS_STOPPED`` alone also means "stopped short" (basic_command.proto), so a
    stop that is blocked or short of the goal is a failure, not an arrival (spot_wrapper's
    ``wrapper.py`` reads the same fields the same way).
    """
    from bosdyn.api import basic_command_pb2

    mobility = feedback.feedback.synchronized_feedback.mobility_command_feedback
    status = basic_command_pb2.RobotCommandFeedbackStatus
    if mobility.status != status.STATUS_PROCESSING:
        return False, f"command no longer processing ({status.Status.Name(mobility.status)})"
    traj = mobility.se2_trajectory_feedback
    fb = basic_command_pb2.SE2TrajectoryCommand.Feedback
    if traj.status != fb.STATUS_STOPPED or traj.body_movement_status != fb.BODY_STATUS_SETTLED:
        return False, None
    short = (
        ""
        if remaining is None
        else f" {remaining[0]:.2f} m / {math.degrees(remaining[1]):.0f}° short"
    )
    if traj.final_goal_status == fb.FINAL_GOAL_STATUS_BLOCKED:
        return False, f"blocked: the robot stopped{short} of the goal (FINAL_GOAL_STATUS_BLOCKED)"
    if traj.final_goal_status != fb.FINAL_GOAL_STATUS_ACHIEVABLE:
        name = fb.FinalGoalStatus.Name(traj.final_goal_status)
        return False, f"stopped{short} of the goal ({name})"
    if remaining is None:
        return False, "stopped, but the remaining pose error is unknown"
    dist_m, yaw_rad = remaining
    if dist_m > tolerance.position_m or yaw_rad > tolerance.yaw_rad:
        return False, (
            f"stopped{short} of the goal (tolerance {tolerance.position_m:.2f} m / "
            f"{math.degrees(tolerance.yaw_rad):.0f}°)"
        )
    return True, None


def remaining_to_goal(pose: Pose2D, goal_odom: tuple[float, float, float]) -> tuple[float, float]:
    """(distance m, |yaw error| rad) from an odom pose to an odom goal."""
    x, y, yaw = goal_odom
    return math.hypot(x - pose.x, y - pose.y), abs(math.remainder(yaw - pose.yaw, 2 * math.pi))


def T_from_se3(pose: Any) -> NDArray[np.float64]:
    """4×4 matrix of a ``math_helpers.SE3Pose``."""
    return np.asarray(pose.to_matrix(), dtype=np.float64)


def pose2d_from_T(T_odom_body: NDArray[np.float64]) -> Pose2D:
    """The planar body pose (x, y, yaw about +Z) in odom."""
    return Pose2D(
        float(T_odom_body[0, 3]),
        float(T_odom_body[1, 3]),
        math.atan2(float(T_odom_body[1, 0]), float(T_odom_body[0, 0])),
        ODOM,
    )


def health_from_state(
    robot_state: Any, *, keepalive_age_s: float, lease_ok: bool, walking: bool
) -> BaseHealth:
    """BaseHealth from a ``bosdyn.api.RobotState`` plus what the client knows itself."""
    from bosdyn.api import robot_state_pb2

    estopped = any(
        e.state == robot_state_pb2.EStopState.STATE_ESTOPPED for e in robot_state.estop_states
    )
    vel = robot_state.kinematic_state.velocity_of_body_in_odom
    lin = math.hypot(vel.linear.x, vel.linear.y)
    ang = abs(vel.angular.z)
    moving = walking or lin > STILL_LINEAR_MPS or ang > STILL_ANGULAR_RAD_S
    return BaseHealth(
        estop_engaged=estopped,
        estop_keepalive_age_s=keepalive_age_s,
        lease_ok=lease_ok,
        moving=moving,
    )
