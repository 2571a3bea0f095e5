"""The simulated world's state that every device model reads and changes: simulated time, the
field with its flaming heat map, the wind, the flame's physics, and what stands in the scene
(people, calibration boards).

It holds no robot: the device models (:mod:`~.base`, :mod:`~.arm`, the torch in :mod:`~.world`,
:mod:`~.cameras`) act on it, and :class:`~.world.SimWorld` advances them all together.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.config.schema import PlotConfig, SimConfig
from flamectl.hardware.sim.field import Field
from flamectl.hardware.sim.flame import FlameModel, FlameSpec, FlameState
from flamectl.hardware.sim.plot_field import plot_field
from flamectl.hardware.sim.scene import BoardPlacement, Person
from flamectl.hardware.sim.wind import Wind, plot_drift

Array = NDArray[np.float64]

_COOL_EVERY_S = 0.5


class Environment:
    """Time ``t`` (s), ``field`` (ground, plants, heat), ``wind``, ``flame_model``, ``persons``,
    ``boards``, and ``heat_marks`` (the heat on the ground whenever the gas opened)."""

    def __init__(
        self,
        sc: SimConfig,
        r_field: np.random.Generator,
        r_wind: np.random.Generator,
        r_flame: np.random.Generator,
        plot: PlotConfig | None = None,
    ) -> None:
        self.t = 0.0
        self.ambient_K = sc.ambient_K
        self.sky_K = sc.sky_K
        # a plot (``flamectl run-plot``) lays out its own rows and weeds
        self.field = (
            plot_field(r_field, sc, plot)
            if plot is not None
            else Field.generate(
                r_field,
                size_m=sc.field_size_m,
                origin_m=sc.field_origin_m,
                ambient_K=sc.ambient_K,
                soil_excess_K=sc.soil_excess_K,
                n_weeds=sc.n_weeds,
                crop_rows_y_m=sc.crop_rows_y_m,
            )
        )

        self.wind = Wind(
            r_wind,
            sc.wind,
            sc.wind_speed_mps,
            sc.wind_direction_deg,
            sc.wind_turbulence,
            sc.gust_rate_per_min,
            sc.gust_strength,
        )
        if plot is not None:
            self.wind.drifting(plot_drift(plot))  # a plot lasts minutes: its mean wind drifts
        self.flame_model = FlameModel(
            FlameSpec(length_m=sc.flame_length_m, core_excess_K=sc.flame_core_K - sc.ambient_K),
            r_flame,
        )
        self.fuel = 1.0
        self.persons: list[Person] = []
        self.boards: dict[int, BoardPlacement] = {}
        self._next_board = 1
        self._flame_cache: tuple[float, FlameState | None] | None = None
        self._last_cool = 0.0
        # (gas-open time, time the heat is cooled up to, heat excess) whenever the gas opens: the
        # truth can tell one burn's heat from another's
        self.heat_marks: list[tuple[float, float, NDArray[np.float32]]] = []

    # ------------------------------------------------------------------ time
    def advance(self, h: float) -> float:
        """Move time on by ``h`` s and the wind with it; the new time. Call :meth:`settle` after
        the device models have stepped."""
        self.t += h
        self.wind.step(self.t)
        return self.t

    def settle(self, h: float) -> None:
        """The rest of a time step: people walk ``h`` s, the ground cools (every 0.5 s)."""
        t = self.t
        for p in self.persons:
            p.step(h)
        if t - self._last_cool >= _COOL_EVERY_S:
            self.field.cool(t)
            self._last_cool = t

    # ------------------------------------------------------------------ flame
    def flame(self, intensity: float, T_world_nozzle: Callable[[], Array]) -> FlameState | None:
        """The flame now (world frame) for a torch burning at ``intensity`` (0..1) from the nozzle
        pose ``T_world_nozzle()``, or None if it is out; the same object all through one instant."""
        if self._flame_cache is not None and self._flame_cache[0] == self.t:
            return self._flame_cache[1]
        st = None
        if intensity > 1e-3:
            st = self.flame_model.state(
                T_world_nozzle(),
                self.wind.at(self.t),
                self.t,
                self.ambient_K,
                intensity=intensity,
                fuel=self.fuel,
            )
        self._flame_cache = (self.t, st)
        return st

    # ------------------------------------------------------------------ scene objects
    def add_person(
        self, position_xy: ArrayLike, goal_xy: ArrayLike | None = None, temp_K: float = 309.0
    ) -> Person:
        """Put a person at a world (x, y) (walking to ``goal_xy`` if given)."""
        p = np.asarray(position_xy, dtype=np.float64).reshape(2)
        g = p if goal_xy is None else np.asarray(goal_xy, dtype=np.float64).reshape(2)
        person = Person(p, g, temp_K=temp_K)
        self.persons.append(person)
        return person

    def add_board(
        self,
        board: Any,
        T_parent_board: ArrayLike,
        parent: str,
        *,
        heated: bool,
        printed: bool,
        hot_K: float | None,
    ) -> int:
        """Place a calibration board; its handle for :meth:`remove_board`."""
        bid = self._next_board
        self._next_board += 1
        self.boards[bid] = BoardPlacement(
            board,
            np.asarray(T_parent_board, dtype=np.float64).copy(),
            parent,
            heated,
            printed,
            hot_K,
            bid,
        )
        return bid

    def remove_board(self, board_id: int | None = None) -> None:
        """Remove one board (or all)."""
        if board_id is None:
            self.boards.clear()
        else:
            self.boards.pop(board_id, None)
