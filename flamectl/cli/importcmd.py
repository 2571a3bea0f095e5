"""`flamectl import`: a ROS bag or an MCAP file → a capture session (flamectl-capture/1)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flamectl.cli.common import console, err_console, quiet
from flamectl.errors import ConfigError


def _warn(msg: str) -> None:
    err_console.print(f"[yellow]warning:[/yellow] {msg}", highlight=False, soft_wrap=True)


def import_recording(
    recording: Annotated[
        Path,
        typer.Argument(
            help="ROS 2 bag folder (sqlite3 or MCAP storage), ROS 1 .bag, or an .mcap file "
            "(ROS 2 or Foxglove JSON, as `flamectl export` writes).",
            show_default=False,
        ),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Session folder to create.")],
    camera: Annotated[
        list[str],
        typer.Option(
            "--camera",
            help="NAME=TOPIC of a mono16 image topic, e.g. cam0=/cam0/image_raw (repeat; the "
            "first is the reference the others pair with). Its camera_info is the topic beside it.",
        ),
    ],
    nozzle_frame: Annotated[
        str, typer.Option("--nozzle-frame", help="The nozzle's tf frame.")
    ] = "nozzle",
    scale_k: Annotated[
        float | None,
        typer.Option(
            "--scale-K",
            help="Kelvin per image count (Lepton TLinear: 0.01, low gain 0.1). Default: the "
            "file's flamectl metadata, else 0.01.",
            show_default=False,
        ),
    ] = None,
    threshold: Annotated[
        float | None,
        typer.Option(
            "--threshold",
            help="Flame silhouette threshold, Kelvin. Default: the file's, else 373.15.",
            show_default=False,
        ),
    ] = None,
    tolerance: Annotated[
        float,
        typer.Option("--tolerance", help="Largest time difference of a pair's images, seconds."),
    ] = 0.02,
) -> None:
    """Import the thermal images, camera_info and tf of a ROS bag or MCAP file as a session."""
    from flamectl.io.rosbag_import import ImportOptions
    from flamectl.io.rosbag_import import import_recording as run

    cams: dict[str, str] = {}
    for spec in camera:
        name, sep, topic = spec.partition("=")
        if not sep or not name or not topic:
            msg = f"--camera: expected NAME=TOPIC, got {spec!r}"
            raise ConfigError(msg)
        if name in cams:
            msg = f"--camera: {name} given twice"
            raise ConfigError(msg)
        cams[name] = topic
    if scale_k is not None and not scale_k > 0:
        msg = f"--scale-K: expected a positive number of Kelvin per count, got {scale_k}"
        raise ConfigError(msg)
    if threshold is not None and not threshold > 0:
        msg = f"--threshold: expected a positive temperature in Kelvin, got {threshold}"
        raise ConfigError(msg)
    if not tolerance >= 0:
        msg = f"--tolerance: expected seconds >= 0, got {tolerance}"
        raise ConfigError(msg)
    opt = ImportOptions(cams, nozzle_frame, scale_k, threshold, tolerance)
    res = run(recording, out, opt, warn=_warn)
    if not quiet():
        console.print(f"wrote {out}: {res.frames} frames ({', '.join(res.cameras)})")
