"""The controller's checks: lockout, thermal frames, interlocks, the FFC before arming.

:class:`ControllerChecks` is a mixin of :class:`flamectl.safety.controller.TorchController`: the
checks read the controller's commanded pose, masks and per-camera frame sequence, and raise
:class:`TripSignal` for the controller to turn into a gas-closing trip. Kept apart so the
controller module holds the state machine's driving logic and the gas, nothing else.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from flamectl.config.schema import SafetyConfig
from flamectl.errors import HardwareError, LockoutError
from flamectl.hardware.interfaces import Robot, ThermalFrame
from flamectl.io.events import EventLog
from flamectl.safety import interlocks as il
from flamectl.safety.interlocks import RobotModel, Trip
from flamectl.safety.lockout import LockoutStore
from flamectl.safety.states import TorchInput, TorchState
from flamectl.safety.supervision import Supervisor

if TYPE_CHECKING:
    from flamectl.hardware.interfaces import Clock

Array = NDArray[np.float64]
Frames = dict[str, ThermalFrame]
S, In = TorchState, TorchInput


class TripSignal(Exception):
    """A check failed: ``trip`` (and the state-machine input it means)."""

    def __init__(self, trip: Trip, inp: TorchInput = TorchInput.TRIP) -> None:
        super().__init__(str(trip))
        self.trip = trip
        self.inp = inp


class ControllerChecks:
    """The checks of :class:`~flamectl.safety.controller.TorchController` (a mixin)."""

    robot: Robot
    safety: SafetyConfig
    events: EventLog
    clock: Clock
    store: LockoutStore
    cameras: list[str]
    model: RobotModel
    supervisor: Supervisor
    _state: TorchState
    _lock: threading.RLock
    _commanded: Array | None
    _heads: dict[str, NDArray[np.bool_]]
    _masks: dict[str, NDArray[np.bool_] | None]
    _pre_frames: dict[str, ThermalFrame]
    _person: il.PersonInterlock
    _flame_ground: Array | None
    _last_seq: dict[str, int]
    _prev_pose: tuple[float, Array] | None
    _hooks: list[Callable[[Any], None]]
    _fire: Callable[..., TorchState]  # the controller's state-machine step

    def _check_lockout(self) -> None:
        if self._state == S.LOCKOUT or self.store.load().locked:
            with self._lock:
                if self._state != S.LOCKOUT:
                    self._fire(In.LOCKOUT, "lockout state file")
            reason = self.store.load().reason or "locked out"
            msg = f"torch locked out ({reason}); clear it with `flamectl torch reset`"
            raise LockoutError(msg)

    def _read_frames(self, supervised: bool) -> Frames:
        frames: Frames = {}
        for name, cam in self.robot.thermal.items():
            now = self.clock.now()
            if supervised:
                timeout = self.supervisor.frame_deadline(name) - now
                if timeout <= 0:
                    raise TripSignal(
                        Trip("thermal_frames_lost", f"{name} delivered no frame in time")
                    )
            else:
                timeout = 1.0
            try:
                f = cam.read(timeout_s=max(1e-3, float(timeout)))
            except HardwareError as err:
                raise TripSignal(Trip("thermal_frames_lost", f"{name}: {err}")) from err
            if self._last_seq.get(name) == f.seq and not f.ffc_in_progress:
                continue  # the same frame again: the stream is not advancing
            self._last_seq[name] = f.seq
            frames[name] = f
        return frames

    def _check_pose_interlocks(self, T_arm_ee_measured: Array, T_odom_body: Array) -> Trip | None:
        assert self._commanded is not None
        trip = il.check_arm_pose(T_arm_ee_measured, self._commanded, self.safety)
        if trip:
            return trip
        T_body_nozzle = self.model.T_body_nozzle(T_arm_ee_measured)
        trip = il.check_nozzle_horizon(T_odom_body, T_body_nozzle, self.safety)
        if trip:
            return trip
        return il.check_keep_out(self.model, T_arm_ee_measured, self.safety)

    def _check_arm_motion(self, T_meas: Array) -> Trip | None:
        """The held flange must not move (a sagging arm leaves its tolerance within a few ticks)."""
        now = self.clock.now()
        prev, self._prev_pose = (
            self._prev_pose,
            (now, np.asarray(T_meas, dtype=np.float64)[:3, 3].copy()),
        )
        if prev is None or now - prev[0] <= 1e-6:
            return None
        speed = float(np.linalg.norm(self._prev_pose[1] - prev[1])) / (now - prev[0])
        if speed > self.safety.arm_max_speed_mps:
            return Trip(
                "arm_moving",
                f"the flange moves at {speed * 100:.1f} cm/s while it should hold still "
                f"(limit {self.safety.arm_max_speed_mps * 100:g} cm/s)",
            )
        return None

    def _check_interlocks(self, frames: Frames) -> Trip | None:
        try:
            health = self.robot.base.health()
        except HardwareError as err:
            return Trip("base_unreachable", str(err))
        trip = il.check_base(health, self.safety)
        if trip:
            return trip
        try:
            T_meas = self.robot.arm.forward_kinematics()
        except HardwareError as err:
            return Trip("arm_pose", f"cannot read the arm pose: {err}")
        try:
            T_odom_body = self.robot.base.T_odom_body()
        except HardwareError as err:
            # the base's own read failing is the base unreachable, whichever call noticed first
            return Trip("base_unreachable", str(err))
        trip = self._check_pose_interlocks(T_meas, T_odom_body) or self._check_arm_motion(T_meas)
        if trip:
            return trip
        for name, f in frames.items():
            cam = self.robot.thermal[name].intrinsics
            burning = self._state == S.BURNING  # the flame confirmed: its heat is the torch's own
            trip = self._person.check(
                name,
                f.temp_K,
                cam,
                self._heads.get(name),
                T_odom_body,
                T_meas,
                f.t,
                burning,
                il.burnt_ground_of(self.robot),  # one memory per robot: a plot has one per weed
                self._masks.get(name),  # the flame's probe zone: its own gas while it burns
                self._flame_ground,  # earlier doses count only away from this burn's ground
            )
            if trip:
                return trip
        return None

    def _precheck(self) -> Trip | None:
        """Every interlock on fresh frames from every camera (before arming / igniting)."""
        frames = self._read_frames(supervised=False)
        self._pre_frames = frames  # the views with the gas closed: flame_min_rise_K's reference
        missing = [n for n in self.cameras if n not in frames]
        if missing:
            return Trip("thermal_frames_lost", f"no new frame from {', '.join(missing)}")
        for name, f in frames.items():
            if f.ffc_in_progress:
                return Trip("ffc_stall", f"{name} is doing a flat-field correction")
        return self._check_interlocks(frames)

    def _run_hooks(self) -> None:
        for fn in list(self._hooks):
            fn(self)

    def _handle_ffc(self) -> None:
        """Before arming: run an announced (or requested) FFC now and wait until it is over."""
        frames = self._read_frames(supervised=False)
        pending = [n for n, f in frames.items() if f.ffc_imminent or f.ffc_in_progress]
        trigger = (
            list(self.cameras)
            if self.safety.ffc_at_arm
            else [n for n, f in frames.items() if f.ffc_imminent and not f.ffc_in_progress]
        )
        for name in trigger:
            self.events.emit("ffc", cam=name, action="triggered before arming")
            self.robot.thermal[name].run_ffc()
        waiting = set(pending) | set(trigger)
        deadline = self.clock.now() + self.safety.ffc_wait_s
        while waiting:
            if self.clock.now() > deadline:
                detail = f"FFC did not finish within {self.safety.ffc_wait_s:g} s ({', '.join(sorted(waiting))})"
                raise TripSignal(Trip("ffc_stall", detail))
            for name in list(waiting):
                try:
                    f = self.robot.thermal[name].read(timeout_s=1.0)
                except HardwareError as err:
                    raise TripSignal(
                        Trip("thermal_frames_lost", f"{name} lost during FFC: {err}")
                    ) from err
                if not (f.ffc_in_progress or f.ffc_imminent):
                    waiting.discard(name)
                    self.events.emit("ffc", cam=name, action="done")
