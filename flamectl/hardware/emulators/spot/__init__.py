"""A local gRPC Spot built from ``bosdyn-api``'s service definitions, for the unmodified ``bosdyn-client``.

:class:`SpotEmulator` serves robot-id, auth, directory, time-sync, E-stop, lease, robot-state, power
and robot-command over TLS on ``127.0.0.1`` (never another interface) with a certificate from a test
CA it generates (:mod:`flamectl.hardware.emulators.spot.certs`). The SDK reaches it exactly as it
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

from flamectl.hardware.emulators.spot.model import Obstacle, RobotModel
from flamectl.hardware.emulators.spot.server import SpotEmulator, parse_obstacle, running

__all__ = ["Obstacle", "RobotModel", "SpotEmulator", "parse_obstacle", "running"]
