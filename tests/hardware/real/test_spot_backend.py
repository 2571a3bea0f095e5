"""Spot backend: the real bosdyn protobufs, built and interpreted without a robot."""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from flamectl.errors import HardwareError
from flamectl.hardware.interfaces import Base, Pose2D

pytest.importorskip("bosdyn.client", reason="bosdyn-client (extra 'spot') not installed")

from bosdyn.api import basic_command_pb2, geometry_pb2, robot_command_pb2, robot_state_pb2
from bosdyn.api.spot import robot_command_pb2 as spot_command_pb2
from bosdyn.client import frame_helpers, math_helpers
from bosdyn.util import RobotTimeConverter, timestamp_to_sec

from flamectl.hardware.real import spot

pytestmark = [
    pytest.mark.timeout(60),
    pytest.mark.filterwarnings("ignore:read_binary is deprecated:DeprecationWarning"),
]

TRAJ_FB = basic_command_pb2.SE2TrajectoryCommand.Feedback


def _snapshot(
    x: float = 2.0, y: float = 1.0, z: float = 0.5, yaw: float = math.pi / 2, pitch: float = 0.0
):
    """A frame tree like Spot's: body at the root, odom below it (body_tform_odom)."""
    rot = math_helpers.Quat.from_yaw(yaw) * math_helpers.Quat.from_pitch(pitch)
    odom_T_body = math_helpers.SE3Pose(x, y, z, rot)
    snap = geometry_pb2.FrameTreeSnapshot()
    edges: dict[str, Any] = {}
    frame_helpers.add_edge_to_tree(
        edges, math_helpers.SE3Pose(0, 0, 0, math_helpers.Quat()).to_proto(), "", "body"
    )
    frame_helpers.add_edge_to_tree(edges, odom_T_body.inverse().to_proto(), "body", "odom")
    flat = math_helpers.SE3Pose(0, 0, 0, math_helpers.Quat.from_pitch(pitch).inverse())
    frame_helpers.add_edge_to_tree(edges, flat.to_proto(), "body", "flat_body")
    for name, edge in edges.items():
        snap.child_to_parent_edge_map[name].CopyFrom(edge)
    return snap


def _state(snapshot=None, vx: float = 0.0, estopped: bool = False) -> robot_state_pb2.RobotState:
    st = robot_state_pb2.RobotState()
    st.kinematic_state.transforms_snapshot.CopyFrom(snapshot or _snapshot())
    st.kinematic_state.velocity_of_body_in_odom.linear.x = vx
    e = st.estop_states.add()
    e.name = "hardware_estop"
    e.state = (
        robot_state_pb2.EStopState.STATE_ESTOPPED
        if estopped
        else robot_state_pb2.EStopState.STATE_NOT_ESTOPPED
    )
    return st


def _feedback(
    traj_status: int,
    body: int = TRAJ_FB.BODY_STATUS_MOVING,
    cmd_status: int | None = None,
    final: int = TRAJ_FB.FINAL_GOAL_STATUS_ACHIEVABLE,
):
    fb = robot_command_pb2.RobotCommandFeedbackResponse()
    mob = fb.feedback.synchronized_feedback.mobility_command_feedback
    mob.status = (
        basic_command_pb2.RobotCommandFeedbackStatus.STATUS_PROCESSING
        if cmd_status is None
        else cmd_status
    )
    mob.se2_trajectory_feedback.status = traj_status
    mob.se2_trajectory_feedback.body_movement_status = body
    mob.se2_trajectory_feedback.final_goal_status = final
    return fb


# -- pure functions on real protobufs ------------------------------------------------------------


def test_walk_command_content_frame_goal_end_time_and_speed_limit() -> None:
    skew_ns = 2_500_000_000  # robot clock 2.5 s ahead of ours
    converter = RobotTimeConverter(skew_ns)
    end_local = 1_700_000_000.25
    cmd = spot.build_walk_command(
        (1.5, -0.25, 0.3),
        max_speed_mps=0.5,
        max_yaw_rate_rad_s=0.8,
        end_time_local_s=end_local,
        time_converter=converter,
    )
    assert isinstance(cmd, robot_command_pb2.RobotCommand)
    mob = cmd.synchronized_command.mobility_command
    assert mob.WhichOneof("command") == "se2_trajectory_request"
    req = mob.se2_trajectory_request
    assert req.se2_frame_name == frame_helpers.ODOM_FRAME_NAME == "odom"
    (point,) = req.trajectory.points
    assert point.pose.position.x == pytest.approx(1.5)
    assert point.pose.position.y == pytest.approx(-0.25)
    assert point.pose.angle == pytest.approx(0.3)
    assert timestamp_to_sec(req.end_time) == pytest.approx(end_local + 2.5, abs=1e-6)
    params = spot_command_pb2.MobilityParams()
    assert mob.params.Unpack(params)
    assert params.vel_limit.max_vel.linear.x == pytest.approx(0.5)
    assert params.vel_limit.max_vel.linear.y == pytest.approx(0.5)
    assert params.vel_limit.max_vel.angular == pytest.approx(0.8)
    assert params.vel_limit.min_vel.linear.x == pytest.approx(-0.5)
    assert params.vel_limit.min_vel.angular == pytest.approx(-0.8)


def test_goal_in_body_is_converted_through_the_frame_tree() -> None:
    snap = _snapshot(x=2.0, y=1.0, yaw=math.pi / 2, pitch=0.1)  # a pitched body: flattened first
    x, y, yaw = spot.goal_in_odom(Pose2D(1.0, 0.0, 0.0, "body"), snap)
    assert (x, y) == pytest.approx((2.0, 2.0), abs=1e-9)  # 1 m ahead of a body facing +y
    assert yaw == pytest.approx(math.pi / 2)
    x, y, yaw = spot.goal_in_odom(Pose2D(0.0, 0.5, math.pi / 2, "body"), snap)
    assert (x, y) == pytest.approx((1.5, 1.0), abs=1e-9)
    assert abs(math.remainder(yaw - math.pi, 2 * math.pi)) < 1e-9
    assert spot.goal_in_odom(Pose2D(3.0, 4.0, 0.5, "odom"), snap) == (3.0, 4.0, 0.5)
    with pytest.raises(HardwareError, match="odom or body"):
        spot.goal_in_odom(Pose2D(0, 0, 0, "vision"), snap)


def test_walk_progress_reads_the_feedback() -> None:
    at_goal = (0.01, 0.01)
    assert spot.walk_progress(_feedback(TRAJ_FB.STATUS_GOING_TO_GOAL), at_goal) == (False, None)
    moving = _feedback(TRAJ_FB.STATUS_AT_GOAL, TRAJ_FB.BODY_STATUS_MOVING)
    assert spot.walk_progress(moving, at_goal) == (False, None)
    settled = _feedback(TRAJ_FB.STATUS_STOPPED, TRAJ_FB.BODY_STATUS_SETTLED)
    assert spot.walk_progress(settled, at_goal) == (True, None)
    overridden = basic_command_pb2.RobotCommandFeedbackStatus.STATUS_COMMAND_OVERRIDDEN
    arrived, failure = spot.walk_progress(
        _feedback(TRAJ_FB.STATUS_GOING_TO_GOAL, cmd_status=overridden), at_goal
    )
    assert not arrived
    assert "STATUS_COMMAND_OVERRIDDEN" in failure


def test_a_blocked_or_short_stop_is_not_arrived() -> None:
    """STATUS_AT_GOAL is STATUS_STOPPED, which also means "stopped short" (issue #18)."""
    blocked = _feedback(
        TRAJ_FB.STATUS_AT_GOAL, TRAJ_FB.BODY_STATUS_SETTLED, final=TRAJ_FB.FINAL_GOAL_STATUS_BLOCKED
    )
    arrived, failure = spot.walk_progress(blocked, (0.8, 0.0))
    assert not arrived
    assert "blocked" in failure and "0.80 m" in failure
    # achievable, but the body stopped 0.4 m away: not arrived either
    short = _feedback(TRAJ_FB.STATUS_STOPPED, TRAJ_FB.BODY_STATUS_SETTLED)
    arrived, failure = spot.walk_progress(short, (0.4, 0.0))
    assert not arrived and "0.40 m" in failure
    arrived, failure = spot.walk_progress(short, (0.0, 0.5))  # facing the wrong way
    assert not arrived and "29°" in failure
    unknown = _feedback(
        TRAJ_FB.STATUS_STOPPED, TRAJ_FB.BODY_STATUS_SETTLED, final=TRAJ_FB.FINAL_GOAL_STATUS_UNKNOWN
    )
    assert not spot.walk_progress(unknown, (0.0, 0.0))[0]
    tol = spot.ArrivalTolerance(position_m=0.5, yaw_rad=0.6)
    assert spot.walk_progress(short, (0.4, 0.5), tol) == (True, None)


def test_health_and_pose_from_robot_state() -> None:
    h = spot.health_from_state(_state(), keepalive_age_s=0.2, lease_ok=True, walking=False)
    assert (h.estop_engaged, h.lease_ok, h.moving, h.estop_keepalive_age_s) == (
        False,
        True,
        False,
        0.2,
    )
    h = spot.health_from_state(
        _state(vx=0.3, estopped=True), keepalive_age_s=0.2, lease_ok=False, walking=False
    )
    assert h.estop_engaged and h.moving and not h.lease_ok
    assert spot.health_from_state(_state(), keepalive_age_s=0, lease_ok=True, walking=True).moving
    T = spot.T_from_se3(frame_helpers.get_a_tform_b(_snapshot(), "odom", "body"))
    p = spot.pose2d_from_T(T)
    assert (p.x, p.y, p.yaw, p.frame) == pytest.approx((2.0, 1.0, math.pi / 2, "odom"))
    assert T[2, 3] == pytest.approx(0.5)


# -- credentials -------------------------------------------------------------------------------


def test_credentials_from_environment_first(tmp_path: Path) -> None:
    env = {spot.ENV_USERNAME: "user", spot.ENV_PASSWORD: "s3cret"}
    creds = spot.load_credentials(tmp_path / "absent", env)
    assert (creds.username, creds.password, creds.source) == ("user", "s3cret", "environment")
    assert "s3cret" not in repr(creds)


def test_credentials_file_must_be_owner_only(tmp_path: Path) -> None:
    f = tmp_path / "spot.cred"
    f.write_text("# spot login\nusername: admin\npassword: 'pa:ss=word'\n")
    f.chmod(0o600)
    creds = spot.load_credentials(f, {})
    assert (creds.username, creds.password) == ("admin", "pa:ss=word")
    for mode in (0o640, 0o604, 0o620):
        f.chmod(mode)
        with pytest.raises(HardwareError, match="chmod 600") as exc:
            spot.load_credentials(f, {})
        assert "pa:ss" not in str(exc.value)
    f.chmod(0o600)
    f.write_text("username: admin\n")
    with pytest.raises(HardwareError, match="needs 'username"):
        spot.load_credentials(f, {})
    with pytest.raises(HardwareError, match="BOSDYN_CLIENT_USERNAME"):
        spot.load_credentials(None, {})


# -- the backend against test doubles of the SDK clients -----------------------------------------


class FakeCommandClient:
    def __init__(self, feedback: list[Any]) -> None:
        self.commands: list[Any] = []
        self.feedback = feedback

    def robot_command(self, command: Any, timeout: float | None = None, **kw: Any) -> int:
        self.commands.append(command)
        return len(self.commands)

    def robot_command_feedback(self, cmd_id: int, timeout: float | None = None) -> Any:
        return self.feedback.pop(0) if len(self.feedback) > 1 else self.feedback[0]


class FakeRobot:
    def __init__(self) -> None:
        self.calls: list[str] = []
        self.powered = False
        self.time_sync = SimpleNamespace(
            get_robot_time_converter=lambda **kw: RobotTimeConverter(0)
        )

    def is_powered_on(self, timeout: float | None = None) -> bool:
        return self.powered

    def power_on(self, timeout_sec: float = 20, update_frequency: float = 1.0) -> None:
        self.calls.append("power_on")
        self.powered = True

    def power_off(
        self, cut_immediately: bool = False, timeout_sec: float = 20, update_frequency: float = 1.0
    ) -> None:
        self.calls.append(f"power_off(cut_immediately={cut_immediately})")

    def stop_time_sync(self) -> None:
        self.calls.append("stop_time_sync")


class FakeKeepAlive:
    def __init__(self, log: list[str], name: str) -> None:
        self.log, self.name = log, name
        self.last_ok = time.monotonic()
        self.lease_wallet = SimpleNamespace(get_lease=lambda: object())

    def is_alive(self) -> bool:
        return True

    def shutdown(self) -> None:
        self.log.append(f"{self.name}.shutdown")


def _base(feedback: list[Any], walk_timeout_s: float = 5.0, end_pose=None):
    """A SpotBase on fakes; once the feedback is used up the body is at ``end_pose`` (x, y, yaw)."""
    robot = FakeRobot()
    cmd = FakeCommandClient(feedback)

    def get_robot_state(timeout=None):
        if end_pose is not None and len(cmd.feedback) <= 1 and cmd.commands:
            x, y, yaw = end_pose
            return _state(_snapshot(x=x, y=y, yaw=yaw))
        return _state()

    state = SimpleNamespace(get_robot_state=get_robot_state)
    clients = spot.SpotClients(
        robot=robot,
        command=cmd,
        state=state,
        estop_keepalive=FakeKeepAlive(robot.calls, "estop"),
        lease_keepalive=FakeKeepAlive(robot.calls, "lease"),
    )
    section = SimpleNamespace(
        max_speed_mps=0.4, walk_timeout_s=walk_timeout_s, max_yaw_rate_rad_s=0.7
    )
    base = spot.SpotBase(clients, section, "spot-test")
    base.feedback_period_s = 0.01
    return base, robot, cmd


def test_walk_to_body_goal_sends_odom_command_and_blocks_until_settled() -> None:
    fb = [
        _feedback(TRAJ_FB.STATUS_GOING_TO_GOAL),
        _feedback(TRAJ_FB.STATUS_NEAR_GOAL),
        _feedback(TRAJ_FB.STATUS_AT_GOAL, TRAJ_FB.BODY_STATUS_SETTLED),
    ]
    base, _, cmd = _base(fb, end_pose=(2.0, 2.0, math.pi / 2))
    assert isinstance(base, Base)
    t0 = time.time()
    base.walk_to(Pose2D(1.0, 0.0, 0.0, "body"))
    (sent,) = cmd.commands
    req = sent.synchronized_command.mobility_command.se2_trajectory_request
    assert req.se2_frame_name == "odom"
    assert req.trajectory.points[0].pose.position.x == pytest.approx(2.0)
    assert req.trajectory.points[0].pose.position.y == pytest.approx(2.0)
    assert timestamp_to_sec(req.end_time) == pytest.approx(t0 + 5.0, abs=1.0)
    assert not fb[1:]  # all feedback consumed
    assert not base.health().moving


def test_walk_to_times_out_and_stops() -> None:
    base, _, cmd = _base([_feedback(TRAJ_FB.STATUS_GOING_TO_GOAL)])
    with pytest.raises(HardwareError, match=r"timed out after 0.2 s"):
        base.walk_to(Pose2D(1.0, 0.0, 0.0, "odom"), timeout_s=0.2)
    assert cmd.commands[-1].full_body_command.HasField("stop_request")


def test_walk_to_reports_an_overridden_command() -> None:
    overridden = basic_command_pb2.RobotCommandFeedbackStatus.STATUS_COMMAND_OVERRIDDEN
    base, _, _ = _base([_feedback(TRAJ_FB.STATUS_GOING_TO_GOAL, cmd_status=overridden)])
    with pytest.raises(HardwareError, match="OVERRIDDEN"):
        base.walk_to(Pose2D(1.0, 0.0, 0.0))


def test_pose_health_and_close_order() -> None:
    base, robot, _ = _base([_feedback(TRAJ_FB.STATUS_AT_GOAL, TRAJ_FB.BODY_STATUS_SETTLED)])
    p = base.pose()
    assert (p.x, p.y, p.yaw) == pytest.approx((2.0, 1.0, math.pi / 2))
    assert np.allclose(base.T_odom_body()[:3, 3], [2.0, 1.0, 0.5])
    h = base.health()
    assert h.lease_ok and not h.estop_engaged and h.estop_keepalive_age_s < 1.0
    base._ensure_powered()
    base.close()
    base.close()  # idempotent
    # powered off (sit, then cut) while the E-stop and lease are still alive, then released
    assert robot.calls == [
        "power_on",
        "power_off(cut_immediately=False)",
        "lease.shutdown",
        "estop.shutdown",
        "stop_time_sync",
    ]


# -- opening ------------------------------------------------------------------------------------


def test_unreachable_robot_is_one_line_within_seconds() -> None:
    section = SimpleNamespace(
        hostname="127.0.0.1", connect_timeout_s=2.0, estop_timeout_s=2.0, credentials_file=None
    )
    t0 = time.monotonic()
    with pytest.raises(HardwareError, match=r"^Spot at 127\.0\.0\.1") as exc:
        spot.open_base(section, None)
    assert time.monotonic() - t0 < 6.0
    assert "\n" not in str(exc.value)


def test_missing_sdk_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "bosdyn.client", None)
    with pytest.raises(HardwareError, match=r"flamectl\[spot\]"):
        spot.import_bosdyn()


def test_grpc_is_quiet() -> None:
    spot.import_bosdyn()
    assert os.environ.get("GRPC_VERBOSITY")


# -- keep-alives through their public hooks ----------------------------------------------------


def test_estop_monitor_reads_the_public_status_queue() -> None:
    import queue

    from bosdyn.client.estop import EstopKeepAlive

    S = EstopKeepAlive.KeepAliveStatus
    ka = SimpleNamespace(status_queue=queue.Queue())
    mon = spot.EstopMonitor(ka)
    try:
        assert mon.last_ok is None
        ka.status_queue.put((S.OK, ""))
        deadline = time.monotonic() + 2.0
        while mon.last_ok is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert mon.last_ok is not None and not mon.disabled
        ka.status_queue.put((S.ERROR, "RPC took longer than 5.00 seconds"))
        ka.status_queue.put((S.DISABLED, "endpoint unknown\nmore"))
        while not mon.disabled and time.monotonic() < deadline:
            time.sleep(0.01)
        assert mon.disabled and mon.last_error == "endpoint unknown"
    finally:
        mon.shutdown()
    base, _, _ = _base([_feedback(TRAJ_FB.STATUS_GOING_TO_GOAL)])
    base.c.estop_mode, base.c.estop_monitor = "own", mon
    assert base.health().estop_keepalive_age_s == math.inf  # a disabled endpoint guards nothing


def test_lease_monitor_failure_callback_means_no_lease() -> None:
    base, _, _ = _base([_feedback(TRAJ_FB.STATUS_GOING_TO_GOAL)])
    assert base.health().lease_ok
    base.c.lease_monitor = spot.LeaseMonitor()
    base.c.lease_monitor.on_failure(RuntimeError("LeaseUseError: STATUS_OLDER"))
    assert not base.health().lease_ok
    assert "STATUS_OLDER" in base.c.lease_monitor.last_error
