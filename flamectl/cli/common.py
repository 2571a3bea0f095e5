"""What every command shares: the console, option aliases, config loading, logging."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.logging import RichHandler

from flamectl.config import Config, load_config

console = Console()
err_console = Console(stderr=True)

ConfigOpt = Annotated[
    Path | None,
    typer.Option(
        "--config",
        "-c",
        help="YAML config file. Default: $FLAMECTL_CONFIG, else configs/default.yaml (simulator).",
        envvar="FLAMECTL_CONFIG",
        show_default=False,
    ),
]
SeedOpt = Annotated[int | None, typer.Option("--seed", help="Simulator seed (overrides sim.seed).")]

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
    from flamectl.config.credentials import register_config_secrets

    cfg = load_config(path, check_files=check_files)
    register_config_secrets(cfg.base.credentials_file)
    return cfg
