"""Lazy backend registry and :func:`open_robot`.

A backend is named in the config (``backend: sim | spot | z1 | relay | tcu | lepton | realsense``)
and mapped here to ``"module:factory"``; the module is imported only when that backend is opened,
so a missing SDK matters only to the user who asked for that device.

Factory signature: ``factory(section, ctx) -> device`` where ``section`` is the device's config
section and ``ctx`` a :class:`BackendContext`.
"""

from __future__ import annotations

import importlib
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from flamectl.config.schema import Config
from flamectl.errors import FlamectlError, HardwareError
from flamectl.hardware.interfaces import Clock, Robot
from flamectl.io.calibfile import load_calibration

log = logging.getLogger(__name__)

BACKENDS: dict[tuple[str, str], str] = {
    ("thermal", "sim"): "flamectl.hardware.sim.devices:open_thermal",
    ("thermal", "lepton"): "flamectl.hardware.real.lepton:open_thermal",
    ("rgbd", "sim"): "flamectl.hardware.sim.devices:open_rgbd",
    ("rgbd", "realsense"): "flamectl.hardware.real.realsense:open_rgbd",
    ("base", "sim"): "flamectl.hardware.sim.devices:open_base",
    ("base", "spot"): "flamectl.hardware.real.spot:open_base",
    ("arm", "sim"): "flamectl.hardware.sim.devices:open_arm",
    ("arm", "z1"): "flamectl.hardware.real.z1:open_arm",
    # a relay-switched (or simulated) torch is driven by the torch supervisor process, the only
    # code that switches its gas; a flamectl-tcu unit has its own dead-man (issue 16)
    ("torch", "sim"): "flamectl.safety.supervised_torch:open_sim_torch",
    ("torch", "relay"): "flamectl.safety.supervised_torch:open_relay_torch",
    ("torch", "tcu"): "flamectl.hardware.real.tcu:open_torch",
}


@dataclass
class BackendContext:
    """What a backend factory gets besides its config section.

    ``world`` is the shared simulator world (None when nothing is simulated); ``name`` is the
    device's name in the config (``cam0``, ``cam1``, ``rgbd``, ``base``, ``arm``, ``torch``).
    """

    config: Config
    clock: Clock
    world: Any
    name: str


def resolve(kind: str, backend: str) -> Callable[..., Any]:
    """The factory of a backend, importing its module now. HardwareError if unknown or missing."""
    target = BACKENDS.get((kind, backend))
    if target is None:
        msg = f"no {kind} backend named {backend!r} (known: {sorted(b for k, b in BACKENDS if k == kind)})"
        raise HardwareError(msg)
    module_name, func = target.split(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        msg = f"{kind} backend {backend!r} is not available: {err}"
        raise HardwareError(msg) from err
    return getattr(module, func)  # type: ignore[no-any-return]


def make_world(config: Config, seed: int | None = None) -> Any:
    """The simulator world if any device is simulated, else None."""
    if not config.uses_simulator():
        return None
    from flamectl.hardware.sim.world import SimWorld

    return SimWorld.from_config(config, seed=seed)


def believed_extrinsics(config: Config) -> dict[str, np.ndarray]:
    """The calibrated transforms the software believes (from the calibration files)."""
    out: dict[str, np.ndarray] = {}
    arm = load_calibration(config.arm.calibration)
    out["T_body_arm"] = arm.transform("T_body_arm", config.arm.calibration)
    out["T_ee_nozzle"] = arm.transform("T_ee_nozzle", config.arm.calibration)
    for name in ("cam0", "cam1"):
        cam = getattr(config.cameras, name)
        cal = load_calibration(cam.calibration, name)
        key = "T_body_cam" if cam.mount == "body" else "T_ee_cam"
        out[f"{key.rsplit('_', 1)[0]}_{name}"] = cal.transform(key, cam.calibration)
    if config.cameras.rgbd is not None:
        cal = load_calibration(config.cameras.rgbd.calibration, "rgbd")
        out["T_ee_rgbd"] = cal.transform("T_ee_cam", config.cameras.rgbd.calibration)
    return out


def open_robot(config: Config, *, seed: int | None = None, world: Any = None) -> Robot:
    """Open every configured device. If one fails, the ones already open are closed (gas first).

    ``world`` lets a caller pass a simulator world it made (e.g. with injected faults).
    """
    from flamectl.hardware.clock import WallClock

    if world is None:
        world = make_world(config, seed)
    clock: Clock = world.clock if world is not None else WallClock()
    opened: dict[str, Any] = {}

    def _open(kind: str, name: str, section: Any) -> Any:
        factory = resolve(kind, section.backend)
        dev = factory(section, BackendContext(config, clock, world, name))
        opened[name] = dev
        return dev

    try:
        torch = _open("torch", "torch", config.torch)
        torch.close_gas()  # whatever state the unit was left in, start closed
        base = _open("base", "base", config.base)
        arm = _open("arm", "arm", config.arm)
        thermal = {n: _open("thermal", n, getattr(config.cameras, n)) for n in ("cam0", "cam1")}
        rgbd = _open("rgbd", "rgbd", config.cameras.rgbd) if config.cameras.rgbd else None
        extrinsics = believed_extrinsics(config)
    except BaseException as err:
        _close_all(opened)
        if isinstance(err, FlamectlError | KeyboardInterrupt | SystemExit):
            raise
        msg = f"opening devices failed: {err}"
        raise HardwareError(msg) from err
    return Robot(clock, base, arm, torch, thermal, rgbd, extrinsics, world)


def _close_all(opened: dict[str, Any]) -> None:
    torch = opened.get("torch")
    if torch is not None:
        try:
            torch.close_gas()
        except Exception:
            log.exception("closing the gas failed")
    for name, dev in reversed(list(opened.items())):
        try:
            dev.close()
        except Exception:
            log.warning("closing %s failed", name, exc_info=True)
