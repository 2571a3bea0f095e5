"""``flamectl config``: validate and show the config."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flamectl.cli.common import ConfigOpt, JsonOpt, console, get_config, print_json
from flamectl.config import config_to_yaml, find_config
from flamectl.errors import FlamectlError

app = typer.Typer(
    help="Validate and show the YAML config all commands share.", no_args_is_help=True
)


@app.command("validate")
def validate(
    path: Annotated[
        Path | None, typer.Argument(help="Config file (default: the one in use).")
    ] = None,
    config: ConfigOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Check a config file: unknown keys, wrong types and missing calibration files are errors."""
    target = path if path is not None else config
    try:
        cfg = get_config(target)
    except FlamectlError as err:
        if as_json:  # the verdict on stdout; the error line and exit code as without --json
            print_json({"valid": False, "path": str(find_config(target)), "error": str(err)})
        raise
    if as_json:
        print_json({"valid": True, "path": str(find_config(target)), "name": cfg.name})
    else:
        console.print(f"[green]ok[/green] {find_config(target)} ({cfg.name})")


@app.command("show")
def show(config: ConfigOpt = None) -> None:
    """Print the merged, resolved config as YAML (defaults filled in, paths absolute)."""
    cfg = get_config(config)
    typer.echo(config_to_yaml(cfg), nl=False)
