"""The ``flamectl`` application: assembles the command modules and turns errors into exit codes."""

from __future__ import annotations

import sys
from typing import Annotated

import typer
from rich.markup import escape

from flamectl import __version__
from flamectl.cli import config_cmd
from flamectl.cli.common import err_console, setup_logging
from flamectl.errors import FlamectlError

app = typer.Typer(
    name="flamectl",
    help="Field-operations toolkit for the robotic weed flamer (Spot + Z1 arm + propane torch). "
    "Every command runs on the built-in simulator by default and on the robot with its config.",
    no_args_is_help=True,
    context_settings={"help_option_names": ["-h", "--help"]},
    pretty_exceptions_enable=False,
    add_completion=False,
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


app.add_typer(config_cmd.app, name="config")


def _register() -> None:
    """Command modules register here; each is a thin layer over library code."""
    from flamectl.cli import (
        calibrate,
        capture,
        emulate,
        export,
        flamefit,
        hw,
        importcmd,
        plot,
        report,
        torch,
        trial,
    )

    app.add_typer(calibrate.app, name="calibrate")
    app.command("capture")(capture.capture)
    app.command("flame-fit")(flamefit.flame_fit)
    app.command("run-trial")(trial.run_trial)
    app.command("run-plot")(plot.run_plot_cmd)
    app.command("report")(report.report)
    app.command("import")(importcmd.import_recording)
    app.command("export")(export.export)
    app.add_typer(hw.app, name="hw")
    app.add_typer(torch.app, name="torch")
    app.add_typer(emulate.app, name="emulate")


_register()


def main() -> None:
    """Console entry point: one line and an exit code for every expected error, no traceback.

    Usage errors are click's (exit 2); Ctrl-C outside a command that handles it is click's Abort
    (exit 1). Commands that must clean up on Ctrl-C (run-trial, capture) handle it themselves.
    """
    try:
        app()
    except FlamectlError as err:
        err_console.print(
            f"[bold red]error:[/bold red] {escape(str(err))}", highlight=False, soft_wrap=True
        )
        sys.exit(err.exit_code)
