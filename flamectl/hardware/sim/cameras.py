"""The simulated cameras' sensors: two Leptons (each with its own temporal noise, fixed-pattern
noise and offset) and the RealSense, rendering with the rig's true intrinsics.

Frame timing, flat-field correction and dropouts are the device adapters'
(:mod:`~.devices`); what they see is :class:`~.world.SimWorld`'s scene.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from flamectl.config.schema import SimConfig
from flamectl.errors import HardwareError
from flamectl.geometry.camera import PinholeCamera
from flamectl.hardware.sim.render import RgbdRenderer, ThermalRenderer

Array = NDArray[np.float64]


class Cameras:
    """Renderers of ``cam0``, ``cam1`` (thermal) and ``rgbd``; each draws noise from its own
    generator, so one camera's frames never change another's."""

    def __init__(
        self,
        sc: SimConfig,
        intrinsics: dict[str, PinholeCamera],
        r_cam0: np.random.Generator,
        r_cam1: np.random.Generator,
        r_rgbd: np.random.Generator,
    ) -> None:
        self.thermal = {
            "cam0": ThermalRenderer(
                intrinsics["cam0"],
                r_cam0,
                noise_K=sc.thermal_noise_K,
                fpn_K=sc.thermal_fpn_K,
                offset_K=float(r_cam0.normal(0, 0.4)),
            ),
            "cam1": ThermalRenderer(
                intrinsics["cam1"],
                r_cam1,
                noise_K=sc.thermal_noise_K,
                fpn_K=sc.thermal_fpn_K,
                offset_K=float(r_cam1.normal(0, 0.4)),
            ),
        }
        self.rgbd = RgbdRenderer(intrinsics["rgbd"], r_rgbd, depth_noise_m=sc.depth_noise_m)

    def thermal_renderer(self, name: str) -> ThermalRenderer:
        r = self.thermal.get(name)
        if r is None:
            msg = f"the simulator has no thermal camera named {name!r} (cam0, cam1)"
            raise HardwareError(msg)
        return r
