"""Fault injection into the simulated world (``SimWorld.inject`` / ``SimWorld.clear``).

The names and their effects (:data:`~.faults.FAULTS`):

- ``thermal-dropout`` (or ``thermal-dropout:cam0`` / ``:cam1``): the camera(s) stop delivering;
  ``read()`` waits its timeout and raises HardwareError.
- ``flame-out``: the flame goes out while the gas stays open (and will not relight until cleared).
- ``relay-disconnect``: the torch relay board vanishes: every further relay/torch call raises
  HardwareError. The gas valve is a normally-closed spring-return solenoid, so losing the board's
  power closes it: the gas is physically shut and the flame dies (``truth.gas_open`` is False).
  A reconnected board comes back with every channel off.
- ``arm-fault``: the arm's motors drop out: it sags off its commanded pose, and every motion
  command raises HardwareError (``joint_positions()`` still reports the sagging pose).
- ``estop``: the base's E-stop engages: ``health().estop_engaged``, motion stops, the body settles
  down; walking raises HardwareError.
- ``lease-loss``: ``health().lease_ok`` becomes False; base commands raise HardwareError.
- ``gust``: a sudden 6 m/s gust for 3 s (one-shot).
- ``person``: a warm (~309 K) person-sized figure walks into the thermal views and stops ~1 m
  from the robot (one-shot; clearing every fault removes the people).

Lasting faults are recorded in :class:`~.faults.ActiveFaults`, which the device models consult;
this module applies the one-off effects on the world's parts.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from flamectl.hardware.sim.base import BaseModel
from flamectl.hardware.sim.environment import Environment
from flamectl.hardware.sim.faults import FAULTS, THERMAL_CAMERAS, ActiveFaults
from flamectl.hardware.sim.scene import Person


class FaultInjector:
    """Injects and clears faults on the environment, the base and the torch state
    (``SimWorld.torch``: its ``lit``, ``connected`` and ``channels`` entries)."""

    def __init__(
        self,
        active: ActiveFaults,
        env: Environment,
        base: BaseModel,
        torch: dict[str, Any],
        rng_person: np.random.Generator,
    ) -> None:
        self.active = active
        self.env = env
        self.base = base
        self.torch = torch
        self.rng_person = rng_person

    def inject(self, name: str) -> None:
        """Inject a fault (see the module docstring); ValueError for an unknown name."""
        base, _, target = name.partition(":")
        if base not in FAULTS:
            msg = f"unknown fault {name!r} (known: {', '.join(FAULTS)})"
            raise ValueError(msg)
        if base == "gust":
            self.env.wind.gust(self.env.t, 6.0, 3.0)
            return
        if base == "person":
            self._spawn_person()
            return
        if base == "thermal-dropout" and target and target not in THERMAL_CAMERAS:
            msg = f"thermal-dropout: no thermal camera {target!r} (cam0, cam1)"
            raise ValueError(msg)
        self.active.names.add(name)
        if base == "flame-out":
            self.torch["lit"] = False
        if base == "relay-disconnect":
            self.torch["connected"] = False
            self.torch["lit"] = False
        if base == "estop":
            self.base.engage_estop(self.env.t)

    def clear(self, name: str | None = None) -> None:
        """Clear one fault (or all, and remove injected people). A reconnected relay board comes
        back with every channel off."""
        names = list(self.active.names) if name is None else [name]
        for n in names:
            self.active.names.discard(n)
            if n == "relay-disconnect":
                self.torch["connected"] = True
                self.torch["channels"] = [False] * len(self.torch["channels"])
            if n == "estop":
                self.base.estop_since = None
        if name is None or name == "person":
            self.env.persons.clear()

    def _spawn_person(self) -> None:
        # walks in from the front-left into the flame region seen by the cameras, stops ~1 m away
        T_wb = self.base.T_world_body()
        side = float(self.rng_person.choice([-1.0, 1.0]))
        start_b = np.array([1.6, side * 3.0, 0.0])
        goal_b = np.array([1.2, 0.8, 0.0])  # in front of cam0 (front-left), ~1.2 m away
        start = (T_wb[:3, :3] @ start_b + T_wb[:3, 3])[:2]
        goal = (T_wb[:3, :3] @ goal_b + T_wb[:3, 3])[:2]
        self.env.persons.append(Person(start, goal))
