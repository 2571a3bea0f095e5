"""``flamectl emulate``: local stand-ins for the robot's networked devices (``emulate spot``)."""

from __future__ import annotations

import signal
import threading
from pathlib import Path
from typing import Annotated

import typer

from flamectl.cli.common import console
from flamectl.errors import ConfigError, HardwareError

app = typer.Typer(
    help="Emulated devices for trying the real backends on a laptop.", no_args_is_help=True
)

DEFAULT_DIR = Path("~/.cache/flamectl/spot-emulator")
DEFAULT_PORT = 50443
FAULTS = ("lease-loss", "estop", "comms-loss", "power-fault")


def _parse_inject(spec: str) -> tuple[str, float]:
    name, _, at = spec.partition("@")
    name = name.strip().lower()
    if name not in FAULTS:
        msg = f"--inject {spec!r}: unknown fault (known: {', '.join(FAULTS)})"
        raise ConfigError(msg)
    try:
        at_s = float(at) if at else 0.0
    except ValueError:
        msg = f"--inject {spec!r}: expected FAULT@SECONDS"
        raise ConfigError(msg) from None
    if at_s < 0:
        msg = f"--inject {spec!r}: SECONDS must be >= 0"
        raise ConfigError(msg)
    return name, at_s


@app.command("spot")
def spot(
    port: Annotated[
        int,
        typer.Option("--port", "-p", min=0, max=65535, help="TCP port on 127.0.0.1 (0: any free)."),
    ] = DEFAULT_PORT,
    folder: Annotated[
        Path,
        typer.Option("--dir", help="Where ca.pem and the owner-only credentials file are written."),
    ] = DEFAULT_DIR,
    obstacle: Annotated[
        list[str] | None,
        typer.Option(
            "--obstacle", help="X,Y,R: a disc in odom (m) the robot cannot enter (repeatable)."
        ),
    ] = None,
    no_operator_estop: Annotated[
        bool,
        typer.Option("--no-operator-estop", help="Start without the operator's (tablet) E-stop."),
    ] = False,
    inject: Annotated[
        list[str] | None,
        typer.Option(
            "--inject", help=f"FAULT@SECONDS after start: {', '.join(FAULTS)} (repeatable)."
        ),
    ] = None,
) -> None:
    """Serve an emulated Spot (gRPC over TLS, bosdyn-api services) on 127.0.0.1 until Ctrl-C.

    Point flamectl at it with configs/spot-emulator.yaml (base.port, base.certificate,
    base.credentials_file); the unmodified bosdyn-client connects to it as to a robot.
    """
    try:
        from flamectl.hardware.emulators.spot import SpotEmulator, parse_obstacle
    except ImportError as err:
        msg = f"the Spot emulator needs the 'spot' extra (pip install 'flamectl[spot]'): {err}"
        raise HardwareError(msg) from err
    try:
        obstacles = [parse_obstacle(o) for o in obstacle or []]
    except ValueError as err:
        raise ConfigError(f"--obstacle: {err}") from err
    faults = [_parse_inject(s) for s in inject or []]
    try:
        emu = SpotEmulator(
            folder.expanduser(), port, operator_estop=not no_operator_estop, obstacles=obstacles
        )
    except OSError as err:
        raise HardwareError(str(err)) from err
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    actions = {
        "lease-loss": emu.take_lease,
        "estop": emu.press_estop,
        "comms-loss": emu.lose_comms,
        "power-fault": emu.power_fault,
    }
    timers = [threading.Timer(at, actions[name]) for name, at in faults]
    with emu:
        console.print(
            f"Spot emulator on 127.0.0.1:{emu.port}  CA {emu.ca_path}  "
            f"credentials {emu.credentials_path}",
            highlight=False,
            soft_wrap=True,
        )
        for t in timers:
            t.daemon = True
            t.start()
        done.wait()
        for t in timers:
            t.cancel()
    console.print("Spot emulator stopped", highlight=False)
