"""What every command shares: the console, option aliases, config loading, logging."""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.logging import RichHandler

if TYPE_CHECKING:  # pydantic and the schema load when a command reads its config, not for --help
    from flamectl.config import Config

console = Console()
err_console = Console(stderr=True)

ConfigOpt = Annotated[
    Path | None,
    typer.Option(
        "--config",
        "-c",
        help="YAML config file. Default: $FLAMECTL_CONFIG, else the packaged configs/default.yaml "
        "(simulator).",
        envvar="FLAMECTL_CONFIG",
        show_default=False,
    ),
]
SeedOpt = Annotated[int | None, typer.Option("--seed", help="Simulator seed (overrides sim.seed).")]
JsonOpt = Annotated[
    bool,
    typer.Option(
        "--json", help="Print one JSON document on stdout; tables, progress and warnings to stderr."
    ),
]

_state = {"verbosity": 0}


def setup_logging(verbosity: int) -> None:
    """-1 quiet (errors only), 0 warnings, 1 info, 2 debug."""
    _state["verbosity"] = verbosity
    level = {-1: logging.ERROR, 0: logging.WARNING, 1: logging.INFO}.get(verbosity, logging.DEBUG)
    logging.basicConfig(
        level=level,
        format="%(message)s",
        handlers=[RichHandler(console=err_console, show_path=False, show_time=False)],
        force=True,
    )
    # Secrets (Spot password, secret-looking environment values) never reach a log line.
    from flamectl.config.credentials import install_log_redaction, register_environment_secrets

    register_environment_secrets()
    install_log_redaction()


def quiet() -> bool:
    return _state["verbosity"] < 0


def get_config(path: Path | None, *, check_files: bool = True) -> Config:
    """Load the config named by ``--config`` (or its fallbacks); raises ConfigError.

    The secrets it points at are registered first thing, so no output of the command shows them.
    """
    from flamectl.config import load_config
    from flamectl.config.credentials import register_config_secrets

    cfg = load_config(path, check_files=check_files)
    register_config_secrets(cfg.base.credentials_file)
    return cfg


def json_output(enabled: bool) -> bool:
    """Start ``--json`` mode: the human output (tables, progress) goes to stderr from here on, so
    stdout holds only the document :func:`print_json` writes. The root command undoes it when the
    command ends (:func:`end_json_output`)."""
    if enabled:
        console.file = sys.stderr
    return enabled


def end_json_output() -> None:
    """Point the console back at stdout (the module-level console outlives one command)."""
    console.file = None  # type: ignore[assignment]  # rich: None means "sys.stdout when printing"


def print_json(document: Any) -> None:
    """The ``--json`` document on stdout: numpy values as plain numbers, NaN/inf as null."""
    from flamectl.io.atomic import to_jsonable

    sys.stdout.write(json.dumps(to_jsonable(document), indent=2, allow_nan=False) + "\n")
    sys.stdout.flush()
