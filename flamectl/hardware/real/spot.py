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

Modules: this one (:class:`SpotBase`, :func:`open_base`), :mod:`.spot_connect` (credentials, the
SDK clients, E-stop and lease keep-alives, connecting and releasing) and :mod:`.spot_commands`
(command building and feedback interpretation as pure functions on the SDK's real protobufs:
:func:`build_walk_command`, :func:`goal_in_odom`, :func:`walk_progress`, :func:`health_from_state`).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flamectl.errors import HardwareError
from flamectl.hardware.interfaces import BaseHealth, Pose2D

# the parts, re-exported: callers and tests use ``flamectl.hardware.real.spot`` as the one entry
from flamectl.hardware.real.spot_commands import (  # noqa: F401
    BODY,
    ODOM,
    SPOT_EXTRA,
    STILL_ANGULAR_RAD_S,
    STILL_LINEAR_MPS,
    ArrivalTolerance,
    T_from_se3,
    build_walk_command,
    goal_in_odom,
    health_from_state,
    import_bosdyn,
    pose2d_from_T,
    remaining_to_goal,
    walk_progress,
)
from flamectl.hardware.real.spot_connect import (  # noqa: F401
    ENV_PASSWORD,
    ENV_USERNAME,
    Credentials,
    EstopMonitor,
    LeaseMonitor,
    SpotClients,
    check_operator_estop,
    connect,
    load_credentials,
    release,
)

log = logging.getLogger(__name__)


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
            release(self.c, self.hostname)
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


def open_base(section: Any, ctx: Any) -> SpotBase:
    """Registry factory for ``base.backend: spot`` (section: :class:`BaseConfig`)."""
    if not section.hostname:
        msg = "base.backend 'spot' needs base.hostname"
        raise HardwareError(msg)
    return SpotBase(connect(section), section, section.hostname)
