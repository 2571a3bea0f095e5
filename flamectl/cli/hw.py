"""`flamectl hw`: the configured devices — ``hw check`` opens and probes each one."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np
import typer
from rich.markup import escape
from rich.table import Table

from flamectl.cli.common import (
    ConfigOpt,
    JsonOpt,
    SeedOpt,
    console,
    get_config,
    json_output,
    print_json,
)
from flamectl.config.schema import Config
from flamectl.config.unsafe import unsafe_acknowledgements
from flamectl.errors import FlamectlError, HardwareError

app = typer.Typer(help="Hardware: probe the configured devices.", no_args_is_help=True)


@dataclass
class Probe:
    device: str
    kind: str
    backend: str
    ok: bool
    detail: str


def _describe(kind: str, dev: Any, section: Any) -> str:
    """Exercise a device a little and say what it answered."""
    if kind == "thermal":
        f = dev.read(section.frame_timeout_s)
        cam = dev.intrinsics
        return f"{cam.width}x{cam.height}, frame {f.seq}, {float(f.temp_K.min()):.1f}-{float(f.temp_K.max()):.1f} K"
    if kind == "rgbd":
        f = dev.read(2.0)
        valid = float(np.mean(f.depth_m > 0)) * 100
        h, w = f.color_bgr.shape[:2]
        return f"{w}x{h} colour, depth valid {valid:.0f}%"
    if kind == "base":
        h = dev.health()
        p = dev.pose()
        bits = ["E-stop ENGAGED" if h.estop_engaged else "E-stop released"]
        read_only = bool(getattr(dev, "read_only", False))
        bits.append("lease ok" if h.lease_ok else "read-only" if read_only else "NO LEASE")
        bits.append(f"pose ({p.x:.2f}, {p.y:.2f}, {np.degrees(p.yaw):.0f}°) in {p.frame}")
        return ", ".join(bits)
    if kind == "arm":
        q = dev.joint_positions()
        inside = bool(
            np.all(q >= dev.joint_lower_rad - 1e-6) and np.all(q <= dev.joint_upper_rad + 1e-6)
        )
        return f"q = {np.round(np.degrees(q), 1).tolist()}°" + (
            "" if inside else " (OUTSIDE LIMITS)"
        )
    if kind == "torch":
        dev.close_gas()
        state = "open" if dev.gas_is_open() else "closed"
        wd = "hardware watchdog" if dev.hardware_watchdog else "no hardware watchdog"
        if getattr(dev, "supervised", False):
            wd += f", switched by the torch supervisor process ({dev.port})"
        sensor = dev.flame_sensor()
        fs = "no flame sensor" if sensor is None else f"flame sensor {'on' if sensor else 'off'}"
        return f"gas {state}, {wd}, {fs}"
    return "opened"


def probe_devices(config: Config, seed: int | None = None, full: bool = False) -> list[Probe]:
    """Open, probe and close every configured device (and load the calibration files).

    The base is opened read-only (no lease, no E-stop endpoint, no power) unless ``full``: then it
    takes the lease and probes a stand + sit.
    """
    from flamectl.hardware.registry import BackendContext, believed_extrinsics, make_world, resolve

    rows: list[Probe] = []
    try:
        world = make_world(config, seed)
    except Exception as err:
        world = None
        rows.append(Probe("simulator", "sim", "sim", False, f"{type(err).__name__}: {err}"))
    if world is not None:
        clock = world.clock
    else:
        from flamectl.hardware.clock import WallClock

        clock = WallClock()
    base_section = config.base if full else config.base.model_copy(update={"read_only": True})
    devices: list[tuple[str, str, Any]] = [
        ("torch", "torch", config.torch),
        ("base", "base", base_section),
    ]
    devices += [("arm", "arm", config.arm)]
    devices += [(n, "thermal", getattr(config.cameras, n)) for n in ("cam0", "cam1")]
    if config.cameras.rgbd is not None:
        devices.append(("rgbd", "rgbd", config.cameras.rgbd))
    for name, kind, section in devices:
        dev = None
        try:
            factory = resolve(kind, section.backend)
            dev = factory(section, BackendContext(config, clock, world, name))
            detail = _describe(kind, dev, section)
            if full and kind == "base" and hasattr(dev, "probe_motion"):
                detail += ", " + dev.probe_motion()
            rows.append(Probe(name, kind, section.backend, True, detail))
        except Exception as err:
            msg = str(err) if isinstance(err, FlamectlError) else f"{type(err).__name__}: {err}"
            rows.append(
                Probe(name, kind, section.backend, False, msg.splitlines()[0] if msg else "failed")
            )
        finally:
            if dev is not None:
                try:
                    if kind == "torch":
                        dev.close_gas()
                    dev.close()
                except Exception:
                    pass
    try:
        ext = believed_extrinsics(config)
        rows.append(Probe("calibration", "files", "-", True, ", ".join(sorted(ext))))
    except FlamectlError as err:
        rows.append(Probe("calibration", "files", "-", False, str(err)))
    return rows


@app.command("check")
def check(
    config: ConfigOpt = None,
    seed: SeedOpt = None,
    full: Annotated[
        bool,
        typer.Option(
            "--full", help="Also take the base's lease and probe a stand + sit (moves the robot)."
        ),
    ] = False,
    as_json: JsonOpt = False,
) -> None:
    """Open and probe every configured device; print device, backend, status and detail.

    Read-only by default (the base: no lease, no E-stop endpoint, no power). Exits 4 if any device
    is unavailable.
    """
    json_output(as_json)
    cfg = get_config(config)
    rows = probe_devices(cfg, seed, full=full)
    if as_json:  # the warnings below still go to stderr
        print_json(
            {
                "config": cfg.name,
                "ok": all(r.ok for r in rows),
                "devices": [dataclasses.asdict(r) for r in rows],
            }
        )
    else:
        table = Table(title=f"devices of {cfg.name}", show_lines=False)
        for col in ("device", "kind", "backend", "status", "detail"):
            table.add_column(col, overflow="fold")
        for r in rows:
            status = "[green]ok[/green]" if r.ok else "[bold red]FAIL[/bold red]"
            table.add_row(r.device, r.kind, r.backend, status, escape(r.detail))
        console.print(table)
    if cfg.torch.backend == "relay" or any(
        r.kind == "torch" and "no hardware watchdog" in r.detail for r in rows
    ):
        from flamectl.safety.controller import NO_WATCHDOG_WARNING, SUPERVISED_WARNING

        supervised = cfg.torch.backend == "relay" or any(
            r.kind == "torch" and "torch supervisor" in r.detail for r in rows
        )
        warning = SUPERVISED_WARNING if supervised else NO_WATCHDOG_WARNING
        console.print(f"[yellow]warning:[/yellow] {escape(warning)}", soft_wrap=True)
    from flamectl.safety.supervision import gain_warnings

    for line in gain_warnings(cfg):
        console.print(f"[yellow]warning:[/yellow] {escape(line)}", soft_wrap=True)
    for line in unsafe_acknowledgements(cfg):  # every acknowledged safety weakening, every time
        console.print(f"[bold yellow]{escape(line)}[/bold yellow]", soft_wrap=True)
    failed = [r for r in rows if not r.ok]
    if failed:
        raise typer.Exit(HardwareError.exit_code)
