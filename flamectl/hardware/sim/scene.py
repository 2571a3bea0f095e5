"""What stands in the simulated scene besides the ground and the flame (people, calibration boards),
and :class:`SceneView`, the snapshot of the world that the renderers (:mod:`~.render`) draw.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flamectl.hardware.sim.field import Field
from flamectl.hardware.sim.flame import FlameState

Array = NDArray[np.float64]


@dataclass
class Person:
    """A warm, person-sized vertical cylinder walking in the world (x, y) toward ``goal``."""

    position: Array
    goal: Array
    speed_mps: float = 1.1
    radius_m: float = 0.22
    height_m: float = 1.75
    temp_K: float = 309.0

    def step(self, dt: float) -> None:
        d = self.goal - self.position
        n = float(np.linalg.norm(d))
        if n > 1e-6:
            self.position = self.position + d * min(1.0, self.speed_mps * dt / n)


@dataclass
class BoardPlacement:
    """A calibration board placed in the scene (see :meth:`SimWorld.place_board`)."""

    board: Any
    T_parent_board: Array
    parent: str
    heated: bool = True
    printed: bool = True
    hot_K: float | None = None
    id: int = 0


@dataclass
class SceneView:
    """What the renderers need of the world at one instant (all world frame)."""

    field: Field
    ambient_K: float
    sky_K: float
    flame: FlameState | None
    T_world_nozzle: Array
    burner_excess_K: float
    burner_heated_m: float = 0.12
    # `dataclasses.field`: the attribute `field` above shadows the bare name for type checkers
    persons: list[Person] = dataclasses.field(default_factory=list)
    boards: list[tuple[BoardPlacement, Array]] = dataclasses.field(default_factory=list)
    """(placement, T_world_board) of every board in the scene."""
