"""The simulated Z1 arm's joints: a joint-space move toward the commanded target at the configured
joint speed, within the Z1's limits (:mod:`flamectl.hardware.kinematics.z1`), and the ``arm-fault``
(motors off: the shoulder and elbow sag). :class:`flamectl.hardware.sim.devices.SimArm` is the
device adapter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.errors import HardwareError
from flamectl.hardware.kinematics import z1
from flamectl.hardware.sim import mounts
from flamectl.hardware.sim.faults import ActiveFaults

Array = NDArray[np.float64]


@dataclass
class ArmModel:
    """Joint positions ``q`` and target (rad, shape (6,)), joint speed (rad/s)."""

    faults: ActiveFaults
    speed: float
    q: Array
    target: Array

    @classmethod
    def stowed(cls, speed_rad_s: float, faults: ActiveFaults) -> ArmModel:
        return cls(faults, float(speed_rad_s), mounts.STOW_Q.copy(), mounts.STOW_Q.copy())

    def command(self, q: ArrayLike) -> None:
        if self.faults.has("arm-fault"):
            msg = "arm: fault (motors disabled, not responding to commands)"
            raise HardwareError(msg)
        qa = np.asarray(q, dtype=np.float64).reshape(6)
        if not z1.within_limits(qa, 1e-6):
            msg = f"arm: joint target outside the Z1's limits: {np.round(qa, 3).tolist()}"
            raise HardwareError(msg)
        self.target = z1.clip_to_limits(qa)

    def stop(self) -> None:
        self.target = self.q.copy()

    def at_target(self, tol_rad: float = 1e-3) -> bool:
        return bool(np.max(np.abs(self.q - self.target)) <= tol_rad)

    def set_joints(self, q: ArrayLike) -> None:
        """Teleport the arm (tests and scene set-up; not a device command)."""
        qa = z1.clip_to_limits(q)
        self.q = qa.copy()
        self.target = qa.copy()

    def step(self, h: float) -> None:
        """Advance ``h`` seconds."""
        if self.faults.has("arm-fault"):
            # motors off: the shoulder and elbow sag under gravity until they rest on a limit
            sag = np.array([0.0, -0.12, 0.10, -0.05, 0.0, 0.0]) * h
            self.q = z1.clip_to_limits(self.q + sag)
            self.target = self.q.copy()
            return
        d = self.target - self.q
        m = float(np.max(np.abs(d)))
        if m < 1e-12:
            return
        f = min(1.0, self.speed * h / m)
        self.q = self.q + f * d
