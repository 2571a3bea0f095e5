"""`flamectl export`: a session, trial or run of trials → one MCAP file for Foxglove."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from flamectl.cli.common import console, quiet
from flamectl.errors import ConfigError


def export(
    path: Annotated[
        Path,
        typer.Argument(
            help="Capture session, trial folder (trial-NNN) or run of trials (run-...).",
            show_default=False,
        ),
    ],
    to: Annotated[str, typer.Option("--to", help="Output format: mcap.")] = "mcap",
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", "-o", help="File to write. Default: PATH.mcap beside PATH.", show_default=False
        ),
    ] = None,
) -> None:
    """Write a session, trial or run as MCAP (Foxglove schemas): thermal images, calibration,
    transforms, fitted flames as 3-D tubes, RGB-D close-ups, weeds, hot spots and events."""
    from flamectl.interop.mcap_export import export_mcap

    if to != "mcap":
        msg = f"--to: expected mcap, got {to!r}"
        raise ConfigError(msg)
    here = path.resolve()
    target = out if out is not None else here.parent / f"{here.name}.mcap"
    if target.resolve() == path.resolve() or (
        target.resolve().is_relative_to(path.resolve()) and target.is_dir()
    ):
        msg = f"--out: {target} would overwrite the input"
        raise ConfigError(msg)
    res = export_mcap(path, target)
    if quiet():
        return
    table = Table(title=f"{target} ({res.kind})")
    table.add_column("topic")
    table.add_column("messages", justify="right")
    for topic, n in sorted(res.counts.items()):
        table.add_row(topic, str(n))
    console.print(table)
