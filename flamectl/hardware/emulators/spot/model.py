"""The emulated Spot's state and physics (see :mod:`flamectl.hardware.emulators.spot`)."""

from __future__ import annotations

import itertools
import logging
import math
import secrets
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

from bosdyn.api import (
    basic_command_pb2,
    estop_pb2,
    geometry_pb2,
    lease_pb2,
    power_pb2,
    robot_state_pb2,
)
from google.protobuf import duration_pb2, timestamp_pb2

log = logging.getLogger(__name__)


HOST = "127.0.0.1"
#: Spot's top walking speed (m/s) and yaw rate (rad/s): the emulator never exceeds them.
MAX_SPEED_MPS = 1.6
MAX_YAW_RATE_RAD_S = 2.0
#: Arrival thresholds of the emulated locomotion (m, rad) and the "near goal" radius (m).
AT_GOAL_M = 0.03
AT_GOAL_RAD = 0.03
NEAR_GOAL_M = 0.3
#: Stand / sit / power-on transitions take this long (s).
TRANSITION_S = 0.3
#: The lease holder's comms-loss timeout: no RetainLease / command for this long → sit, power off.
COMMS_LOSS_TIMEOUT_S = 3.0
PHYSICS_HZ = 50.0
BODY_HEIGHT_M = 0.52

STATUS = basic_command_pb2.RobotCommandFeedbackStatus
TRAJ = basic_command_pb2.SE2TrajectoryCommand.Feedback
STAND = basic_command_pb2.StandCommand.Feedback
SIT = basic_command_pb2.SitCommand.Feedback
SAFE_OFF = basic_command_pb2.SafePowerOffCommand.Feedback
POWER = robot_state_pb2.PowerState
LEASE_USE = lease_pb2.LeaseUseResult
ON_MOTORS = power_pb2.PowerCommandRequest.REQUEST_ON_MOTORS
CUT, SETTLE_THEN_CUT, NONE = (
    estop_pb2.ESTOP_LEVEL_CUT,
    estop_pb2.ESTOP_LEVEL_SETTLE_THEN_CUT,
    estop_pb2.ESTOP_LEVEL_NONE,
)

# The directory the client reads for every non-bootstrap service (spot_wrapper/testing/mocks/
# directory.py lists the same names, types and authorities; the bootstrap authorities are
# bosdyn/client/robot.py's _bootstrap_service_authorities).
SERVICES = (
    ("robot-id", "bosdyn.api.RobotIdService", "id.spot.robot"),
    ("auth", "bosdyn.api.AuthService", "auth.spot.robot"),
    ("directory", "bosdyn.api.DirectoryService", "api.spot.robot"),
    ("time-sync", "bosdyn.api.TimeSyncService", "api.spot.robot"),
    ("estop", "bosdyn.api.EstopService", "api.spot.robot"),
    ("lease", "bosdyn.api.LeaseService", "api.spot.robot"),
    ("robot-state", "bosdyn.api.RobotStateService", "api.spot.robot"),
    ("power", "bosdyn.api.PowerService", "api.spot.robot"),
    ("robot-command", "bosdyn.api.RobotCommandService", "api.spot.robot"),
)
#: Services answered without a user token (spot-sdk: the client calls them before logging in).
UNAUTHENTICATED = ("/bosdyn.api.RobotIdService/", "/bosdyn.api.AuthService/")


def wrap_angle(a: float) -> float:
    return math.remainder(a, 2 * math.pi)


def timestamp_from_secs(t: float) -> timestamp_pb2.Timestamp:
    ts = timestamp_pb2.Timestamp()
    ts.FromNanoseconds(int(t * 1e9))
    return ts


def secs_from_timestamp(ts: timestamp_pb2.Timestamp) -> float:
    return ts.seconds + ts.nanos * 1e-9


@dataclass
class Obstacle:
    """A disc the body cannot enter (odom, metres)."""

    x: float
    y: float
    r: float

    def contains(self, x: float, y: float) -> bool:
        return math.hypot(x - self.x, y - self.y) < self.r


@dataclass
class Endpoint:
    """One E-stop endpoint of the active configuration, and what it last checked in."""

    proto: estop_pb2.EstopEndpoint
    level: int = CUT  # an endpoint that never checked in stops the robot
    last_checkin: float = -math.inf
    challenge: int | None = None
    internal: bool = False  # the emulator's own operator endpoint (the "tablet")

    @property
    def timeout_s(self) -> float:
        return self.proto.timeout.seconds + self.proto.timeout.nanos * 1e-9

    def effective_level(self, now: float) -> int:
        if self.internal:
            return self.level
        return CUT if now - self.last_checkin > self.timeout_s else self.level


@dataclass
class Command:
    """A robot command the emulator executes; its feedback is built from these fields."""

    cid: int
    kind: str  # stand | sit | trajectory | stop | safe_power_off
    t0: float
    goal: tuple[float, float, float] | None = None
    speed_mps: float = MAX_SPEED_MPS
    yaw_rate_rad_s: float = MAX_YAW_RATE_RAD_S
    end_time_robot_s: float | None = None
    status: int = STATUS.STATUS_PROCESSING
    traj: int = TRAJ.STATUS_IN_PROGRESS
    final_goal: int = TRAJ.FINAL_GOAL_STATUS_IN_PROGRESS
    settled_since: float | None = None
    done: bool = False


@dataclass
class RobotModel:
    """Everything the emulated robot knows. All access holds ``lock``."""

    username: str = "user"
    password: str = field(default_factory=lambda: secrets.token_urlsafe(12), repr=False)
    serial: str = "emulated-spot-0001"
    clock_skew_s: float = 0.0  # robot clock minus host clock
    operator_estop: bool = True
    obstacles: list[Obstacle] = field(default_factory=list)
    lock: threading.RLock = field(default_factory=threading.RLock)
    # state
    token: str = field(default_factory=lambda: secrets.token_hex(16), repr=False)
    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    wz: float = 0.0
    standing: bool = False
    motor: int = POWER.STATE_OFF
    power_fault: bool = False
    comms_lost: threading.Event = field(default_factory=threading.Event)
    # E-stop: configurations by id, the active one's endpoints
    estop_configs: dict[str, estop_pb2.EstopConfig] = field(default_factory=dict)
    active_config_id: str = ""
    endpoints: dict[str, Endpoint] = field(default_factory=dict)
    # lease on "body"
    lease_epoch: str = field(default_factory=lambda: secrets.token_hex(4))
    lease_seq: int = 0
    lease_owner: str = ""
    lease_last_use: float = 0.0
    # commands
    commands: dict[int, Command] = field(default_factory=dict)
    active_mobility: int | None = None
    power_cmds: dict[int, tuple[int, float]] = field(default_factory=dict)  # id → (request, t0)
    clocks: set[str] = field(default_factory=set)
    events: list[tuple[float, str]] = field(default_factory=list)
    _ids: Iterator[int] = field(default_factory=lambda: itertools.count(1))

    def __post_init__(self) -> None:
        config = estop_pb2.EstopConfig(unique_id=self.new_id("config"))
        if self.operator_estop:
            ep = config.endpoints.add(
                role="PDB_rooted",
                name="tablet",
                unique_id=self.new_id("endpoint"),
                timeout=duration_pb2.Duration(seconds=5),
            )
            self.endpoints[ep.unique_id] = Endpoint(ep, level=NONE, internal=True)
        self.estop_configs[config.unique_id] = config
        self.active_config_id = config.unique_id

    def new_id(self, prefix: str) -> str:
        return f"{prefix}-{self.next_number()}"

    def next_number(self) -> int:
        """A fresh number for a command or id (unique over the emulator's life)."""
        return next(self._ids)

    def note(self, what: str) -> None:
        self.events.append((time.monotonic(), what))
        log.info("spot emulator: %s", what)

    # -- clocks ------------------------------------------------------------------------------
    def robot_now(self) -> float:
        return time.time() + self.clock_skew_s

    # -- E-stop (spot-sdk protos/bosdyn/api/estop.proto: the robot is stopped at the most
    #    severe level of its endpoints; an endpoint that misses its timeout counts as CUT; with no
    #    endpoint configured the motors cannot be powered) ----------------------------------------
    def stop_level(self) -> int:
        now = time.monotonic()
        if not self.endpoints:
            return CUT
        return min(ep.effective_level(now) for ep in self.endpoints.values())

    def estopped(self) -> bool:
        return self.stop_level() != NONE

    # -- lease (spot-sdk protos/bosdyn/api/lease.proto; bosdyn/client/lease.py Lease.compare) ----
    def lease_proto(self) -> lease_pb2.Lease:
        return lease_pb2.Lease(
            resource="body",
            epoch=self.lease_epoch,
            sequence=[self.lease_seq],
            client_names=[self.lease_owner],
        )

    def lease_use(self, lease: lease_pb2.Lease, result: lease_pb2.LeaseUseResult) -> bool:
        """Fill ``result`` for an incoming lease; True if it is the active lease (or a sublease)."""
        result.attempted_lease.CopyFrom(lease)
        result.latest_known_lease.CopyFrom(self.lease_proto())
        if self.lease_owner:
            result.owner.client_name = self.lease_owner
        if lease.resource not in ("body", "mobility"):
            result.status = LEASE_USE.STATUS_INVALID_LEASE
        elif lease.epoch != self.lease_epoch:
            result.status = LEASE_USE.STATUS_WRONG_EPOCH
        elif not lease.sequence or lease.sequence[0] < self.lease_seq:
            result.status = LEASE_USE.STATUS_OLDER
        elif lease.sequence[0] > self.lease_seq:
            result.status = LEASE_USE.STATUS_INVALID_LEASE
        elif not self.lease_owner:
            result.status = LEASE_USE.STATUS_REVOKED
        else:
            result.status = LEASE_USE.STATUS_OK
            self.lease_last_use = time.monotonic()
            return True
        return False

    def grant_lease(self, client: str) -> lease_pb2.Lease:
        self.lease_seq += 1
        self.lease_owner = client
        self.lease_last_use = time.monotonic()
        self.note(f"lease {self.lease_seq} to {client}")
        return self.lease_proto()

    # -- power -------------------------------------------------------------------------------
    def cut_power(self, why: str) -> None:
        if self.motor in (POWER.STATE_ON, POWER.STATE_POWERING_ON):
            self.note(f"motor power cut ({why})")
        if self.motor != POWER.STATE_ERROR:
            self.motor = POWER.STATE_OFF
        self.standing = False
        self.vx = self.vy = self.wz = 0.0
        for cmd in self.commands.values():
            if cmd.status == STATUS.STATUS_PROCESSING and cmd.kind in ("stand", "trajectory"):
                # the body collapses: nothing it was doing goes on (robot_command.proto: a command
                # ends when the robot can no longer execute it)
                cmd.status = STATUS.STATUS_ROBOT_FROZEN
                cmd.traj = TRAJ.STATUS_STOPPED

    # -- physics -----------------------------------------------------------------------------
    def step(self, dt: float) -> None:
        now = time.monotonic()
        if self.motor in (POWER.STATE_ON, POWER.STATE_POWERING_ON) and self.estopped():
            self.cut_power("E-stop")
        if self.lease_owner and now - self.lease_last_use > COMMS_LOSS_TIMEOUT_S:
            # the lease holder went silent: the robot's comms-loss behaviour (lease.proto,
            # RetainLease: "the robot may ... sit down and power off")
            if self.motor == POWER.STATE_ON:
                self.note("lease holder silent: sitting and powering off")
                self.cut_power("comms loss")
            self.lease_last_use = now
        powering = [t0 for req, t0 in self.power_cmds.values() if req == ON_MOTORS]
        if (
            self.motor == POWER.STATE_POWERING_ON
            and powering
            and now - max(powering) >= TRANSITION_S
        ):
            self.motor = POWER.STATE_ON
            self.note("motors on")
        self.vx = self.vy = self.wz = 0.0
        cmd = self.commands.get(self.active_mobility or -1)
        if cmd is None or cmd.status != STATUS.STATUS_PROCESSING:
            return
        if cmd.kind == "stand" and now - cmd.t0 >= TRANSITION_S:
            self.standing = True
        elif cmd.kind in ("sit", "safe_power_off") and now - cmd.t0 >= TRANSITION_S:
            self.standing = False
            if cmd.kind == "safe_power_off" and not cmd.done:
                cmd.done = True  # once: a later power-on is not undone by it
                if self.motor == POWER.STATE_ON:
                    self.motor = POWER.STATE_OFF
                    self.note("safe power off: motors off")
        elif cmd.kind == "trajectory":
            self._walk(cmd, dt, now)

    def _walk(self, cmd: Command, dt: float, now: float) -> None:
        assert cmd.goal is not None
        if cmd.end_time_robot_s is not None and self.robot_now() > cmd.end_time_robot_s:
            cmd.status = STATUS.STATUS_COMMAND_TIMED_OUT
            cmd.traj = TRAJ.STATUS_STOPPED
            return
        gx, gy, gyaw = cmd.goal
        dx, dy = gx - self.x, gy - self.y
        dist = math.hypot(dx, dy)
        dyaw = wrap_angle(gyaw - self.yaw)
        if dist < AT_GOAL_M and abs(dyaw) < AT_GOAL_RAD:
            cmd.traj = TRAJ.STATUS_STOPPED  # the deprecated alias STATUS_AT_GOAL
            cmd.final_goal = TRAJ.FINAL_GOAL_STATUS_ACHIEVABLE
            cmd.settled_since = cmd.settled_since or now
            return
        step = min(dist, cmd.speed_mps * dt)
        nx = self.x + (dx / dist * step if dist > 1e-9 else 0.0)
        ny = self.y + (dy / dist * step if dist > 1e-9 else 0.0)
        if any(o.contains(nx, ny) for o in self.obstacles):
            # cannot get closer: stop short and say so (basic_command.proto SE2TrajectoryCommand
            # Feedback: FINAL_GOAL_STATUS_BLOCKED "final position was not achievable")
            cmd.traj = TRAJ.STATUS_STOPPED
            cmd.final_goal = TRAJ.FINAL_GOAL_STATUS_BLOCKED
            cmd.settled_since = cmd.settled_since or now
            return
        turn = max(-cmd.yaw_rate_rad_s * dt, min(cmd.yaw_rate_rad_s * dt, dyaw))
        self.vx, self.vy, self.wz = (nx - self.x) / dt, (ny - self.y) / dt, turn / dt
        self.x, self.y, self.yaw = nx, ny, wrap_angle(self.yaw + turn)
        cmd.settled_since = None
        cmd.traj = TRAJ.STATUS_STOPPING if dist < NEAR_GOAL_M else TRAJ.STATUS_IN_PROGRESS
        cmd.final_goal = TRAJ.FINAL_GOAL_STATUS_IN_PROGRESS

    # -- state -------------------------------------------------------------------------------
    def robot_state(self) -> robot_state_pb2.RobotState:
        """A RobotState as robot_state.proto defines it (spot_wrapper/testing/mocks/robot_state.py)."""
        now_robot = timestamp_from_secs(self.robot_now())
        st = robot_state_pb2.RobotState()
        st.power_state.timestamp.CopyFrom(now_robot)
        st.power_state.motor_power_state = self.motor
        for ep in self.endpoints.values():
            e = st.estop_states.add()
            e.timestamp.CopyFrom(now_robot)
            e.name = ep.proto.name
            e.type = robot_state_pb2.EStopState.TYPE_SOFTWARE
            stopped = ep.effective_level(time.monotonic()) != NONE
            e.state = (
                robot_state_pb2.EStopState.STATE_ESTOPPED
                if stopped
                else robot_state_pb2.EStopState.STATE_NOT_ESTOPPED
            )
        hw = st.estop_states.add(
            name="hardware_estop", type=robot_state_pb2.EStopState.TYPE_HARDWARE
        )
        hw.timestamp.CopyFrom(now_robot)
        hw.state = robot_state_pb2.EStopState.STATE_NOT_ESTOPPED
        if self.power_fault:
            f = st.system_fault_state.faults.add(name="motor power fault", code=1)
            f.onset_timestamp.CopyFrom(now_robot)
        st.behavior_state.state = (
            robot_state_pb2.BehaviorState.STATE_STANDING
            if self.standing
            else robot_state_pb2.BehaviorState.STATE_NOT_READY
        )
        ks = st.kinematic_state
        ks.acquisition_timestamp.CopyFrom(now_robot)
        ks.velocity_of_body_in_odom.linear.x = self.vx
        ks.velocity_of_body_in_odom.linear.y = self.vy
        ks.velocity_of_body_in_odom.angular.z = self.wz
        snap = ks.transforms_snapshot
        # body is the root; odom and vision are children given as body_T_odom (Spot's own tree
        # layout, bosdyn/client/frame_helpers.py get_a_tform_b walks it)
        z = BODY_HEIGHT_M if self.standing else 0.15
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        # inverse of odom_T_body = (R(yaw), p): (R^T, -R^T p)
        ix, iy = -(c * self.x + s * self.y), -(-s * self.x + c * self.y)
        half = -self.yaw / 2
        inv = geometry_pb2.SE3Pose(
            position=geometry_pb2.Vec3(x=ix, y=iy, z=-z),
            rotation=geometry_pb2.Quaternion(w=math.cos(half), x=0, y=0, z=math.sin(half)),
        )
        snap.child_to_parent_edge_map["body"].SetInParent()
        for child in ("odom", "vision"):
            edge = snap.child_to_parent_edge_map[child]
            edge.parent_frame_name = "body"
            edge.parent_tform_child.CopyFrom(inv)
        flat = snap.child_to_parent_edge_map["flat_body"]
        flat.parent_frame_name = "body"
        flat.parent_tform_child.rotation.w = 1.0
        return st
