"""The ``flamectl`` application: assembles the command modules and turns errors into exit codes.

Commands are registered lazily (:data:`COMMANDS`): ``flamectl --help`` lists them from the help
line given here, and a command's module is imported only when that command runs or prints its
own ``--help``, so neither pulls in scipy, OpenCV, numba or an SDK.
"""

from __future__ import annotations

import importlib
import sys
from dataclasses import dataclass
from typing import Annotated, Any

import click
import typer
from rich.markup import escape
from typer.core import TyperCommand, TyperGroup

from flamectl import __version__
from flamectl.cli.common import end_json_output, err_console, setup_logging
from flamectl.errors import FlamectlError


@dataclass(frozen=True)
class Lazy:
    """A command in a module imported on first use.

    ``target`` is ``module:attribute``: a ``typer.Typer`` becomes a command group, a function a
    command. ``help`` is the line ``flamectl --help`` shows without importing the module.
    """

    name: str
    target: str
    help: str


# One line per command (tests/cli/test_fast_start.py checks each help line against the command's).
COMMANDS: tuple[Lazy, ...] = (
    Lazy("config", "flamectl.cli.config_cmd:app", "Validate and show the YAML config all commands share."),
    Lazy("calibrate", "flamectl.cli.calibrate:app", "Calibrate cameras: intrinsics, camera-to-nozzle (nozzle board) and hand-eye."),
    Lazy("capture", "flamectl.cli.capture:capture", "Record synchronised thermal pairs (cam0, cam1) with their nozzle poses into a capture session."),
    Lazy("flame-fit", "flamectl.cli.flamefit:flame_fit", "Fit the flame model (paper's arc + GP width + IoU refinement) to every frame of a session."),
    Lazy("run-trial", "flamectl.cli.trial:run_trial", "Run the weed-flaming mission: detect, approach, locate, estimate the flame, aim, flame, verify."),
    Lazy("run-plot", "flamectl.cli.plot:run_plot_cmd", "Treat a plot: survey, weed map, base stops, then per stop one flame estimate and per weed close-up, aim, crop keep-out, sighting, dwell, verification."),
    Lazy("import", "flamectl.cli.importcmd:import_recording", "Import the thermal images, camera_info and tf of a ROS bag or MCAP file as a session."),
    Lazy("export", "flamectl.cli.export:export", "Write a session, trial or run as MCAP (Foxglove schemas): thermal images, calibration, transforms, fitted flames as 3-D tubes, RGB-D close-ups, weeds, hot spots and events."),
    Lazy("report", "flamectl.cli.report:report", "Tables, overlays and plots of trials and flame fits: a self-contained HTML page."),
    Lazy("hw", "flamectl.cli.hw:app", "Hardware: probe the configured devices."),
    Lazy("torch", "flamectl.cli.torch:app", "Torch controller state: lockout status and the manual reset."),
    Lazy("emulate", "flamectl.cli.emulate:app", "Emulated devices for trying the real backends on a laptop."),
)  # fmt: skip


def load_command(entry: Lazy) -> click.Command:
    """Import ``entry``'s module and build its click command."""
    module, _, attr = entry.target.partition(":")
    obj: Any = getattr(importlib.import_module(module), attr)
    if isinstance(obj, typer.Typer):
        cmd: click.Command = typer.main.get_group(obj)
    else:
        single = typer.Typer()
        single.command(entry.name)(obj)
        cmd = typer.main.get_command(single)
    cmd.name = entry.name
    return cmd


class LazyGroup(TyperGroup):
    """The root group: :data:`COMMANDS` are listed from their help line, imported when used."""

    _listing = False  # formatting the root's help or completing a command name: do not import

    def list_commands(self, ctx: click.Context) -> list[str]:
        return [*super().list_commands(ctx), *(c.name for c in COMMANDS)]

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        entry = next((c for c in COMMANDS if c.name == cmd_name), None)
        if entry is None:
            return super().get_command(ctx, cmd_name)
        if self._listing:
            return TyperCommand(entry.name, help=entry.help)
        if cmd_name not in self.commands:
            self.commands[cmd_name] = load_command(entry)
        return self.commands[cmd_name]

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        finally:
            end_json_output()  # a --json command pointed the console at stderr

    def format_help(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        self._listing = True
        try:
            super().format_help(ctx, formatter)
        finally:
            self._listing = False

    def shell_complete(self, ctx: click.Context, incomplete: str) -> list[Any]:
        self._listing = True  # only the command names (and their help) are completed here
        try:
            return super().shell_complete(ctx, incomplete)
        finally:
            self._listing = False


app = typer.Typer(
    name="flamectl",
    cls=LazyGroup,
    help="Field-operations toolkit for the robotic weed flamer (Spot + Z1 arm + propane torch). "
    "Every command runs on the built-in simulator by default and on the robot with its config.",
    no_args_is_help=True,
    context_settings={"help_option_names": ["-h", "--help"]},
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"flamectl {__version__}")
        raise typer.Exit


@app.callback()
def _root(
    verbose: Annotated[
        int, typer.Option("--verbose", "-v", count=True, help="More log output (-vv: debug).")
    ] = 0,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Only errors.")] = False,
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Show the version.")
    ] = False,
) -> None:
    setup_logging(-1 if quiet else verbose)


def main() -> None:
    """Console entry point: one line and an exit code for every expected error, no traceback.

    Usage errors are click's (exit 2, :data:`flamectl.errors.USAGE_EXIT_CODE`); Ctrl-C outside a
    command that handles it is click's Abort (exit 1). Commands that must clean up on Ctrl-C
    (run-trial, capture) handle it themselves.
    """
    try:
        app()
    except FlamectlError as err:
        err_console.print(
            f"[bold red]error:[/bold red] {escape(str(err))}", highlight=False, soft_wrap=True
        )
        sys.exit(err.exit_code)
