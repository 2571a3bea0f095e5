"""The TLS gRPC server of the emulated Spot and the faults a test injects."""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable, Iterator
from concurrent import futures
from pathlib import Path
from typing import Any

import grpc
from bosdyn.api import (
    auth_service_pb2_grpc,
    directory_service_pb2_grpc,
    estop_pb2,
    estop_service_pb2_grpc,
    lease_service_pb2_grpc,
    power_service_pb2_grpc,
    robot_command_service_pb2_grpc,
    robot_id_service_pb2_grpc,
    robot_state_service_pb2_grpc,
    time_sync_service_pb2_grpc,
)

from flamectl.hardware.emulators.spot.certs import (
    ServerCredentials,
    make_credentials,
    write_private,
)
from flamectl.hardware.emulators.spot.model import (
    CUT,
    HOST,
    NONE,
    PHYSICS_HZ,
    POWER,
    STATUS,
    UNAUTHENTICATED,
    Obstacle,
    RobotModel,
)
from flamectl.hardware.emulators.spot.services import (
    AuthServicer,
    DirectoryServicer,
    EstopServicer,
    LeaseServicer,
    PowerServicer,
    RobotCommandServicer,
    RobotIdServicer,
    RobotStateServicer,
    TimeSyncServicer,
)

log = logging.getLogger(__name__)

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
