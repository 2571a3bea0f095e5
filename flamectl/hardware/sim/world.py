"""The simulated world shared by every ``sim`` device: field, weather, robot, torch, flame.

Build it with :meth:`SimWorld.from_config` (``open_robot`` does); its :attr:`SimWorld.clock` is the
simulated clock of every device (``clock.sleep(dt)`` advances the world). Frames: ``world`` is the
true, fixed ground frame (z up, ground at z = 0); ``odom`` is the base's odometry frame, equal to
``world`` at t = 0 and drifting away from it as the base walks (``truth.T_world_odom()``).

Ground truth for scoring (mission logic must not use it): :attr:`SimWorld.truth`, a
:class:`SimTruth` — ``weeds()``, ``crops()``, ``plants()`` (positions and extents), ``flame()`` (the
true flame in the true nozzle frame, with ``inside()`` occupancy; score a fit with
:func:`flamectl.hardware.sim.flame.compare_fit`), ``heat_map()`` / ``hot_mask()`` (flaming heat on
the ground), ``T_world_odom()``, ``T_world_body()``, ``T_world_nozzle()``, ``extrinsics()`` /
``intrinsics()`` (the true mounting), ``gas_open`` (the physical valve), ``unburnt_gas_s``.

Fault injection (:meth:`SimWorld.inject`, :meth:`SimWorld.clear`; names in :data:`FAULTS`):

- ``thermal-dropout`` (or ``thermal-dropout:cam0`` / ``:cam1``): the camera(s) stop delivering;
  ``read()`` waits its timeout and raises HardwareError.
- ``flame-out``: the flame goes out while the gas stays open (and will not relight until cleared).
- ``relay-disconnect``: the torch relay board vanishes: every further relay/torch call raises
  HardwareError. The gas valve is a normally-closed spring-return solenoid, so losing the board's
  power closes it: the gas is physically shut and the flame dies (``truth.gas_open`` is False).
- ``arm-fault``: the arm's motors drop out: it sags off its commanded pose, and every motion
  command raises HardwareError (``joint_positions()`` still reports the sagging pose).
- ``estop``: the base's E-stop engages: ``health().estop_engaged``, motion stops, the body settles
  down; walking raises HardwareError.
- ``lease-loss``: ``health().lease_ok`` becomes False; base commands raise HardwareError.
- ``gust``: a sudden 6 m/s gust for 3 s (one-shot).
- ``person``: a warm (~309 K) person-sized figure walks into the thermal views and stops ~1 m
  from the robot (one-shot; :meth:`SimWorld.clear` removes the people).

Calibration boards: :meth:`SimWorld.place_board` puts a board (a
:class:`flamectl.calibration.boards.Board`, or any object with
``render_reflectance(camera, T_cam_board) -> (reflectance, coverage)`` images) into the scene at
``T_parent_board`` with ``parent`` one of ``world``, ``odom``, ``body``, ``ee`` or ``nozzle`` (a board
on the nozzle moves with the arm). A heated board shows in the thermal cameras (ink at ``hot_K``,
default ambient + 25 K), a printed one in the colour camera. :meth:`remove_board` takes it away.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.config.schema import Config, SimConfig
from flamectl.errors import HardwareError
from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import compose, invert, matrix_from_rotvec, se2_matrix
from flamectl.hardware.interfaces import Pose2D
from flamectl.hardware.kinematics import z1
from flamectl.hardware.sim import mounts
from flamectl.hardware.sim.clock import SimClock
from flamectl.hardware.sim.field import Field, Plant
from flamectl.hardware.sim.flame import (
    DEFAULT_THRESHOLD_K,
    FlameModel,
    FlameSpec,
    FlameState,
    FlameTruth,
)
from flamectl.hardware.sim.render import (
    BoardPlacement,
    Person,
    RgbdRenderer,
    SceneView,
    ThermalRenderer,
)
from flamectl.hardware.sim.wind import Wind

if TYPE_CHECKING:
    from flamectl.io.valve_state import ValveFile

Array = NDArray[np.float64]

FAULTS = (
    "thermal-dropout",
    "flame-out",
    "relay-disconnect",
    "arm-fault",
    "estop",
    "lease-loss",
    "gust",
    "person",
)
THERMAL_CAMERAS = ("cam0", "cam1")
_SUBSTEP_S = 0.02


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


def _perturb_pose(T: Array, rng: np.random.Generator, rot_deg: float, trans_m: float) -> Array:
    axis = rng.standard_normal(3)
    axis /= np.linalg.norm(axis)
    dirn = rng.standard_normal(3)
    dirn /= np.linalg.norm(dirn)
    E = matrix_from_rotvec(axis * np.radians(rot_deg), dirn * trans_m)
    return compose(T, E)


def _perturb_camera(
    cam: PinholeCamera, rng: np.random.Generator, focal_frac: float, pp_px: float
) -> PinholeCamera:
    K = cam.K.copy()
    s = 1.0 + focal_frac * float(rng.choice([-1.0, 1.0]))
    K[0, 0] *= s
    K[1, 1] *= s * (1.0 + 0.2 * focal_frac * float(rng.standard_normal()))
    ang = rng.uniform(0, 2 * np.pi)
    K[0, 2] += pp_px * np.cos(ang)
    K[1, 2] += pp_px * np.sin(ang)
    return PinholeCamera(K, cam.dist.copy(), cam.width, cam.height, cam.name)


class SimTruth:
    """Ground truth of a :class:`SimWorld` (for scoring and tests; not for mission logic)."""

    def __init__(self, world: SimWorld) -> None:
        self._w = world

    # plants
    def plants(self) -> list[Plant]:
        return list(self._w.field.plants)

    def weeds(self) -> list[Plant]:
        return [p for p in self._w.field.plants if p.kind == "weed"]

    def crops(self) -> list[Plant]:
        return [p for p in self._w.field.plants if p.kind == "crop"]

    def plant(self, plant_id: str) -> Plant:
        for p in self._w.field.plants:
            if p.id == plant_id:
                return p
        msg = f"no plant {plant_id!r}"
        raise KeyError(msg)

    # poses
    def T_world_odom(self) -> Array:
        return self._w.T_world_odom()

    def T_world_body(self) -> Array:
        return self._w.T_world_body()

    def T_world_nozzle(self) -> Array:
        return self._w.T_world_nozzle()

    def T_world_camera(self, name: str) -> Array:
        return self._w.T_world_camera(name)

    def base_pose(self) -> Pose2D:
        b = self._w.base
        return Pose2D(b["x"], b["y"], b["yaw"], "world")

    def to_world(self, points: ArrayLike, frame: str = "odom") -> Array:
        """Points (N, 3) from ``odom`` or ``body`` into the world frame."""
        T = self.T_world_odom() if frame == "odom" else self.T_world_body()
        P = np.asarray(points, dtype=np.float64)
        return P @ T[:3, :3].T + T[:3, 3]

    def extrinsics(self) -> dict[str, Array]:
        """The true mounting, by the names of :attr:`flamectl.hardware.interfaces.Robot.extrinsics`."""
        return {k: v.copy() for k, v in self._w.true_extrinsics.items()}

    def intrinsics(self) -> dict[str, PinholeCamera]:
        return dict(self._w.true_intrinsics)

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
        return self._w.wind.at(self._w.t)

    def heat_map(self) -> tuple[NDArray[np.float32], Array, float]:
        """(excess K left by flaming (H, W), world (x, y) of cell (0, 0), cell size m)."""
        f = self._w.field
        f.cool(self._w.t)
        return f.heat_K.copy(), f.origin.copy(), f.res_m

    def heat_since(self, t: float) -> NDArray[np.float32]:
        """The heat excess (K, grid of :meth:`heat_map`) added by the burns that began at or after
        time ``t`` (s): now minus what was there when the first of them opened the gas, cooled
        since then as the field cools (the heat cap makes it a slight underestimate)."""
        f = self._w.field
        f.cool(self._w.t)
        marks = [m for m in self._w.heat_marks if m[0] >= t - 1e-6]
        if not marks:
            return np.zeros_like(f.heat_K)
        _, t_valid, before = marks[0]
        decay = np.float32(np.exp(-(self._w.t - t_valid) / f.cool_tau_s))
        return np.maximum(f.heat_K - before * decay, np.float32(0.0))

    def hot_mask(self, excess_K: float = 15.0) -> NDArray[np.bool_]:
        """Ground cells heated by flaming more than ``excess_K`` (same grid as :meth:`heat_map`)."""
        f = self._w.field
        f.cool(self._w.t)
        return np.asarray(f.heat_K > excess_K)

    def ground_temperature(self, x: ArrayLike, y: ArrayLike) -> NDArray[np.float32]:
        f = self._w.field
        f.cool(self._w.t)
        return f.ground_temperature(
            np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        )


class SimWorld:
    """State and dynamics of the simulated field and robot (see the module docstring)."""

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
        self._rng_base = r_base
        self._rng_person = r_person
        self.t = 0.0
        self.clock = SimClock(self.step, lambda: self.t, realtime=sc.realtime)
        self.truth = SimTruth(self)
        self.ambient_K = sc.ambient_K
        # the robot's true mounting: the design perturbed by the calibration error
        design = mounts.nominal_extrinsics()
        self.design_extrinsics = design
        true = dict(design)
        for key in ("T_body_cam0", "T_ee_cam1", "T_ee_rgbd"):
            true[key] = _perturb_pose(
                design[key], r_calib, sc.calib_error_rot_deg, sc.calib_error_trans_m
            )
        self.true_extrinsics = true
        self.true_intrinsics = {
            n: _perturb_camera(c, r_calib, sc.calib_error_focal_frac, sc.calib_error_pp_px)
            if n != "rgbd"
            else c
            for n, c in mounts.nominal_intrinsics().items()
        }
        # field and weather
        self.field = Field.generate(
            r_field,
            size_m=sc.field_size_m,
            origin_m=sc.field_origin_m,
            ambient_K=sc.ambient_K,
            soil_excess_K=sc.soil_excess_K,
            n_weeds=sc.n_weeds,
            crop_rows_y_m=sc.crop_rows_y_m,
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
        self.flame_model = FlameModel(
            FlameSpec(length_m=sc.flame_length_m, core_excess_K=sc.flame_core_K - sc.ambient_K),
            r_flame,
        )
        self._fuel = 1.0
        # renderers
        self.thermal_renderers = {
            "cam0": ThermalRenderer(
                self.true_intrinsics["cam0"],
                r_cam0,
                noise_K=sc.thermal_noise_K,
                fpn_K=sc.thermal_fpn_K,
                offset_K=float(r_cam0.normal(0, 0.4)),
            ),
            "cam1": ThermalRenderer(
                self.true_intrinsics["cam1"],
                r_cam1,
                noise_K=sc.thermal_noise_K,
                fpn_K=sc.thermal_fpn_K,
                offset_K=float(r_cam1.normal(0, 0.4)),
            ),
        }
        self.rgbd_renderer = RgbdRenderer(
            self.true_intrinsics["rgbd"], r_rgbd, depth_noise_m=sc.depth_noise_m
        )
        # base: true pose in world, estimate in odom
        self.base: dict[str, Any] = {
            "x": 0.0,
            "y": 0.0,
            "yaw": 0.0,
            "ox": 0.0,
            "oy": 0.0,
            "oyaw": 0.0,
            "vx": 0.0,
            "vy": 0.0,
            "wz": 0.0,
            "height": mounts.BODY_HEIGHT_M if sc.start_standing else mounts.SIT_HEIGHT_M,
            "standing": bool(sc.start_standing),
            "goal": None,
            "max_speed": float(config.base.max_speed_mps),
            "scale_err": float(r_base.normal(0.0, sc.odom_drift_frac)),
            "yaw_err_per_m": float(np.radians(r_base.normal(0.0, sc.odom_yaw_drift_deg_per_m))),
            "estop_since": None,
        }
        # arm
        self.arm: dict[str, Any] = {
            "q": mounts.STOW_Q.copy(),
            "target": mounts.STOW_Q.copy(),
            "speed": float(config.arm.max_joint_speed_rad_s),
        }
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
        self.faults: set[str] = set()
        self.persons: list[Person] = []
        self.boards: dict[int, BoardPlacement] = {}
        self._next_board = 1
        self._flame_cache: tuple[float, FlameState | None] | None = None
        self._last_cool = 0.0
        self._deposit_dt = 0.0
        # (gas-open time, time the heat is cooled up to, heat excess) whenever the gas opens: the
        # truth can tell one burn's heat from another's
        self.heat_marks: list[tuple[float, float, NDArray[np.float32]]] = []

    @classmethod
    def from_config(cls, config: Config, seed: int | None = None) -> SimWorld:
        """A world for ``config`` (``seed`` overrides ``config.sim.seed``)."""
        return cls(config, config.sim.seed if seed is None else seed)

    # ------------------------------------------------------------------ frames
    def T_world_odom(self) -> Array:
        b = self.base
        T_wb = se2_matrix(b["x"], b["y"], b["yaw"])
        T_ob = se2_matrix(b["ox"], b["oy"], b["oyaw"])
        return compose(T_wb, invert(T_ob))

    def T_world_body(self) -> Array:
        b = self.base
        return se2_matrix(b["x"], b["y"], b["yaw"], b["height"])

    def T_odom_body_measured(self) -> Array:
        b = self.base
        return se2_matrix(b["ox"], b["oy"], b["oyaw"], b["height"])

    def T_world_ee(self) -> Array:
        return compose(
            self.T_world_body(),
            self.true_extrinsics["T_body_arm"],
            z1.forward_kinematics(self.arm["q"]),
        )

    def T_world_nozzle(self) -> Array:
        return compose(self.T_world_ee(), self.true_extrinsics["T_ee_nozzle"])

    def T_world_camera(self, name: str) -> Array:
        if name == "cam0":
            return compose(self.T_world_body(), self.true_extrinsics["T_body_cam0"])
        if name == "cam1":
            return compose(self.T_world_ee(), self.true_extrinsics["T_ee_cam1"])
        if name == "rgbd":
            return compose(self.T_world_ee(), self.true_extrinsics["T_ee_rgbd"])
        msg = f"the simulator has no camera named {name!r} (cam0, cam1, rgbd)"
        raise HardwareError(msg)

    def _T_world_parent(self, parent: str) -> Array:
        if parent == "world":
            return np.eye(4)
        if parent == "odom":
            return self.T_world_odom()
        if parent == "body":
            return self.T_world_body()
        if parent == "ee":
            return self.T_world_ee()
        if parent == "nozzle":
            return self.T_world_nozzle()
        msg = f"unknown board parent frame {parent!r} (world, odom, body, ee, nozzle)"
        raise ValueError(msg)

    # ------------------------------------------------------------------ faults, boards, people
    def inject(self, name: str) -> None:
        """Inject a fault (see the module docstring for the names and their effects)."""
        base, _, target = name.partition(":")
        if base not in FAULTS:
            msg = f"unknown fault {name!r} (known: {', '.join(FAULTS)})"
            raise ValueError(msg)
        if base == "gust":
            self.wind.gust(self.t, 6.0, 3.0)
            return
        if base == "person":
            self._spawn_person()
            return
        if base == "thermal-dropout" and target and target not in THERMAL_CAMERAS:
            msg = f"thermal-dropout: no thermal camera {target!r} (cam0, cam1)"
            raise ValueError(msg)
        self.faults.add(name)
        if base == "flame-out":
            self.torch["lit"] = False
        if base == "relay-disconnect":
            self.torch["connected"] = False
            self.torch["lit"] = False
        if base == "estop":
            self.base["estop_since"] = self.t
            self.base["goal"] = None

    def clear(self, name: str | None = None) -> None:
        """Clear one fault (or all, and remove injected people). A reconnected relay board comes
        back with every channel off."""
        names = list(self.faults) if name is None else [name]
        for n in names:
            self.faults.discard(n)
            if n == "relay-disconnect":
                self.torch["connected"] = True
                self.torch["channels"] = [False] * len(self.torch["channels"])
            if n == "estop":
                self.base["estop_since"] = None
        if name is None or name == "person":
            self.persons.clear()

    def has_fault(self, base: str, target: str | None = None) -> bool:
        if base in self.faults:
            return True
        return target is not None and f"{base}:{target}" in self.faults

    def _spawn_person(self) -> None:
        # walks in from the front-left into the flame region seen by the cameras, stops ~1 m away
        T_wb = self.T_world_body()
        side = float(self._rng_person.choice([-1.0, 1.0]))
        start_b = np.array([1.6, side * 3.0, 0.0])
        goal_b = np.array([1.2, 0.8, 0.0])  # in front of cam0 (front-left), ~1.2 m away
        start = (T_wb[:3, :3] @ start_b + T_wb[:3, 3])[:2]
        goal = (T_wb[:3, :3] @ goal_b + T_wb[:3, 3])[:2]
        self.persons.append(Person(start, goal))

    def add_person(
        self, position_xy: ArrayLike, goal_xy: ArrayLike | None = None, temp_K: float = 309.0
    ) -> Person:
        """Put a person at a world (x, y) (walking to ``goal_xy`` if given)."""
        p = np.asarray(position_xy, dtype=np.float64).reshape(2)
        g = p if goal_xy is None else np.asarray(goal_xy, dtype=np.float64).reshape(2)
        person = Person(p, g, temp_K=temp_K)
        self.persons.append(person)
        return person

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
        self._T_world_parent(parent)  # validate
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

    # ------------------------------------------------------------------ arm
    def arm_command(self, q: ArrayLike) -> None:
        if self.has_fault("arm-fault"):
            msg = "arm: fault (motors disabled, not responding to commands)"
            raise HardwareError(msg)
        qa = np.asarray(q, dtype=np.float64).reshape(6)
        if not z1.within_limits(qa, 1e-6):
            msg = f"arm: joint target outside the Z1's limits: {np.round(qa, 3).tolist()}"
            raise HardwareError(msg)
        self.arm["target"] = z1.clip_to_limits(qa)

    def arm_stop(self) -> None:
        self.arm["target"] = self.arm["q"].copy()

    def arm_at_target(self, tol_rad: float = 1e-3) -> bool:
        return bool(np.max(np.abs(self.arm["q"] - self.arm["target"])) <= tol_rad)

    def set_arm_joints(self, q: ArrayLike) -> None:
        """Teleport the arm (tests and scene set-up; not a device command)."""
        qa = z1.clip_to_limits(q)
        self.arm["q"] = qa.copy()
        self.arm["target"] = qa.copy()

    # ------------------------------------------------------------------ base
    def base_command_goal(self, x: float, y: float, yaw: float) -> None:
        self._check_base()
        if not self.base["standing"]:
            msg = "base: not standing (call stand() first)"
            raise HardwareError(msg)
        self.base["goal"] = (float(x), float(y), float(yaw))

    def _check_base(self) -> None:
        if self.has_fault("estop"):
            msg = "base: E-stop engaged"
            raise HardwareError(msg)
        if self.has_fault("lease-loss"):
            msg = "base: lease lost (another client took the robot)"
            raise HardwareError(msg)

    def base_stand(self, stand: bool) -> None:
        self._check_base()
        self.base["standing"] = bool(stand)
        if not stand:
            self.base["goal"] = None

    def base_stop(self) -> None:
        self.base["goal"] = None

    def base_moving(self) -> bool:
        b = self.base
        return bool(abs(b["vx"]) + abs(b["vy"]) + abs(b["wz"]) > 1e-3)

    def teleport_base(self, x: float, y: float, yaw: float) -> None:
        """Put the base at a world pose (scene set-up; the odometry is reset to agree)."""
        b = self.base
        b.update(x=float(x), y=float(y), yaw=float(yaw), ox=float(x), oy=float(y), oyaw=float(yaw))
        b.update(vx=0.0, vy=0.0, wz=0.0, goal=None)

    # ------------------------------------------------------------------ flame
    def flame_state(self) -> FlameState | None:
        """The flame now (world frame), or None if it is out."""
        if self._flame_cache is not None and self._flame_cache[0] == self.t:
            return self._flame_cache[1]
        st = None
        tr = self.torch
        if tr["intensity"] > 1e-3:
            st = self.flame_model.state(
                self.T_world_nozzle(),
                self.wind.at(self.t),
                self.t,
                self.ambient_K,
                intensity=tr["intensity"],
                fuel=self._fuel,
            )
        self._flame_cache = (self.t, st)
        return st

    def scene(self, with_flame: bool = True) -> SceneView:
        boards = [
            (b, compose(self._T_world_parent(b.parent), b.T_parent_board))
            for b in self.boards.values()
        ]
        self.field.cool(self.t)
        return SceneView(
            field=self.field,
            ambient_K=self.ambient_K,
            sky_K=self.sim.sky_K,
            flame=self.flame_state() if with_flame else None,
            T_world_nozzle=self.T_world_nozzle(),
            burner_excess_K=float(self.torch["burner_K"]),
            burner_heated_m=float(self.torch["burner_len_m"]),
            persons=list(self.persons),
            boards=boards,
        )

    def render_thermal(self, name: str, drift_K: float = 0.0) -> NDArray[np.float32]:
        """A thermal image (Kelvin) of camera ``cam0`` or ``cam1`` now."""
        r = self.thermal_renderers.get(name)
        if r is None:
            msg = f"the simulator has no thermal camera named {name!r} (cam0, cam1)"
            raise HardwareError(msg)
        return r.render(self.T_world_camera(name), self.scene(), drift_K)

    def render_rgbd(self) -> tuple[NDArray[np.uint8], NDArray[np.float32]]:
        return self.rgbd_renderer.render(self.T_world_camera("rgbd"), self.scene(with_flame=False))

    # ------------------------------------------------------------------ dynamics
    def step(self, dt: float) -> None:
        """Advance the world by ``dt`` seconds (the clock's sleep calls this)."""
        remaining = float(dt)
        while remaining > 1e-12:
            h = min(remaining, _SUBSTEP_S)
            self._substep(h)
            remaining -= h

    def _substep(self, h: float) -> None:
        self.t += h
        t = self.t
        self.wind.step(t)
        self._step_base(h)
        self._step_arm(h)
        self._step_torch(h)
        for p in self.persons:
            p.step(h)
        if t - self._last_cool >= 0.5:
            self.field.cool(t)
            self._last_cool = t

    def _step_base(self, h: float) -> None:
        b = self.base
        if b["estop_since"] is not None:
            b.update(vx=0.0, vy=0.0, wz=0.0, goal=None, standing=False)
            b["height"] = max(mounts.SIT_HEIGHT_M, b["height"] - 0.4 * h)
            return
        target_h = mounts.BODY_HEIGHT_M if b["standing"] else mounts.SIT_HEIGHT_M
        dh = target_h - b["height"]
        b["height"] += float(np.clip(dh, -0.4 * h, 0.4 * h))
        vx_d = vy_d = wz_d = 0.0
        if b["goal"] is not None and b["standing"]:
            gx, gy, gyaw = b["goal"]
            ex, ey = gx - b["ox"], gy - b["oy"]
            c, s = np.cos(b["oyaw"]), np.sin(b["oyaw"])
            bx, by = c * ex + s * ey, -s * ex + c * ey
            dist = float(np.hypot(bx, by))
            vmax = b["max_speed"]
            sp = min(vmax, 1.2 * dist)
            if dist > 1e-9:
                vx_d, vy_d = sp * bx / dist, sp * by / dist
            wz_d = float(np.clip(1.5 * _wrap(gyaw - b["oyaw"]), -0.8, 0.8))
        # acceleration limits
        amax, alpha = 0.8, 2.0
        b["vx"] += float(np.clip(vx_d - b["vx"], -amax * h, amax * h))
        b["vy"] += float(np.clip(vy_d - b["vy"], -amax * h, amax * h))
        b["wz"] += float(np.clip(wz_d - b["wz"], -alpha * h, alpha * h))
        vx, vy, wz = b["vx"], b["vy"], b["wz"]
        if abs(vx) + abs(vy) + abs(wz) < 1e-9:
            return
        # odometry integrates the commanded motion; the truth has scale and yaw errors and noise
        c, s = np.cos(b["oyaw"]), np.sin(b["oyaw"])
        b["ox"] += (c * vx - s * vy) * h
        b["oy"] += (s * vx + c * vy) * h
        b["oyaw"] = _wrap(b["oyaw"] + wz * h)
        speed = float(np.hypot(vx, vy))
        k = 1.0 + b["scale_err"]
        n = (
            self._rng_base.standard_normal(3)
            * np.array([0.002, 0.002, 0.002])
            * np.sqrt(h)
            * (speed + abs(wz))
        )
        c, s = np.cos(b["yaw"]), np.sin(b["yaw"])
        b["x"] += (c * vx - s * vy) * k * h + n[0]
        b["y"] += (s * vx + c * vy) * k * h + n[1]
        b["yaw"] = _wrap(b["yaw"] + wz * h + b["yaw_err_per_m"] * speed * h + n[2])

    def _step_arm(self, h: float) -> None:
        a = self.arm
        if self.has_fault("arm-fault"):
            # motors off: the shoulder and elbow sag under gravity until they rest on a limit
            sag = np.array([0.0, -0.12, 0.10, -0.05, 0.0, 0.0]) * h
            a["q"] = z1.clip_to_limits(a["q"] + sag)
            a["target"] = a["q"].copy()
            return
        d = a["target"] - a["q"]
        m = float(np.max(np.abs(d)))
        if m < 1e-12:
            return
        f = min(1.0, a["speed"] * h / m)
        a["q"] = a["q"] + f * d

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
