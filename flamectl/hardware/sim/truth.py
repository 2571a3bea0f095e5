"""Ground truth of the simulated world, for scoring and tests — never for mission logic.

:class:`SimTruth` is ``SimWorld.truth``: plants, true poses, the true mounting, the flame in the
true nozzle frame (score a fit with :func:`flamectl.hardware.sim.scoring.compare_fit`), the heat
flaming left on the ground, the physical gas valve.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.geometry.camera import PinholeCamera
from flamectl.hardware.interfaces import Pose2D
from flamectl.hardware.sim.base import BaseModel
from flamectl.hardware.sim.environment import Environment
from flamectl.hardware.sim.field import Plant
from flamectl.hardware.sim.flame import DEFAULT_THRESHOLD_K, FlameState, FlameTruth
from flamectl.hardware.sim.rig import Rig

Array = NDArray[np.float64]


class _World(Protocol):
    """What the truth reads of :class:`~.world.SimWorld`."""

    env: Environment
    base: BaseModel
    rig: Rig
    torch: dict[str, Any]

    def gas_valve_open(self) -> bool: ...

    def flame_state(self) -> FlameState | None: ...


class SimTruth:
    """Ground truth of a :class:`~.world.SimWorld` (for scoring and tests; not for mission logic)."""

    def __init__(self, world: _World) -> None:
        self._w = world

    # plants
    def plants(self) -> list[Plant]:
        return list(self._w.env.field.plants)

    def weeds(self) -> list[Plant]:
        return [p for p in self._w.env.field.plants if p.kind == "weed"]

    def crops(self) -> list[Plant]:
        return [p for p in self._w.env.field.plants if p.kind == "crop"]

    def plant(self, plant_id: str) -> Plant:
        for p in self._w.env.field.plants:
            if p.id == plant_id:
                return p
        msg = f"no plant {plant_id!r}"
        raise KeyError(msg)

    # poses
    def T_world_odom(self) -> Array:
        return self._w.base.T_world_odom()

    def T_world_body(self) -> Array:
        return self._w.base.T_world_body()

    def T_world_nozzle(self) -> Array:
        return self._w.rig.T_world_nozzle()

    def T_world_camera(self, name: str) -> Array:
        return self._w.rig.T_world_camera(name)

    def base_pose(self) -> Pose2D:
        b = self._w.base
        return Pose2D(b.x, b.y, b.yaw, "world")

    def to_world(self, points: ArrayLike, frame: str = "odom") -> Array:
        """Points (N, 3) from ``odom`` or ``body`` into the world frame."""
        T = self.T_world_odom() if frame == "odom" else self.T_world_body()
        P = np.asarray(points, dtype=np.float64)
        return P @ T[:3, :3].T + T[:3, 3]

    def extrinsics(self) -> dict[str, Array]:
        """The true mounting, by the names of :attr:`flamectl.hardware.interfaces.Robot.extrinsics`."""
        return {k: v.copy() for k, v in self._w.rig.true_extrinsics.items()}

    def intrinsics(self) -> dict[str, PinholeCamera]:
        return dict(self._w.rig.true_intrinsics)

    # flame and heat
    @property
    def flame_lit(self) -> bool:
        return bool(self._w.torch["lit"])

    @property
    def gas_open(self) -> bool:
        """The physical gas valve (not what the relay reports)."""
        return self._w.gas_valve_open()

    @property
    def unburnt_gas_s(self) -> float:
        """Seconds the gas has flowed without a flame, in total."""
        return float(self._w.torch["unburnt_s"])

    def flame(self, threshold_K: float = DEFAULT_THRESHOLD_K) -> FlameTruth | None:
        """The flame now, in the true nozzle frame {H}, or None if it is not lit."""
        st = self._w.flame_state()
        return None if st is None else st.truth(threshold_K)

    def flame_state(self) -> FlameState | None:
        return self._w.flame_state()

    def wind(self) -> Array:
        env = self._w.env
        return env.wind.at(env.t)

    def heat_map(self) -> tuple[NDArray[np.float32], Array, float]:
        """(excess K left by flaming (H, W), world (x, y) of cell (0, 0), cell size m)."""
        env = self._w.env
        f = env.field
        f.cool(env.t)
        return f.heat_K.copy(), f.origin.copy(), f.res_m

    def heat_since(self, t: float) -> NDArray[np.float32]:
        """The heat excess (K, grid of :meth:`heat_map`) added by the burns that began at or after
        time ``t`` (s): now minus what was there when the first of them opened the gas, cooled
        since then as the field cools (the heat cap makes it a slight underestimate)."""
        env = self._w.env
        f = env.field
        f.cool(env.t)
        marks = [m for m in env.heat_marks if m[0] >= t - 1e-6]
        if not marks:
            return np.zeros_like(f.heat_K)
        _, t_valid, before = marks[0]
        decay = np.float32(np.exp(-(env.t - t_valid) / f.cool_tau_s))
        return np.maximum(f.heat_K - before * decay, np.float32(0.0))

    def hot_mask(self, excess_K: float = 15.0) -> NDArray[np.bool_]:
        """Ground cells heated by flaming more than ``excess_K`` (same grid as :meth:`heat_map`)."""
        env = self._w.env
        f = env.field
        f.cool(env.t)
        return np.asarray(f.heat_K > excess_K)

    def ground_temperature(self, x: ArrayLike, y: ArrayLike) -> NDArray[np.float32]:
        env = self._w.env
        f = env.field
        f.cool(env.t)
        return f.ground_temperature(
            np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        )
