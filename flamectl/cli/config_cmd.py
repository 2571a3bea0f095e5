"""``flamectl config``: validate and show the config."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flamectl.cli.common import ConfigOpt, console, get_config
from flamectl.config import config_to_yaml, find_config

app = typer.Typer(
    help="Validate and show the YAML config all commands share.", no_args_is_help=True
)


@app.command("validate")
def validate(
    path: Annotated[
        Path | None, typer.Argument(help="Config file (default: the one in use).")
    ] = None,
    config: ConfigOpt = None,
) -> None:
    """Check a config file: unknown keys, wrong types and missing calibration files are errors."""
    target = path if path is not None else config
    cfg = get_config(target)
    console.print(f"[green]ok[/green] {find_config(target)} ({cfg.name})")


@app.command("show")
def show(config: ConfigOpt = None) -> None:
    """Print the merged, resolved config as YAML (defaults filled in, paths absolute)."""
    cfg = get_config(config)
    typer.echo(config_to_yaml(cfg), nl=False)
