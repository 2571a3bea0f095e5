"""Reaching a Spot: credentials, the SDK clients, E-stop and lease keep-alives, connecting and
releasing (see :mod:`flamectl.hardware.real.spot` for the E-stop modes and what opening does).
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flamectl.errors import HardwareError
from flamectl.hardware.real.spot_commands import import_bosdyn

log = logging.getLogger(__name__)

ENV_USERNAME = "BOSDYN_CLIENT_USERNAME"
ENV_PASSWORD = "BOSDYN_CLIENT_PASSWORD"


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
        release(clients, host)
        raise
    except Exception as err:
        release(clients, host)
        raise _explain(err, host, step) from err
    return clients


def release(clients: SpotClients | None, host: str = "spot") -> None:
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
