"""`flamectl torch` (issue #8 builds it)."""

from __future__ import annotations

import typer

from flamectl.cli.common import ConfigOpt
from flamectl.cli.notyet import not_yet

app = typer.Typer(help="Not implemented yet (issue #8).", no_args_is_help=True)


@app.command("check")
def _placeholder(config: ConfigOpt = None) -> None:
    """Not implemented yet."""
    not_yet("torch", 8)
