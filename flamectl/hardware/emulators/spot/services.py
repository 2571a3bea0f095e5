"""The gRPC servicers of the emulated Spot, one per bosdyn-api service."""

from __future__ import annotations

import math
import secrets
import time
from typing import Any

from bosdyn.api import (
    auth_pb2,
    auth_service_pb2_grpc,
    directory_pb2,
    directory_service_pb2_grpc,
    estop_pb2,
    estop_service_pb2_grpc,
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

from flamectl.hardware.emulators.spot.model import (
    CUT,
    MAX_SPEED_MPS,
    MAX_YAW_RATE_RAD_S,
    POWER,
    SAFE_OFF,
    SERVICES,
    SIT,
    STAND,
    STATUS,
    TRAJ,
    TRANSITION_S,
    Command,
    Endpoint,
    RobotModel,
    secs_from_timestamp,
    timestamp_from_secs,
)

# -- servicers ----------------------------------------------------------------------------------


def _header(request: Any, response: Any, model: RobotModel, received: float) -> Any:
    """The common response header every Spot service fills (header.proto)."""
    response.header.request_header.CopyFrom(request.header)
    response.header.request_received_timestamp.CopyFrom(timestamp_from_secs(received))
    response.header.response_timestamp.CopyFrom(timestamp_from_secs(model.robot_now()))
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
                r.state.measurement_time.CopyFrom(timestamp_from_secs(received))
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
            pid = self.m.next_number()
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
    feedback read by bosdyn/client/robot_command.py blocking_stand / blocking_sit and by the
    trajectory feedback handling of spot_wrapper/wrapper.py (AsyncIdle: STOPPED + ACHIEVABLE = at
    goal, STOPPED + BLOCKED = could not get there)."""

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
        cid = self.m.next_number()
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
        end = secs_from_timestamp(req.end_time) if req.HasField("end_time") else None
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
