"""A local gRPC Spot built from ``bosdyn-api``'s service definitions, for the unmodified ``bosdyn-client``.

:class:`SpotEmulator` serves robot-id, auth, directory, time-sync, E-stop, lease, robot-state, power
and robot-command over TLS on ``127.0.0.1`` (never another interface) with a certificate from a test
CA it generates (:mod:`flamectl.hardware.emulators.spot_certs`). The SDK reaches it exactly as it
reaches a robot: ``create_standard_sdk(..., cert_resource_glob=<ca.pem>)`` and
``robot.update_secure_channel_port(<port>)`` — flamectl's ``base.certificate`` / ``base.port``.

Every servicer answers what the vendor's service answers. The reference for each is named beside it:
``spot-sdk`` = ``boston-dynamics/spot-sdk`` (``protos/bosdyn/api/*.proto`` comments define the
semantics; ``python/bosdyn-client/src/bosdyn/client/*.py`` is what the client then expects), and
``spot_wrapper/testing/mocks/*.py`` (``bdaiinstitute/spot_wrapper``), whose mocks list the fields each
answer needs. Nothing of either is imported or copied.

The robot model (:class:`RobotModel`, one lock, one 50 Hz physics thread): a planar body pose in
``odom`` that walks towards the last point of a trajectory goal at the command's speed limit (at most
:data:`MAX_SPEED_MPS`), around nothing — a goal inside an obstacle disc (``--obstacle X,Y,R``) is
walked towards until the body meets the disc and then reported the way the robot does: trajectory
``STATUS_STOPPED`` with ``FINAL_GOAL_STATUS_BLOCKED``. An operator E-stop endpoint ("tablet") is
configured and checked in by the emulator itself unless ``--no-operator-estop``.

Faults (methods, or the ``--inject`` CLI option): :meth:`SpotEmulator.take_lease` (another client
takes the body lease, as the tablet does), :meth:`SpotEmulator.press_estop` (the operator's E-stop:
motors cut), :meth:`SpotEmulator.lose_comms` (every RPC hangs until its deadline — the network is
gone), :meth:`SpotEmulator.power_fault` (motor power ``STATE_ERROR``, power-on refused ``FAULTED``).

Run it: ``flamectl emulate spot [--port P] [--dir D]`` (writes ``D/ca.pem`` and an owner-only
``D/credentials`` file with the login it accepts, then serves until SIGINT/SIGTERM).
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import math
import secrets
import threading
import time
from collections.abc import Callable, Iterator
from concurrent import futures
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import grpc
from bosdyn.api import (
    auth_pb2,
    auth_service_pb2_grpc,
    basic_command_pb2,
    directory_pb2,
    directory_service_pb2_grpc,
    estop_pb2,
    estop_service_pb2_grpc,
    geometry_pb2,
    header_pb2,
    lease_pb2,
    lease_service_pb2_grpc,
    power_pb2,
    power_service_pb2_grpc,
    robot_command_pb2,
    robot_command_service_pb2_grpc,
    robot_id_pb2,
    robot_id_service_pb2_grpc,
    robot_state_pb2,
    robot_state_service_pb2_grpc,
    time_sync_pb2,
    time_sync_service_pb2_grpc,
)
from google.protobuf import duration_pb2, timestamp_pb2

from flamectl.hardware.emulators.spot_certs import (
    ServerCredentials,
    make_credentials,
    write_private,
)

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


def _wrap(a: float) -> float:
    return math.remainder(a, 2 * math.pi)


def _ts(t: float) -> timestamp_pb2.Timestamp:
    ts = timestamp_pb2.Timestamp()
    ts.FromNanoseconds(int(t * 1e9))
    return ts


def _secs(ts: timestamp_pb2.Timestamp) -> float:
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
        return f"{prefix}-{next(self._ids)}"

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
        dyaw = _wrap(gyaw - self.yaw)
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
        self.x, self.y, self.yaw = nx, ny, _wrap(self.yaw + turn)
        cmd.settled_since = None
        cmd.traj = TRAJ.STATUS_STOPPING if dist < NEAR_GOAL_M else TRAJ.STATUS_IN_PROGRESS
        cmd.final_goal = TRAJ.FINAL_GOAL_STATUS_IN_PROGRESS

    # -- state -------------------------------------------------------------------------------
    def robot_state(self) -> robot_state_pb2.RobotState:
        """A RobotState as robot_state.proto defines it (spot_wrapper/testing/mocks/robot_state.py)."""
        now_robot = _ts(self.robot_now())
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


# -- servicers ----------------------------------------------------------------------------------


def _header(request: Any, response: Any, model: RobotModel, received: float) -> Any:
    """The common response header every Spot service fills (header.proto)."""
    response.header.request_header.CopyFrom(request.header)
    response.header.request_received_timestamp.CopyFrom(_ts(received))
    response.header.response_timestamp.CopyFrom(_ts(model.robot_now()))
    response.header.error.code = header_pb2.CommonError.CODE_OK
    return response


class _Base:
    def __init__(self, model: RobotModel) -> None:
        self.m = model

    def _reply(self, request: Any, response: Any) -> Any:
        return _header(request, response, self.m, self.m.robot_now())


class RobotIdServicer(robot_id_service_pb2_grpc.RobotIdServiceServicer, _Base):  # type: ignore[misc]
    """spot_wrapper/testing/mocks/robot_id.py; robot_id.proto."""

    def GetRobotId(self, request: Any, context: Any) -> Any:
        r = robot_id_pb2.RobotIdResponse()
        r.robot_id.serial_number = self.m.serial
        r.robot_id.species = "spot"
        r.robot_id.version = "V3"
        r.robot_id.nickname = "emulated spot"
        r.robot_id.computer_serial_number = "emulated"
        r.robot_id.software_release.version.major_version = 5
        return self._reply(request, r)


class AuthServicer(auth_service_pb2_grpc.AuthServiceServicer, _Base):  # type: ignore[misc]
    """spot_wrapper/testing/mocks/auth.py, but checking the login (auth.proto STATUS_INVALID_LOGIN)."""

    def GetAuthToken(self, request: Any, context: Any) -> Any:
        r = auth_pb2.GetAuthTokenResponse()
        with self.m.lock:
            login = request.username == self.m.username and request.password == self.m.password
            if login or (request.token and request.token == self.m.token):
                r.status = r.STATUS_OK
                r.token = self.m.token
            else:
                r.status = r.STATUS_INVALID_LOGIN
        return self._reply(request, r)


class DirectoryServicer(directory_service_pb2_grpc.DirectoryServiceServicer, _Base):  # type: ignore[misc]
    """spot_wrapper/testing/mocks/directory.py."""

    def _entries(self) -> list[directory_pb2.ServiceEntry]:
        return [directory_pb2.ServiceEntry(name=n, type=t, authority=a) for n, t, a in SERVICES]

    def ListServiceEntries(self, request: Any, context: Any) -> Any:
        r = directory_pb2.ListServiceEntriesResponse()
        r.service_entries.extend(self._entries())
        return self._reply(request, r)

    def GetServiceEntry(self, request: Any, context: Any) -> Any:
        r = directory_pb2.GetServiceEntryResponse()
        match = [e for e in self._entries() if e.name == request.service_name]
        if match:
            r.status = r.STATUS_OK
            r.service_entry.CopyFrom(match[0])
        else:
            r.status = r.STATUS_NONEXISTENT_SERVICE
        return self._reply(request, r)


class TimeSyncServicer(time_sync_service_pb2_grpc.TimeSyncServiceServicer, _Base):  # type: ignore[misc]
    """time_sync.proto: MORE_SAMPLES_NEEDED until the client reports a round trip, then OK with the
    robot's clock skew (spot_wrapper/testing/mocks/time_sync.py answers OK at once, skew 0)."""

    def TimeSyncUpdate(self, request: Any, context: Any) -> Any:
        received = self.m.robot_now()
        r = time_sync_pb2.TimeSyncUpdateResponse()
        with self.m.lock:
            clock = request.clock_identifier or self.m.new_id("clock")
            r.clock_identifier = clock
            if request.HasField("previous_round_trip") or clock in self.m.clocks:
                self.m.clocks.add(clock)
                r.state.status = time_sync_pb2.TimeSyncState.STATUS_OK
                r.state.best_estimate.clock_skew.FromNanoseconds(int(self.m.clock_skew_s * 1e9))
                r.state.best_estimate.round_trip_time.FromNanoseconds(1_000_000)
                r.state.measurement_time.CopyFrom(_ts(received))
            else:
                r.state.status = time_sync_pb2.TimeSyncState.STATUS_MORE_SAMPLES_NEEDED
        return _header(request, r, self.m, received)


class EstopServicer(estop_service_pb2_grpc.EstopServiceServicer, _Base):  # type: ignore[misc]
    """estop.proto and spot_wrapper/testing/mocks/estop.py, plus the challenge/response of
    bosdyn/client/estop.py (response = ~challenge) and the robot's refusals while motors are on."""

    def _motors_on(self) -> bool:
        return self.m.motor in (POWER.STATE_ON, POWER.STATE_POWERING_ON)

    def GetEstopConfig(self, request: Any, context: Any) -> Any:
        r = estop_pb2.GetEstopConfigResponse()
        with self.m.lock:
            cid = request.target_config_id or self.m.active_config_id
            if cid not in self.m.estop_configs:
                r.header.error.code = header_pb2.CommonError.CODE_INVALID_REQUEST
                r.header.request_header.CopyFrom(request.header)
                return r
            r.active_config.CopyFrom(self.m.estop_configs[cid])
        return self._reply(request, r)

    def SetEstopConfig(self, request: Any, context: Any) -> Any:
        r = estop_pb2.SetEstopConfigResponse()
        r.request.CopyFrom(request)
        with self.m.lock:
            if request.target_config_id != self.m.active_config_id:
                r.status = r.STATUS_INVALID_ID
            elif self._motors_on():
                r.status = r.STATUS_MOTORS_ON
            else:
                config = estop_pb2.EstopConfig()
                config.CopyFrom(request.config)
                config.unique_id = self.m.new_id("config")
                old = self.m.endpoints
                self.m.endpoints = {}
                for ep in config.endpoints:
                    ep.unique_id = ep.unique_id or self.m.new_id("endpoint")
                    kept = old.get(ep.unique_id)
                    internal = kept is not None and kept.internal
                    self.m.endpoints[ep.unique_id] = Endpoint(
                        ep, level=kept.level if internal else CUT, internal=internal
                    )
                self.m.estop_configs[config.unique_id] = config
                self.m.active_config_id = config.unique_id
                self.m.note(f"E-stop configuration replaced ({len(config.endpoints)} endpoints)")
                r.active_config.CopyFrom(config)
                r.status = r.STATUS_SUCCESS
        return self._reply(request, r)

    def RegisterEstopEndpoint(self, request: Any, context: Any) -> Any:
        r = estop_pb2.RegisterEstopEndpointResponse()
        r.request.CopyFrom(request)
        with self.m.lock:
            config = self.m.estop_configs.get(self.m.active_config_id)
            if request.target_config_id != self.m.active_config_id or config is None:
                r.status = r.STATUS_CONFIG_MISMATCH
                return self._reply(request, r)
            target = request.target_endpoint.unique_id
            existing = [ep for ep in config.endpoints if ep.unique_id == target]
            if target and not existing:
                r.status = r.STATUS_ENDPOINT_MISMATCH
                return self._reply(request, r)
            if existing and self.m.endpoints[target].internal:
                r.status = r.STATUS_ENDPOINT_MISMATCH  # nobody replaces the operator's E-stop
                return self._reply(request, r)
            ep = existing[0] if existing else config.endpoints.add()
            uid = target or self.m.new_id("endpoint")
            ep.CopyFrom(request.new_endpoint)
            ep.unique_id = uid
            self.m.endpoints[uid] = Endpoint(ep)
            self.m.note(f"E-stop endpoint {ep.name!r} registered")
            r.new_endpoint.CopyFrom(ep)
            r.status = r.STATUS_SUCCESS
        return self._reply(request, r)

    def DeregisterEstopEndpoint(self, request: Any, context: Any) -> Any:
        r = estop_pb2.DeregisterEstopEndpointResponse()
        r.request.CopyFrom(request)
        with self.m.lock:
            config = self.m.estop_configs.get(self.m.active_config_id)
            uid = request.target_endpoint.unique_id
            if request.target_config_id != self.m.active_config_id or config is None:
                r.status = r.STATUS_CONFIG_MISMATCH
            elif uid not in self.m.endpoints or self.m.endpoints[uid].internal:
                r.status = r.STATUS_ENDPOINT_MISMATCH
            elif self._motors_on():
                r.status = r.STATUS_MOTORS_ON
            else:
                keep = [ep for ep in config.endpoints if ep.unique_id != uid]
                del config.endpoints[:]
                config.endpoints.extend(keep)
                del self.m.endpoints[uid]
                self.m.note("E-stop endpoint deregistered")
                r.status = r.STATUS_SUCCESS
        return self._reply(request, r)

    def EstopCheckIn(self, request: Any, context: Any) -> Any:
        r = estop_pb2.EstopCheckInResponse()
        r.request.CopyFrom(request)
        with self.m.lock:
            ep = self.m.endpoints.get(request.endpoint.unique_id)
            if ep is None or ep.internal:
                r.status = r.STATUS_ENDPOINT_UNKNOWN
                return self._reply(request, r)
            good = (
                ep.challenge is not None
                and request.challenge == ep.challenge
                and request.response == (~ep.challenge & 0xFFFFFFFFFFFFFFFF)
            )
            ep.challenge = secrets.randbits(63)
            r.challenge = ep.challenge
            if not good:
                r.status = r.STATUS_INCORRECT_CHALLENGE_RESPONSE
                return self._reply(request, r)
            ep.level = request.stop_level
            ep.last_checkin = time.monotonic()
            r.status = r.STATUS_OK
        return self._reply(request, r)

    def GetEstopSystemStatus(self, request: Any, context: Any) -> Any:
        r = estop_pb2.GetEstopSystemStatusResponse()
        with self.m.lock:
            now = time.monotonic()
            for ep in self.m.endpoints.values():
                s = r.status.endpoints.add()
                s.endpoint.CopyFrom(ep.proto)
                s.stop_level = ep.effective_level(now)
                if math.isfinite(ep.last_checkin):
                    s.time_since_valid_response.FromNanoseconds(int((now - ep.last_checkin) * 1e9))
            r.status.stop_level = self.m.stop_level()
        return self._reply(request, r)


class LeaseServicer(lease_service_pb2_grpc.LeaseServiceServicer, _Base):  # type: ignore[misc]
    """lease.proto and spot_wrapper/testing/mocks/lease.py (one resource, body)."""

    def AcquireLease(self, request: Any, context: Any) -> Any:
        r = lease_pb2.AcquireLeaseResponse()
        with self.m.lock:
            if request.resource != "body":
                r.status = r.STATUS_INVALID_RESOURCE
            elif self.m.lease_owner:
                r.status = r.STATUS_RESOURCE_ALREADY_CLAIMED
                r.lease_owner.client_name = self.m.lease_owner
            else:
                r.lease.CopyFrom(self.m.grant_lease(request.header.client_name))
                r.lease_owner.client_name = self.m.lease_owner
                r.status = r.STATUS_OK
        return self._reply(request, r)

    def TakeLease(self, request: Any, context: Any) -> Any:
        r = lease_pb2.TakeLeaseResponse()
        with self.m.lock:
            if request.resource != "body":
                r.status = r.STATUS_INVALID_RESOURCE
            else:
                r.lease.CopyFrom(self.m.grant_lease(request.header.client_name))
                r.lease_owner.client_name = self.m.lease_owner
                r.status = r.STATUS_OK
        return self._reply(request, r)

    def ReturnLease(self, request: Any, context: Any) -> Any:
        r = lease_pb2.ReturnLeaseResponse()
        with self.m.lock:
            use = lease_pb2.LeaseUseResult()
            if request.lease.resource != "body":
                r.status = r.STATUS_INVALID_RESOURCE
            elif not self.m.lease_use(request.lease, use):
                r.status = r.STATUS_NOT_ACTIVE_LEASE
            else:
                self.m.note(f"lease {self.m.lease_seq} returned by {self.m.lease_owner}")
                self.m.lease_owner = ""
                r.status = r.STATUS_OK
        return self._reply(request, r)

    def RetainLease(self, request: Any, context: Any) -> Any:
        r = lease_pb2.RetainLeaseResponse()
        with self.m.lock:
            self.m.lease_use(request.lease, r.lease_use_result)
        return self._reply(request, r)

    def ListLeases(self, request: Any, context: Any) -> Any:
        r = lease_pb2.ListLeasesResponse()
        with self.m.lock:
            res = r.resources.add(resource="body", is_stale=not self.m.lease_owner)
            res.lease.CopyFrom(self.m.lease_proto())
            res.lease_owner.client_name = self.m.lease_owner
            r.resource_tree.resource = "body"
        return self._reply(request, r)


class RobotStateServicer(robot_state_service_pb2_grpc.RobotStateServiceServicer, _Base):  # type: ignore[misc]
    """robot_state.proto; spot_wrapper/testing/mocks/robot_state.py."""

    def GetRobotState(self, request: Any, context: Any) -> Any:
        r = robot_state_pb2.RobotStateResponse()
        with self.m.lock:
            r.robot_state.CopyFrom(self.m.robot_state())
        return self._reply(request, r)


class PowerServicer(power_service_pb2_grpc.PowerServiceServicer, _Base):  # type: ignore[misc]
    """power.proto; spot_wrapper/testing/mocks/power.py, but with the robot's refusals (E-stop,
    fault, lease) and a power-on that takes time (STATUS_IN_PROGRESS, then SUCCESS — the loop of
    bosdyn/client/power.py _power_command polls for it)."""

    def PowerCommand(self, request: Any, context: Any) -> Any:
        r = power_pb2.PowerCommandResponse()
        S = power_pb2.PowerCommandStatus
        with self.m.lock:
            if not self.m.lease_use(request.lease, r.lease_use_result):
                r.status = S.STATUS_UNKNOWN
                return self._reply(request, r)
            pid = next(self.m._ids)
            r.power_command_id = pid
            if request.request == request.REQUEST_ON_MOTORS:
                if self.m.power_fault:
                    r.status = S.STATUS_FAULTED
                elif self.m.estopped():
                    r.status = S.STATUS_ESTOPPED
                else:
                    if self.m.motor != POWER.STATE_ON:
                        self.m.motor = POWER.STATE_POWERING_ON
                    self.m.power_cmds[pid] = (request.request, time.monotonic())
                    r.status = S.STATUS_IN_PROGRESS
            elif request.request == request.REQUEST_OFF_MOTORS:
                self.m.cut_power("power off request")
                r.status = S.STATUS_SUCCESS
            else:
                r.status = S.STATUS_INTERNAL_ERROR
        return self._reply(request, r)

    def PowerCommandFeedback(self, request: Any, context: Any) -> Any:
        r = power_pb2.PowerCommandFeedbackResponse()
        S = power_pb2.PowerCommandStatus
        with self.m.lock:
            cmd = self.m.power_cmds.get(request.power_command_id)
            if cmd is None:
                r.status = S.STATUS_SUCCESS
            elif self.m.power_fault:
                r.status = S.STATUS_FAULTED
            elif self.m.estopped():
                r.status = S.STATUS_ESTOPPED
            else:
                r.status = (
                    S.STATUS_SUCCESS if self.m.motor == POWER.STATE_ON else S.STATUS_IN_PROGRESS
                )
        return self._reply(request, r)


class RobotCommandServicer(robot_command_service_pb2_grpc.RobotCommandServiceServicer, _Base):  # type: ignore[misc]
    """robot_command.proto / basic_command.proto: stand, sit, SE(2) trajectory, stop, safe power off;
    feedback read by bosdyn/client/robot_command.py blocking_stand / blocking_sit and by
    spot_wrapper/spot_wrapper.py's trajectory feedback handling (STOPPED + ACHIEVABLE = at goal,
    STOPPED + BLOCKED = could not get there)."""

    def RobotCommand(self, request: Any, context: Any) -> Any:
        r = robot_command_pb2.RobotCommandResponse()
        S = robot_command_pb2.RobotCommandResponse
        with self.m.lock:
            if not self.m.lease_use(request.lease, r.lease_use_result):
                return self._reply(request, r)
            cmd = self._parse(request)
            if cmd is None:
                r.status = S.STATUS_UNSUPPORTED
                r.message = "the emulator knows stand, sit, se2 trajectory, stop, safe power off"
                return self._reply(request, r)
            if cmd.end_time_robot_s is not None:
                if request.clock_identifier not in self.m.clocks:
                    r.status = S.STATUS_NO_TIMESYNC
                    return self._reply(request, r)
                if cmd.end_time_robot_s < self.m.robot_now():
                    r.status = S.STATUS_EXPIRED
                    return self._reply(request, r)
            if cmd.kind in ("stand", "trajectory") and self.m.motor != POWER.STATE_ON:
                r.status = S.STATUS_NOT_POWERED_ON
                return self._reply(request, r)
            if cmd.kind == "trajectory" and not self.m.standing:
                self.m.standing = True  # the robot stands up first, then walks
            previous = self.m.commands.get(self.m.active_mobility or -1)
            if previous is not None and previous.status == STATUS.STATUS_PROCESSING:
                previous.status = STATUS.STATUS_COMMAND_OVERRIDDEN
            self.m.commands[cmd.cid] = cmd
            self.m.active_mobility = cmd.cid
            if cmd.kind == "stop":
                cmd.status = STATUS.STATUS_PROCESSING
            r.robot_command_id = cmd.cid
            r.status = S.STATUS_OK
        return self._reply(request, r)

    def _parse(self, request: Any) -> Command | None:
        cid = next(self.m._ids)
        now = time.monotonic()
        c = request.command
        if c.HasField("full_body_command"):
            which = c.full_body_command.WhichOneof("command")
            if which == "stop_request":
                return Command(cid, "stop", now)
            if which == "safe_power_off_request":
                return Command(cid, "safe_power_off", now)
            return None
        if not c.HasField("synchronized_command"):
            return None
        mob = c.synchronized_command.mobility_command
        which = mob.WhichOneof("command")
        if which == "stand_request":
            return Command(cid, "stand", now)
        if which == "sit_request":
            return Command(cid, "sit", now)
        if which != "se2_trajectory_request":
            return None
        req = mob.se2_trajectory_request
        if req.se2_frame_name != "odom" or not req.trajectory.points:
            return None
        point = req.trajectory.points[-1]
        speed, yaw_rate = MAX_SPEED_MPS, MAX_YAW_RATE_RAD_S
        if mob.HasField("params"):
            from bosdyn.api.spot import robot_command_pb2 as spot_command_pb2

            params = spot_command_pb2.MobilityParams()
            if mob.params.Unpack(params) and params.HasField("vel_limit"):
                lim = params.vel_limit.max_vel
                speed = min(speed, math.hypot(lim.linear.x, lim.linear.y) / math.sqrt(2))
                speed = min(speed, max(abs(lim.linear.x), abs(lim.linear.y)))
                yaw_rate = min(yaw_rate, abs(lim.angular)) or yaw_rate
        end = _secs(req.end_time) if req.HasField("end_time") else None
        return Command(
            cid,
            "trajectory",
            now,
            goal=(point.pose.position.x, point.pose.position.y, point.pose.angle),
            speed_mps=speed,
            yaw_rate_rad_s=yaw_rate,
            end_time_robot_s=end,
        )

    def RobotCommandFeedback(self, request: Any, context: Any) -> Any:
        r = robot_command_pb2.RobotCommandFeedbackResponse()
        with self.m.lock:
            cmd = self.m.commands.get(request.robot_command_id)
            if cmd is None:
                r.header.request_header.CopyFrom(request.header)
                r.header.error.code = header_pb2.CommonError.CODE_INVALID_REQUEST
                r.header.error.message = f"unknown robot command id {request.robot_command_id}"
                return r
            self._feedback(cmd, r.feedback)
        return self._reply(request, r)

    def _feedback(self, cmd: Command, fb: Any) -> None:
        now = time.monotonic()
        if cmd.kind in ("stop", "safe_power_off"):
            fbody = fb.full_body_feedback
            fbody.status = cmd.status
            if cmd.kind == "stop":
                fbody.stop_feedback.SetInParent()
            else:
                done = self.m.motor == POWER.STATE_OFF
                fbody.safe_power_off_feedback.status = (
                    SAFE_OFF.STATUS_POWERED_OFF if done else SAFE_OFF.STATUS_IN_PROGRESS
                )
            return
        mob = fb.synchronized_feedback.mobility_command_feedback
        mob.status = cmd.status
        if cmd.kind == "stand":
            up = self.m.standing and cmd.status == STATUS.STATUS_PROCESSING
            mob.stand_feedback.status = STAND.STATUS_IS_STANDING if up else STAND.STATUS_IN_PROGRESS
        elif cmd.kind == "sit":
            down = not self.m.standing and now - cmd.t0 >= TRANSITION_S
            mob.sit_feedback.status = SIT.STATUS_IS_SITTING if down else SIT.STATUS_IN_PROGRESS
        else:
            tf = mob.se2_trajectory_feedback
            tf.status = cmd.traj
            tf.final_goal_status = cmd.final_goal
            settled = cmd.settled_since is not None and now - cmd.settled_since >= 0.1
            tf.body_movement_status = (
                TRAJ.BODY_STATUS_SETTLED if settled else TRAJ.BODY_STATUS_MOVING
            )


# -- the server ---------------------------------------------------------------------------------


class _Gate(grpc.ServerInterceptor):  # type: ignore[misc]
    """Comms loss (an RPC hangs until the client gives up) and the user token on every service but
    robot-id and auth (the SDK sends ``authorization: Bearer <token>``, bosdyn/client/channel.py)."""

    def __init__(self, model: RobotModel) -> None:
        self.m = model

    def intercept_service(self, continuation: Callable[..., Any], details: Any) -> Any:
        handler = continuation(details)
        if handler is None or handler.unary_unary is None:
            return handler
        inner = handler.unary_unary
        needs_token = not details.method.startswith(UNAUTHENTICATED)
        metadata = dict(details.invocation_metadata or ())

        def gated(request: Any, context: Any) -> Any:
            while self.m.comms_lost.is_set() and context.is_active():
                time.sleep(0.02)
            if not context.is_active():
                context.abort(grpc.StatusCode.UNAVAILABLE, "comms lost")
            if needs_token and metadata.get("authorization") != f"Bearer {self.m.token}":
                context.abort(grpc.StatusCode.UNAUTHENTICATED, "no valid user token")
            return inner(request, context)

        return grpc.unary_unary_rpc_method_handler(
            gated,
            request_deserializer=handler.request_deserializer,
            response_serializer=handler.response_serializer,
        )


class SpotEmulator:
    """The emulated robot, serving on ``127.0.0.1:port`` (0 = any free port) until :meth:`stop`.

    ``folder`` receives ``ca.pem`` (for ``base.certificate``) and ``credentials`` (chmod 600, for
    ``base.credentials_file``).
    """

    def __init__(
        self,
        folder: Path,
        port: int = 0,
        *,
        operator_estop: bool = True,
        obstacles: list[Obstacle] | None = None,
        clock_skew_s: float = 0.0,
        password: str | None = None,
    ) -> None:
        self.folder = Path(folder)
        kwargs: dict[str, Any] = {}
        if password is not None:
            kwargs["password"] = password
        self.model = RobotModel(
            operator_estop=operator_estop,
            obstacles=list(obstacles or []),
            clock_skew_s=clock_skew_s,
            **kwargs,
        )
        self._creds: ServerCredentials = make_credentials()
        self.ca_path = self.folder / "ca.pem"
        self.credentials_path = self.folder / "credentials"
        write_private(self.ca_path, self._creds.ca_pem)
        write_private(
            self.credentials_path,
            f"username: {self.model.username}\npassword: {self.model.password}\n".encode(),
        )
        self._server = grpc.server(
            futures.ThreadPoolExecutor(max_workers=16, thread_name_prefix="spot-emulator"),
            interceptors=[_Gate(self.model)],
        )
        m = self.model
        robot_id_service_pb2_grpc.add_RobotIdServiceServicer_to_server(
            RobotIdServicer(m), self._server
        )
        auth_service_pb2_grpc.add_AuthServiceServicer_to_server(AuthServicer(m), self._server)
        directory_service_pb2_grpc.add_DirectoryServiceServicer_to_server(
            DirectoryServicer(m), self._server
        )
        time_sync_service_pb2_grpc.add_TimeSyncServiceServicer_to_server(
            TimeSyncServicer(m), self._server
        )
        estop_service_pb2_grpc.add_EstopServiceServicer_to_server(EstopServicer(m), self._server)
        lease_service_pb2_grpc.add_LeaseServiceServicer_to_server(LeaseServicer(m), self._server)
        robot_state_service_pb2_grpc.add_RobotStateServiceServicer_to_server(
            RobotStateServicer(m), self._server
        )
        power_service_pb2_grpc.add_PowerServiceServicer_to_server(PowerServicer(m), self._server)
        robot_command_service_pb2_grpc.add_RobotCommandServiceServicer_to_server(
            RobotCommandServicer(m), self._server
        )
        tls = grpc.ssl_server_credentials([(self._creds.key_pem, self._creds.cert_pem)])
        self.port = self._server.add_secure_port(f"{HOST}:{port}", tls)
        if self.port == 0:
            msg = f"Spot emulator: cannot listen on {HOST}:{port} (in use?)"
            raise OSError(msg)
        self._stop = threading.Event()
        self._physics = threading.Thread(target=self._run_physics, name="spot-physics", daemon=True)

    def start(self) -> SpotEmulator:
        self._server.start()
        self._physics.start()
        log.info("Spot emulator on %s:%d (CA %s)", HOST, self.port, self.ca_path)
        return self

    def stop(self) -> None:
        self._stop.set()
        self.model.comms_lost.clear()
        self._server.stop(grace=0.2).wait(2.0)
        self._physics.join(timeout=2.0)

    def __enter__(self) -> SpotEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run_physics(self) -> None:
        dt = 1.0 / PHYSICS_HZ
        while not self._stop.wait(dt):
            with self.model.lock:
                self.model.step(dt)

    # -- what a test (or the operator at the CLI) does to the robot ---------------------------
    def take_lease(self, client: str = "tablet") -> None:
        """Another client takes the body lease (as the tablet's "take control" does)."""
        with self.model.lock:
            self.model.grant_lease(client)
            self.model.lease_last_use = math.inf  # the tablet keeps its lease alive itself
            cmd = self.model.commands.get(self.model.active_mobility or -1)
            if cmd is not None and cmd.status == STATUS.STATUS_PROCESSING:
                cmd.status = STATUS.STATUS_COMMAND_OVERRIDDEN

    def press_estop(self, pressed: bool = True) -> None:
        """The operator's E-stop (the emulator's "tablet" endpoint) cuts (or allows) motor power."""
        with self.model.lock:
            for ep in self.model.endpoints.values():
                if ep.internal:
                    ep.level = CUT if pressed else NONE
            self.model.note("operator E-stop " + ("pressed" if pressed else "released"))
            if pressed:
                self.model.cut_power("E-stop")

    def lose_comms(self, lost: bool = True) -> None:
        """Every RPC hangs until its client's deadline (``lost``), or the network is back."""
        if lost:
            self.model.comms_lost.set()
        else:
            self.model.comms_lost.clear()
        with self.model.lock:
            self.model.note("comms " + ("lost" if lost else "restored"))

    def power_fault(self, faulted: bool = True) -> None:
        """A motor power fault: motors off (``STATE_ERROR``), power-on refused until cleared."""
        with self.model.lock:
            self.model.power_fault = faulted
            if faulted:
                self.model.cut_power("power fault")
                self.model.motor = POWER.STATE_ERROR
            elif self.model.motor == POWER.STATE_ERROR:
                self.model.motor = POWER.STATE_OFF
            self.model.note("power fault " + ("raised" if faulted else "cleared"))

    def estop_config(self) -> estop_pb2.EstopConfig:
        """A copy of the active E-stop configuration."""
        with self.model.lock:
            out = estop_pb2.EstopConfig()
            out.CopyFrom(self.model.estop_configs[self.model.active_config_id])
            return out


def parse_obstacle(text: str) -> Obstacle:
    """``X,Y,R`` (metres, odom) → :class:`Obstacle`; ValueError naming the format otherwise."""
    parts = text.split(",")
    if len(parts) != 3:
        msg = f"obstacle {text!r}: expected X,Y,R in metres"
        raise ValueError(msg)
    try:
        x, y, r = (float(p) for p in parts)
    except ValueError:
        msg = f"obstacle {text!r}: expected X,Y,R in metres"
        raise ValueError(msg) from None
    if not r > 0:
        msg = f"obstacle {text!r}: the radius must be > 0"
        raise ValueError(msg)
    return Obstacle(x, y, r)


@contextlib.contextmanager
def running(folder: Path, **kwargs: Any) -> Iterator[SpotEmulator]:
    """A started emulator for a ``with`` block."""
    emu = SpotEmulator(folder, **kwargs).start()
    try:
        yield emu
    finally:
        emu.stop()
