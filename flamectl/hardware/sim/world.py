"""The simulated world shared by every ``sim`` device: it composes the world's state, the device
models that read and change it, and fault injection, and advances them together.

Build it with :meth:`SimWorld.from_config` (``open_robot`` does); its :attr:`SimWorld.clock` is the
simulated clock of every device (``clock.sleep(dt)`` advances the world). Frames: ``world`` is the
true, fixed ground frame (z up, ground at z = 0); ``odom`` is the base's odometry frame, equal to
``world`` at t = 0 and drifting away from it as the base walks (``truth.T_world_odom()``).

The parts (each its own module):

- :attr:`SimWorld.env` — the state (:mod:`~.environment`): time, field and flaming heat map, wind,
  flame physics, people and boards in the scene;
- device models: :attr:`SimWorld.base` (:mod:`~.base`, Spot), :attr:`SimWorld.arm` (:mod:`~.arm`,
  the Z1's joints), :attr:`SimWorld.rig` (:mod:`~.rig`, the true mounting and frame chain),
  :attr:`SimWorld.cameras` (:mod:`~.cameras`, the sensors' renderers), and the torch (relay
  channels, gas valve, igniter, burner head: :attr:`SimWorld.torch` and the torch methods here);
- fault injection (:meth:`SimWorld.inject`, :meth:`SimWorld.clear`; :mod:`~.injection` says what
  each fault in :data:`FAULTS` does), recorded in :attr:`SimWorld.faults`.

Ground truth for scoring (mission logic must not use it): :attr:`SimWorld.truth`, a
:class:`~.truth.SimTruth` — ``weeds()``, ``crops()``, ``plants()``, ``flame()`` (the true flame in the
true nozzle frame; score a fit with :func:`flamectl.hardware.sim.scoring.compare_fit`), ``heat_map()`` /
``hot_mask()``, ``T_world_odom()``, ``T_world_body()``, ``T_world_nozzle()``, ``extrinsics()`` /
``intrinsics()`` (the true mounting), ``gas_open`` (the physical valve), ``unburnt_gas_s``.

Calibration boards: :meth:`SimWorld.place_board` puts a board (a
:class:`flamectl.calibration.boards.Board` or any :class:`flamectl.geometry.board_render.BoardPattern`,
or any object with ``render_reflectance(camera, T_cam_board) -> (reflectance, coverage)`` images)
into the scene at ``T_parent_board`` with ``parent`` one of ``world``, ``odom``, ``body``, ``ee`` or
``nozzle`` (a board on the nozzle moves with the arm). A heated board shows in the thermal cameras
(ink at ``hot_K``, default ambient + 25 K), a printed one in the colour camera.
:meth:`remove_board` takes it away.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.config.schema import Config, SimConfig
from flamectl.errors import HardwareError
from flamectl.geometry.transforms import compose
from flamectl.hardware.sim.arm import ArmModel
from flamectl.hardware.sim.base import BaseModel
from flamectl.hardware.sim.cameras import Cameras
from flamectl.hardware.sim.clock import SimClock
from flamectl.hardware.sim.environment import Environment
from flamectl.hardware.sim.faults import FAULTS, THERMAL_CAMERAS, ActiveFaults
from flamectl.hardware.sim.field import Field
from flamectl.hardware.sim.flame import FlameState
from flamectl.hardware.sim.injection import FaultInjector
from flamectl.hardware.sim.rig import Rig
from flamectl.hardware.sim.scene import Person, SceneView
from flamectl.hardware.sim.truth import SimTruth

if TYPE_CHECKING:
    from flamectl.io.valve_state import ValveFile

Array = NDArray[np.float64]

__all__ = ["FAULTS", "THERMAL_CAMERAS", "SimTruth", "SimWorld"]

_SUBSTEP_S = 0.02


class SimWorld:
    """The simulated field and robot (see the module docstring)."""

    def __init__(self, config: Config, seed: int) -> None:
        sc: SimConfig = config.sim
        self.config = config
        self.sim = sc
        self.seed = int(seed)
        ss = np.random.SeedSequence(self.seed)
        (r_field, r_wind, r_flame, r_calib, r_cam0, r_cam1, r_rgbd, r_base, r_torch, r_person) = [
            np.random.default_rng(s) for s in ss.spawn(10)
        ]
        self._rng_torch = r_torch
        self.faults = ActiveFaults()
        self.env = Environment(sc, r_field, r_wind, r_flame, config.plot)
        self.base = BaseModel.create(sc, config.base.max_speed_mps, r_base, self.faults)
        self.arm = ArmModel.stowed(config.arm.max_joint_speed_rad_s, self.faults)
        self.rig = Rig(sc, r_calib, self.base, self.arm)
        self.cameras = Cameras(sc, self.rig.true_intrinsics, r_cam0, r_cam1, r_rgbd)
        # torch: relay channels (1-based numbering in the config), valve, igniter, flame
        n_ch = 8 if max(config.torch.gas_channel, config.torch.igniter_channel) <= 8 else 16
        self.torch: dict[str, Any] = {
            "channels": [False] * n_ch,
            "gas_ch": config.torch.gas_channel,
            "ign_ch": config.torch.igniter_channel,
            "connected": True,
            "lit": False,
            "intensity": 0.0,
            "ignite_at": None,
            "ignite_ok": False,
            "unburnt_s": 0.0,
            "heartbeat_t": 0.0,
            "watchdog_tripped": False,
            "burner_K": 0.0,
            "burner_len_m": 0.01,
        }
        self._deposit_dt = 0.0  # flame time not yet deposited as heat on the ground, s
        self.injector = FaultInjector(self.faults, self.env, self.base, self.torch, r_person)
        self.clock = SimClock(self.step, lambda: self.env.t, realtime=sc.realtime)
        self.truth = SimTruth(self)

    @classmethod
    def from_config(cls, config: Config, seed: int | None = None) -> SimWorld:
        """A world for ``config`` (``seed`` overrides ``config.sim.seed``)."""
        return cls(config, config.sim.seed if seed is None else seed)

    # ------------------------------------------------------------------ state
    # the torch's relay, valve and burner (below) and the devices read the environment through these
    @property
    def t(self) -> float:
        """Simulated time, s."""
        return self.env.t

    @property
    def field(self) -> Field:
        return self.env.field

    @property
    def heat_marks(self) -> list[tuple[float, float, NDArray[np.float32]]]:
        return self.env.heat_marks

    # ------------------------------------------------------------------ frames
    def T_world_odom(self) -> Array:
        return self.base.T_world_odom()

    def T_world_body(self) -> Array:
        return self.base.T_world_body()

    def T_world_nozzle(self) -> Array:
        return self.rig.T_world_nozzle()

    def T_world_camera(self, name: str) -> Array:
        return self.rig.T_world_camera(name)

    # ------------------------------------------------------------------ faults, boards, people
    def inject(self, name: str) -> None:
        """Inject a fault (names and effects: :mod:`~.injection`)."""
        self.injector.inject(name)

    def clear(self, name: str | None = None) -> None:
        """Clear one fault (or all, and remove injected people)."""
        self.injector.clear(name)

    def has_fault(self, base: str, target: str | None = None) -> bool:
        return self.faults.has(base, target)

    def add_person(
        self, position_xy: ArrayLike, goal_xy: ArrayLike | None = None, temp_K: float = 309.0
    ) -> Person:
        """Put a person at a world (x, y) (walking to ``goal_xy`` if given)."""
        return self.env.add_person(position_xy, goal_xy, temp_K)

    def place_board(
        self,
        board: Any,
        T_parent_board: ArrayLike,
        parent: str = "world",
        *,
        heated: bool = True,
        printed: bool = True,
        hot_K: float | None = None,
    ) -> int:
        """Place a calibration board; returns its handle for :meth:`remove_board`."""
        self.rig.T_world_frame(parent)  # validate
        return self.env.add_board(
            board, T_parent_board, parent, heated=heated, printed=printed, hot_K=hot_K
        )

    def remove_board(self, board_id: int | None = None) -> None:
        """Remove one board (or all)."""
        self.env.remove_board(board_id)

    # ------------------------------------------------------------------ torch
    _valve: ValveFile | None = None
    """The torch supervisor's valve-state file: with one attached, the physical valve and igniter
    are what the supervisor process switched (the channels are the relay commands' bookkeeping)."""

    def attach_valve(self, valve: ValveFile) -> None:
        self._valve = valve

    def gas_valve_open(self) -> bool:
        tr = self.torch
        v = self._valve
        return bool(
            tr["connected"]
            and tr["channels"][tr["gas_ch"] - 1]
            and not tr["watchdog_tripped"]
            and (v is None or v.gas)
        )

    def igniter_on(self) -> bool:
        tr = self.torch
        v = self._valve
        return bool(
            tr["connected"] and tr["channels"][tr["ign_ch"] - 1] and (v is None or v.igniter)
        )

    def _relay_channel(self, channel: int) -> dict[str, Any]:
        """The torch state, after checking the relay board answers and has ``channel``."""
        tr = self.torch
        if not tr["connected"]:
            msg = "torch relay: board disconnected (no answer on its port)"
            raise HardwareError(msg)
        if not 1 <= channel <= len(tr["channels"]):
            msg = f"torch relay: no channel {channel} (1..{len(tr['channels'])})"
            raise HardwareError(msg)
        return tr

    def set_channel(self, channel: int, on: bool) -> None:
        tr = self._relay_channel(channel)
        was = tr["channels"][channel - 1]
        tr["channels"][channel - 1] = bool(on)
        if channel == tr["gas_ch"] and on and not was:
            # as the field stands (cooled up to its own last update: no extra cooling step here,
            # which would change the simulation's rounding)
            self.heat_marks.append((self.t, self.field._last_cool_t, self.field.heat_K.copy()))
            tr["watchdog_tripped"] = False
            tr["heartbeat_t"] = self.t
        if channel == tr["ign_ch"] and on and not was:
            # an ignition attempt: sparks light the gas after a short delay, or not at all
            tr["ignite_at"] = self.t + float(self._rng_torch.uniform(0.15, 0.6))
            tr["ignite_ok"] = bool(self._rng_torch.random() < self.sim.ignition_success)

    def get_channel(self, channel: int) -> bool:
        tr = self._relay_channel(channel)
        return bool(tr["channels"][channel - 1])

    def heartbeat(self) -> None:
        if not self.torch["connected"]:
            msg = "torch unit: disconnected (no answer on its port)"
            raise HardwareError(msg)
        self.torch["heartbeat_t"] = self.t

    # ------------------------------------------------------------------ flame and images
    def flame_state(self) -> FlameState | None:
        """The flame now (world frame), or None if it is out."""
        return self.env.flame(self.torch["intensity"], self.T_world_nozzle)

    def scene(self, with_flame: bool = True) -> SceneView:
        env = self.env
        boards = [
            (b, compose(self.rig.T_world_frame(b.parent), b.T_parent_board))
            for b in env.boards.values()
        ]
        env.field.cool(env.t)
        return SceneView(
            field=env.field,
            ambient_K=env.ambient_K,
            sky_K=env.sky_K,
            flame=self.flame_state() if with_flame else None,
            T_world_nozzle=self.T_world_nozzle(),
            burner_excess_K=float(self.torch["burner_K"]),
            burner_heated_m=float(self.torch["burner_len_m"]),
            persons=list(env.persons),
            boards=boards,
        )

    def render_thermal(self, name: str, drift_K: float = 0.0) -> NDArray[np.float32]:
        """A thermal image (Kelvin) of camera ``cam0`` or ``cam1`` now."""
        r = self.cameras.thermal_renderer(name)
        return r.render(self.T_world_camera(name), self.scene(), drift_K)

    def render_rgbd(self) -> tuple[NDArray[np.uint8], NDArray[np.float32]]:
        return self.cameras.rgbd.render(self.T_world_camera("rgbd"), self.scene(with_flame=False))

    # ------------------------------------------------------------------ dynamics
    def step(self, dt: float) -> None:
        """Advance the world by ``dt`` seconds (the clock's sleep calls this)."""
        remaining = float(dt)
        while remaining > 1e-12:
            h = min(remaining, _SUBSTEP_S)
            self._substep(h)
            remaining -= h

    def _substep(self, h: float) -> None:
        # the order is the simulation's: time and wind, base, arm, torch, people and cooling
        self.env.advance(h)
        self.base.step(h)
        self.arm.step(h)
        self._step_torch(h)
        self.env.settle(h)

    def _step_torch(self, h: float) -> None:
        tr = self.torch
        t = self.t
        if (
            self.sim.torch_hardware_watchdog
            and tr["connected"]
            and tr["channels"][tr["gas_ch"] - 1]
            and t - tr["heartbeat_t"] > self.config.torch.unit_timeout_s
        ):
            tr["watchdog_tripped"] = True
        gas = self.gas_valve_open()
        if not gas:
            tr["lit"] = False
        elif not tr["lit"]:
            tr["unburnt_s"] += h
            if (
                self.igniter_on()
                and tr["ignite_at"] is not None
                and t >= tr["ignite_at"]
                and tr["ignite_ok"]
                and not self.has_fault("flame-out")
            ):
                tr["lit"] = True
        if not self.igniter_on():
            tr["ignite_at"] = None
        if tr["lit"]:
            tr["intensity"] = min(1.0, tr["intensity"] + h / 0.25)
        else:
            tr["intensity"] = max(0.0, tr["intensity"] - h / 0.08)
        # the burner head: the nozzle face heats within a fraction of a second of ignition, and the
        # heat creeps back along the head (heated length growing to ~12 cm over ~6 s); it cools
        # slowly once out
        target = 85.0 * tr["intensity"]
        tau = 0.3 if target > tr["burner_K"] else 40.0
        tr["burner_K"] += (target - tr["burner_K"]) * (1.0 - np.exp(-h / tau))
        len_target = 0.07 if tr["lit"] else 0.12
        tr["burner_len_m"] += (len_target - tr["burner_len_m"]) * (
            1.0 - np.exp(-h / (6.0 if tr["lit"] else 60.0))
        )
        # heat deposition where the flame touches the ground and the plants (every 0.1 s)
        if tr["intensity"] > 1e-3:
            self._deposit_dt += h
            if self._deposit_dt >= 0.1 - 1e-9 and self.T_world_nozzle()[2, 3] < 1.2:
                st = self.flame_state()
                if st is not None:
                    self.field.cool(t)
                    self.field.deposit(st, self._deposit_dt)
                self._deposit_dt = 0.0
        else:
            self._deposit_dt = 0.0
