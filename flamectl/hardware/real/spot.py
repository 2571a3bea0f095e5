"""Boston Dynamics Spot through bosdyn-client (extra ``spot``: ``pip install 'flamectl[spot]'``).

Opening (:func:`open_base`): reach the robot (robot-id, no login needed) → credentials → login →
time sync → E-stop → body lease with ``LeaseKeepAlive``. The motors are powered on by the first
:meth:`SpotBase.stand` (never by merely opening), and powered off safely (sit, then cut) by
:meth:`SpotBase.close` if flamectl powered them on.

E-stop (``base.estop``): by default (``operator``) flamectl never touches the robot's E-stop
configuration: it requires an operator E-stop (the tablet's, or a dedicated E-stop) to be configured
and not engaged, as the vendor's arm examples do (spot-sdk ``python/examples/arm_simple/
arm_simple.py``: ``assert not robot.is_estopped()``, "Please use an external E-Stop client").
With ``estop: own`` flamectl registers its own endpoint *into* the active configuration
(``EstopEndpoint.register``, leaving the other endpoints as they are), checks in every
``estop_checkin_interval_s`` with the vendor's default RPC timeout (the endpoint timeout,
``estop_timeout_s``, ≥ 5 s by default as in ``bosdyn/client/estop.py``) and deregisters it on close.
``force_simple_setup()``, which replaces the whole configuration (the operator's E-stop included), is
never called.

Keep-alives are watched through their public hooks: ``EstopKeepAlive.status_queue`` (OK / ERROR /
DISABLED per check-in) and ``LeaseKeepAlive(on_failure_callback=...)`` plus the lease wallet, which
the SDK marks as not ours when the robot reports the lease taken.

``base.read_only`` (what ``flamectl hw check`` uses unless ``--full``): reach, log in, sync time and
read the state — no lease, no E-stop endpoint, no power.

The emulator (``flamectl emulate spot``) is reached through ``base.port`` and ``base.certificate``:
the SDK's ``update_secure_channel_port`` and ``create_standard_sdk(cert_resource_glob=...)``.

Credentials never come from the config file: ``BOSDYN_CLIENT_USERNAME`` / ``BOSDYN_CLIENT_PASSWORD``
(the SDK's variables), else ``base.credentials_file``, which must be readable by its owner only
(``chmod 600``) and holds ``username: ...`` and ``password: ...`` lines. Secrets are never logged.

Command building and feedback interpretation are pure functions (:func:`build_walk_command`,
:func:`goal_in_odom`, :func:`walk_progress`, :func:`health_from_state`) on the SDK's real protobufs.
"""

from __future__ import annotations

import logging
import math
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flamectl.errors import HardwareError
from flamectl.hardware.interfaces import BaseHealth, Pose2D

log = logging.getLogger(__name__)

SPOT_EXTRA = "pip install 'flamectl[spot]'"
ENV_USERNAME = "BOSDYN_CLIENT_USERNAME"
ENV_PASSWORD = "BOSDYN_CLIENT_PASSWORD"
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


# -- credentials -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Credentials:
    """Spot login. The password never appears in ``repr`` (nor in logs)."""

    username: str
    password: str = field(repr=False)
    source: str = "environment"


def load_credentials(
    credentials_file: Path | None = None, environ: dict[str, str] | None = None
) -> Credentials:
    """Credentials from the environment, else from an owner-only file; HardwareError otherwise.

    The reading and permission checks are :mod:`flamectl.config.credentials`' (one implementation);
    the password is registered there so the log filter and trial snapshots redact it.
    """
    from flamectl.config.credentials import CredentialsError, load_spot_credentials, register_secret

    try:
        creds = load_spot_credentials(credentials_file, environ)
    except CredentialsError as err:
        raise HardwareError(str(err)) from err
    password = creds.password.reveal()
    register_secret(password)
    return Credentials(creds.username, password, creds.source)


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


# -- keep-alives watched through their public hooks ---------------------------------------------


class EstopMonitor:
    """Stamps every OK an ``EstopKeepAlive`` puts on its public ``status_queue`` (a thread).

    ``last_ok`` is the monotonic time of the last successful check-in; ``last_error`` the last
    ERROR/DISABLED message (DISABLED: the endpoint is gone, no further check-ins).
    """

    def __init__(self, keepalive: Any) -> None:
        self.keepalive = keepalive
        self.last_ok: float | None = None
        self.last_error: str | None = None
        self.disabled = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="spot-estop-monitor", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        import queue

        from bosdyn.client.estop import EstopKeepAlive

        ok = EstopKeepAlive.KeepAliveStatus.OK
        disabled = EstopKeepAlive.KeepAliveStatus.DISABLED
        while not self._stop.is_set():
            try:
                status, msg = self.keepalive.status_queue.get(timeout=0.1)
            except queue.Empty:
                continue
            if status == ok:
                self.last_ok = time.monotonic()
            else:
                self.last_error = str(msg).splitlines()[0] if msg else str(status)
                self.disabled = self.disabled or status == disabled

    def mark_ok(self) -> None:
        self.last_ok = time.monotonic()

    def shutdown(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)


class LeaseMonitor:
    """Records ``LeaseKeepAlive``'s ``on_failure_callback`` (a failed RetainLease)."""

    def __init__(self) -> None:
        self.failures = 0
        self.last_error: str | None = None
        self.last_failure: float | None = None

    def on_failure(self, err: BaseException) -> None:
        self.failures += 1
        self.last_failure = time.monotonic()
        self.last_error = f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
        log.warning("Spot lease keep-alive failed: %s", self.last_error)


# -- the backend -------------------------------------------------------------------------------


@dataclass
class SpotClients:
    """What :class:`SpotBase` talks to (real SDK objects, or test doubles).

    ``estop_mode``: ``operator`` (an external E-stop guards the robot; flamectl holds no endpoint),
    ``own`` (``estop_endpoint`` / ``estop_keepalive`` are flamectl's) or ``none`` (read-only).
    """

    robot: Any
    command: Any
    state: Any
    lease: Any = None
    estop_endpoint: Any = None
    estop_keepalive: Any = None
    lease_keepalive: Any = None
    estop_monitor: Any = None
    lease_monitor: Any = None
    estop_mode: str = "operator"


class SpotBase:
    """The :class:`~flamectl.hardware.interfaces.Base` on a real Spot."""

    def __init__(self, clients: SpotClients, section: Any, hostname: str = "spot") -> None:
        self.c = clients
        self.hostname = hostname
        self.max_speed_mps = float(section.max_speed_mps)
        self.max_yaw_rate_rad_s = float(getattr(section, "max_yaw_rate_rad_s", 1.0))
        self.walk_timeout_s = float(section.walk_timeout_s)
        self.rpc_timeout_s = float(getattr(section, "rpc_timeout_s", 2.0))
        self.lease_interval_s = float(getattr(section, "lease_interval_s", 0.5))
        self.power_off_on_close = bool(getattr(section, "power_off_on_close", True))
        self.arrival = ArrivalTolerance(
            float(getattr(section, "arrival_tolerance_m", 0.10)),
            float(getattr(section, "arrival_tolerance_rad", 0.10)),
        )
        self.feedback_period_s = 0.1
        self._walking = False
        self._powered_by_us = False
        self._closed = False
        self._state_ok_at: float | None = None
        self._lock = threading.RLock()

    @property
    def read_only(self) -> bool:
        return self.c.lease_keepalive is None

    # -- state ------------------------------------------------------------------------------
    def _call(self, what: str, fn: Any, *args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except HardwareError:
            raise
        except Exception as err:
            from bosdyn.client.exceptions import TimedOutError, UnableToConnectToRobotError

            if isinstance(err, TimedOutError | UnableToConnectToRobotError):
                msg = f"Spot {self.hostname}: no answer while {what} ({type(err).__name__}): comms lost?"
            else:
                first = str(err).splitlines()[0] if str(err) else ""
                msg = f"Spot {self.hostname}: {what} failed: {type(err).__name__}: {first}"
            raise HardwareError(msg) from err

    def robot_state(self) -> Any:
        st = self._call(
            "reading the robot state", self.c.state.get_robot_state, timeout=self.rpc_timeout_s
        )
        self._state_ok_at = time.monotonic()
        return st

    def frame_tree(self) -> Any:
        """The current ``FrameTreeSnapshot`` (odom, vision, body, flat_body, feet, ...)."""
        return self.robot_state().kinematic_state.transforms_snapshot

    def T_a_b(self, frame_a: str, frame_b: str, snapshot: Any = None) -> NDArray[np.float64]:
        """``T_a_b`` between two frames of the frame tree, shape (4, 4)."""
        from bosdyn.client.frame_helpers import get_a_tform_b

        snap = self.frame_tree() if snapshot is None else snapshot
        pose = get_a_tform_b(snap, frame_a, frame_b)
        if pose is None:
            msg = f"Spot frame tree has no transform {frame_a} → {frame_b}"
            raise HardwareError(msg)
        return T_from_se3(pose)

    def T_odom_body(self) -> NDArray[np.float64]:
        return self.T_a_b(ODOM, BODY)

    def pose(self) -> Pose2D:
        return pose2d_from_T(self.T_odom_body())

    def _keepalive_age_s(self) -> float:
        """Seconds since the E-stop guarding the robot was last known alive.

        Own endpoint: since its keep-alive's last OK check-in. Operator E-stop: since the robot
        state (whose ``estop_states`` the robot derives from the operator endpoint's own timeout)
        was last read.
        """
        if self.c.estop_mode == "own":
            mon = self.c.estop_monitor
            last = None if mon is None or mon.disabled else mon.last_ok
        else:
            last = self._state_ok_at
        return math.inf if last is None else max(0.0, time.monotonic() - last)

    def _lease_ok(self) -> bool:
        ka = self.c.lease_keepalive
        if ka is None or not ka.is_alive():
            return False
        mon = self.c.lease_monitor
        if mon is not None and mon.failures:
            return False
        try:
            ka.lease_wallet.get_lease()
        except Exception:
            return False
        return True

    def health(self) -> BaseHealth:
        state = self.robot_state()
        return health_from_state(
            state,
            keepalive_age_s=self._keepalive_age_s(),
            lease_ok=self._lease_ok(),
            walking=self._walking,
        )

    def motor_power_on(self) -> bool:
        from bosdyn.api import robot_state_pb2

        on = robot_state_pb2.PowerState.MOTOR_POWER_STATE_ON
        return bool(self.robot_state().power_state.motor_power_state == on)

    def _require_control(self, what: str) -> None:
        if self.read_only:
            msg = f"Spot {self.hostname}: opened read-only (no lease): cannot {what}"
            raise HardwareError(msg)

    # -- motion -----------------------------------------------------------------------------
    def _ensure_powered(self) -> None:
        robot = self.c.robot
        if self._call("reading the power state", robot.is_powered_on, timeout=self.rpc_timeout_s):
            return
        log.info("Spot %s: powering on the motors", self.hostname)
        self._call("powering on", robot.power_on, timeout_sec=20, update_frequency=10.0)
        self._powered_by_us = True

    def stand(self) -> None:
        from bosdyn.client.robot_command import blocking_stand

        with self._lock:
            self._require_control("stand")
            self._ensure_powered()
            self._call(
                "standing up", blocking_stand, self.c.command, timeout_sec=10, update_frequency=10.0
            )

    def sit(self) -> None:
        from bosdyn.client.robot_command import blocking_sit

        with self._lock:
            self._require_control("sit")
            self._call(
                "sitting down", blocking_sit, self.c.command, timeout_sec=10, update_frequency=10.0
            )

    def probe_motion(self) -> str:
        """``hw check --full``: stand up, then sit down (powering on if needed)."""
        t0 = time.monotonic()
        self.stand()
        self.sit()
        return f"stand + sit ok ({time.monotonic() - t0:.1f} s)"

    def walk_to(self, goal: Pose2D, timeout_s: float | None = None) -> None:
        """Walk to an SE(2) goal (odom, or body: converted through the frame tree) and block."""
        timeout = self.walk_timeout_s if timeout_s is None else float(timeout_s)
        with self._lock:
            self._require_control("walk")
            goal_odom = goal_in_odom(goal, self.frame_tree() if goal.frame != ODOM else None)
            converter = self._call(
                "time sync",
                self.c.robot.time_sync.get_robot_time_converter,
                timesync_timeout_sec=1.0,
            )
            cmd = build_walk_command(
                goal_odom,
                max_speed_mps=self.max_speed_mps,
                max_yaw_rate_rad_s=self.max_yaw_rate_rad_s,
                end_time_local_s=time.time() + timeout,
                time_converter=converter,
            )
            cmd_id = self._call(
                "sending the walk command",
                self.c.command.robot_command,
                cmd,
                timeout=self.rpc_timeout_s,
            )
            self._walking = True
            try:
                self._wait_walk(cmd_id, goal_odom, timeout)
            finally:
                self._walking = False

    def _wait_walk(
        self, cmd_id: Any, goal_odom: tuple[float, float, float], timeout_s: float
    ) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            fb = self._call(
                "reading walk feedback",
                self.c.command.robot_command_feedback,
                cmd_id,
                timeout=self.rpc_timeout_s,
            )
            remaining = remaining_to_goal(self.pose(), goal_odom)
            arrived, failure = walk_progress(fb, remaining, self.arrival)
            if arrived:
                return
            if failure is not None:
                self._stop_quietly()
                msg = f"Spot {self.hostname}: walk to {_fmt_goal(goal_odom)} failed: {failure}"
                raise HardwareError(msg)
            if time.monotonic() >= deadline:
                self._stop_quietly()
                msg = f"Spot {self.hostname}: walk to {_fmt_goal(goal_odom)} timed out after {timeout_s:g} s"
                raise HardwareError(msg)
            time.sleep(self.feedback_period_s)

    def stop(self) -> None:
        from bosdyn.client.robot_command import RobotCommandBuilder

        if self._closed or self.read_only:
            return
        if not self._lease_ok():
            # someone else holds the robot now (the tablet took it): our stop would be refused,
            # and the robot obeys its new holder
            log.warning("Spot %s: lease lost, not sending stop", self.hostname)
            return
        self._call(
            "stopping",
            self.c.command.robot_command,
            RobotCommandBuilder.stop_command(),
            timeout=self.rpc_timeout_s,
        )

    def _stop_quietly(self) -> None:
        try:
            self.stop()
        except HardwareError:
            log.warning("Spot %s: stop command failed", self.hostname, exc_info=True)

    # -- shutdown ---------------------------------------------------------------------------
    def close(self) -> None:
        """Stop, power off safely (sit, then cut) if we powered on, return the lease, end our E-stop."""
        with self._lock:
            if self._closed:
                return
            errors: list[BaseException] = []
            if self._powered_by_us and self.power_off_on_close:
                self._stop_quietly()
                try:
                    self._call(
                        "powering off",
                        self.c.robot.power_off,
                        cut_immediately=False,
                        timeout_sec=20,
                        update_frequency=10.0,
                    )
                except HardwareError as err:
                    log.error("%s", err)
                    errors.append(err)
            self._settle_if_our_estop_holds_it_up()
            self._closed = True
            _release(self.c, self.hostname)
            if errors:
                raise errors[0]

    def _settle_if_our_estop_holds_it_up(self) -> None:
        """With ``estop: own`` and the motors still on, our endpoint's end would cut them.

        The robot refuses to deregister an endpoint while the motors are on, and an endpoint that
        stops checking in cuts the power: so, as the vendor's E-stop clients do when they quit,
        check in SETTLE_THEN_CUT first (the robot sits, then powers off).
        """
        ka = self.c.estop_keepalive
        if self.c.estop_mode != "own" or ka is None:
            return
        try:
            if not self.motor_power_on():
                return
            log.warning(
                "Spot %s: flamectl's E-stop is the robot's; leaving it: settle then cut",
                self.hostname,
            )
            ka.settle_then_cut()
            deadline = time.monotonic() + 15.0
            while self.motor_power_on() and time.monotonic() < deadline:
                time.sleep(0.1)
        except Exception as err:
            log.error("Spot %s: settle-then-cut on close failed: %s", self.hostname, err)


def _fmt_goal(goal: tuple[float, float, float]) -> str:
    return f"(x={goal[0]:.2f} m, y={goal[1]:.2f} m, yaw={math.degrees(goal[2]):.0f}°) in odom"


# -- opening -----------------------------------------------------------------------------------


def _explain(err: BaseException, host: str, step: str) -> HardwareError:
    """One line for an SDK error at a step of opening."""
    from bosdyn.client import exceptions as ex
    from bosdyn.client import time_sync
    from bosdyn.client.auth import InvalidLoginError
    from bosdyn.client.lease import ResourceAlreadyClaimedError

    if isinstance(err, ex.UnknownDnsNameError):
        msg = f"Spot hostname {host!r} does not resolve (check base.hostname)"
    elif isinstance(err, ex.TimedOutError):
        msg = f"Spot at {host} did not answer in time ({step}): robot off or not on its network?"
    elif isinstance(err, ex.UnableToConnectToRobotError):
        msg = f"Spot at {host} unreachable (robot off, wrong base.hostname, or not on its network)"
    elif (
        isinstance(err, ex.ProxyConnectionError | ex.PersistentRpcError)
        and step == "reaching the robot"
    ):
        msg = f"Spot at {host} unreachable: {type(err).__name__} (is base.hostname the robot?)"
    elif isinstance(err, time_sync.TimeSyncError):
        msg = f"Spot at {host}: time sync not established ({type(err).__name__}): check the network"
    elif isinstance(err, InvalidLoginError):
        msg = f"Spot at {host} refused the login (check {ENV_USERNAME} / {ENV_PASSWORD})"
    elif isinstance(err, ResourceAlreadyClaimedError):
        msg = (
            f"Spot at {host}: the body lease is held by another client (the tablet?); release it "
            "or set base.take_lease: true"
        )
    elif isinstance(err, OSError) and step == "loading the robot certificate":
        msg = f"Spot: base.certificate: {err}"
    else:
        first = str(err).splitlines()[0] if str(err) else ""
        msg = f"Spot at {host}: {step} failed: {type(err).__name__}: {first}"
    return HardwareError(msg)


def check_operator_estop(
    estop_client: Any, host: str, timeout: float, own_ids: tuple[str, ...] = ()
) -> None:
    """HardwareError unless an E-stop guards the robot and nothing is engaged.

    Without an endpoint of ours (``own_ids`` empty) another one — the operator's — must be
    configured; with ours, ours is the E-stop (as the vendor's ``estop_nogui`` example is).

    The vendor's application examples refuse to run on an E-stopped robot and ask for an external
    E-stop client (spot-sdk ``python/examples/arm_simple/arm_simple.py``); the robot's own state is
    ``GetEstopSystemStatus`` (``estop.proto``): its stop level and each endpoint's.
    """
    from bosdyn.api import estop_pb2

    status = estop_client.get_status(timeout=timeout)
    others = [e for e in status.endpoints if e.endpoint.unique_id not in own_ids]
    if not others and not own_ids:
        msg = (
            f"Spot at {host}: no operator E-stop is configured — run the tablet's E-stop (or a "
            "dedicated E-stop) first; flamectl never replaces the robot's E-stop configuration "
            "(base.estop: own adds flamectl's endpoint to it)"
        )
        raise HardwareError(msg)
    if status.stop_level != estop_pb2.ESTOP_LEVEL_NONE:
        engaged = [
            e.endpoint.name or e.endpoint.unique_id
            for e in status.endpoints
            if e.stop_level != estop_pb2.ESTOP_LEVEL_NONE
        ]
        level = estop_pb2.EstopStopLevel.Name(status.stop_level)
        who = ", ".join(engaged) if engaged else "the robot"
        msg = f"Spot at {host}: the E-stop is engaged ({level} by {who}): release it first"
        raise HardwareError(msg)


def _register_own_estop(clients: SpotClients, estop_client: Any, section: Any) -> None:
    """Add flamectl's endpoint to the active configuration and keep it checked in."""
    from bosdyn.client.estop import EstopEndpoint, EstopKeepAlive

    timeout_s = float(section.estop_timeout_s)
    endpoint = EstopEndpoint(estop_client, "flamectl", timeout_s)
    config = estop_client.get_config()
    endpoint.register(config.unique_id)  # into the existing configuration, others kept
    clients.estop_endpoint = endpoint
    keepalive = EstopKeepAlive(
        endpoint,
        rpc_timeout_seconds=None,  # the vendor's default: as long as the endpoint's timeout
        rpc_interval_seconds=float(getattr(section, "estop_checkin_interval_s", 0.5)),
    )
    clients.estop_keepalive = keepalive
    clients.estop_monitor = EstopMonitor(keepalive)
    keepalive.allow()  # raises if the check-in fails
    clients.estop_monitor.mark_ok()


def connect(section: Any) -> SpotClients:
    """Log in, sync time, check (or register) the E-stop and take the lease; never power on.

    ``section.read_only``: stop after the time sync (no E-stop endpoint, no lease).
    """
    bosdyn = import_bosdyn()
    from bosdyn.client.estop import EstopClient
    from bosdyn.client.lease import LeaseClient
    from bosdyn.client.robot_command import RobotCommandClient
    from bosdyn.client.robot_id import RobotIdClient
    from bosdyn.client.robot_state import RobotStateClient

    timeout = float(getattr(section, "connect_timeout_s", 5.0))
    read_only = bool(getattr(section, "read_only", False))
    mode = "none" if read_only else str(getattr(section, "estop", "operator"))
    cert = getattr(section, "certificate", None)
    port = getattr(section, "port", None)
    # in messages: the port too when it is not the robot's (the emulator's)
    host = section.hostname if port is None else f"{section.hostname}:{port}"
    step = "loading the robot certificate"
    clients: SpotClients | None = None
    try:
        sdk = bosdyn.create_standard_sdk(
            "flamectl", cert_resource_glob=None if cert is None else str(cert)
        )
        step = "connecting"
        robot = sdk.create_robot(section.hostname)
        if port is not None:
            robot.update_secure_channel_port(int(port))
        step = "reaching the robot"
        robot.ensure_client(RobotIdClient.default_service_name).get_id(timeout=timeout)
        creds = load_credentials(getattr(section, "credentials_file", None))
        step = "logging in"
        robot.authenticate(creds.username, creds.password, timeout=timeout)
        del creds
        step = "time sync"
        robot.start_time_sync()
        clients = SpotClients(
            robot=robot,
            command=None,
            state=None,
            estop_mode=mode,
        )
        robot.time_sync.wait_for_sync(timeout_sec=timeout)
        clients.command = robot.ensure_client(RobotCommandClient.default_service_name)
        clients.state = robot.ensure_client(RobotStateClient.default_service_name)
        step = "reading the E-stop"
        estop_client = robot.ensure_client(EstopClient.default_service_name)
        if read_only:
            return clients
        if mode == "own":
            step = "registering flamectl's E-stop endpoint"
            _register_own_estop(clients, estop_client, section)
            own = (clients.estop_endpoint.unique_id,)
        else:
            own = ()
        step = "checking the E-stop"
        check_operator_estop(estop_client, host, timeout, own)
        step = "taking the body lease"
        clients.lease = robot.ensure_client(LeaseClient.default_service_name)
        if getattr(section, "take_lease", False):
            clients.lease.take(timeout=timeout)
        else:
            clients.lease.acquire(timeout=timeout)
        from bosdyn.client.lease import LeaseKeepAlive

        clients.lease_monitor = LeaseMonitor()
        clients.lease_keepalive = LeaseKeepAlive(
            clients.lease,
            must_acquire=True,
            return_at_exit=True,
            rpc_interval_seconds=float(getattr(section, "lease_interval_s", 0.5)),
            on_failure_callback=clients.lease_monitor.on_failure,
        )
    except HardwareError:
        _release(clients, host)
        raise
    except Exception as err:
        _release(clients, host)
        raise _explain(err, host, step) from err
    return clients


def _release(clients: SpotClients | None, host: str = "spot") -> None:
    """End what :func:`connect` started, newest first; never raises."""
    if clients is None:
        return
    if clients.lease is not None and clients.lease_keepalive is None:
        # acquired, but the keep-alive (which returns it at exit) never started
        try:
            clients.lease.return_lease(clients.lease.lease_wallet.get_lease(), timeout=2)
        except Exception as err:
            log.debug("Spot %s: returning the lease failed: %s", host, err)
    steps: list[tuple[str, Any]] = [
        ("lease keep-alive", getattr(clients.lease_keepalive, "shutdown", None)),
        ("E-stop keep-alive", getattr(clients.estop_keepalive, "shutdown", None)),
        ("E-stop monitor", getattr(clients.estop_monitor, "shutdown", None)),
        ("E-stop endpoint", getattr(clients.estop_endpoint, "deregister", None)),
        ("time sync", getattr(clients.robot, "stop_time_sync", None)),
    ]
    for name, fn in steps:
        if fn is None:
            continue
        try:
            fn()
        except Exception as err:
            log.warning("Spot %s: ending the %s failed: %s", host, name, err)


def open_base(section: Any, ctx: Any) -> SpotBase:
    """Registry factory for ``base.backend: spot`` (section: :class:`BaseConfig`)."""
    if not section.hostname:
        msg = "base.backend 'spot' needs base.hostname"
        raise HardwareError(msg)
    return SpotBase(connect(section), section, section.hostname)
