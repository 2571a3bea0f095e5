"""The torch controller: the only code that opens the gas (``torch.open_gas()`` is called in
exactly one place, :meth:`TorchController._open_gas`).

Designed like an automatic burner control (EN 298 / EN 746-2 / NFPA 86): an ignition trial with a
safety time, continuous flame supervision, interlocks checked before arming and all the time the gas
is open, a dead-man heartbeat and a software watchdog, and a manual-reset lockout.

The state machine (states, inputs, transitions, the diagram) is :mod:`flamectl.safety.states`;
the checks are :mod:`.checks`, the watchdog and heartbeats :mod:`.liveness`, the signal handlers
:mod:`.signals` (all re-exported here); the events and trip names are listed in
:mod:`flamectl.safety`.

Why this module is a little over the project's ~600 lines: what is left is one concern — every
path that opens or closes the gas, in one place, so a reviewer reads the whole gas lifecycle
(arm → ignite → tick → shutdown, and every exit) without leaving the file; about 60 of its lines are
this API reference.

Usage (the mission)::

    with TorchController.from_config(robot, config, events) as torch:   # or TorchController(robot, safety, events)
        install_signal_handlers(torch)              # SIGINT/SIGTERM: gas closed first, then KeyboardInterrupt
        robot.arm.move_pose(T_arm_ee)
        torch.arm(T_arm_ee)                         # interlocks; SafetyError (+ "interlock" event) if refused
        torch.ignite()                              # ignition trial; SafetyError / LockoutError on failure
        result = torch.burn(3.0, on_frames=fit)     # supervised burn; fit(frames) each tick; then shutdown
    # leaving the block (normally, by any exception or a signal) closes the gas first.

API
---
``TorchController(robot, safety, events, *, torch_id="torch", state_dir=None, torch_has_watchdog=None,
heartbeat_period_s=0.1, watchdog_timeout_s=None)``
    ``robot``: :class:`flamectl.hardware.interfaces.Robot` (clock, base, arm, torch, thermal,
    extrinsics); ``safety``: :class:`SafetyConfig`; ``events``: the trial's :class:`EventLog`.
    ``torch_id`` keys the persisted lockout (``state_dir``: see :mod:`.lockout`);
    ``watchdog_timeout_s``: wall seconds the loop may stall (default ``safety.watchdog_timeout_s``;
    with a simulated clock at least :data:`SIM_WATCHDOG_TIMEOUT_S`, as rendering takes wall time).
``from_config(robot, config, events)``: the same, keyed by the torch backend/port, heartbeat from
    ``config.torch.heartbeat_period_s`` — what the mission should use.
``arm(commanded_T_arm_ee)``
    idle → armed after checking every interlock (E-stop/keep-alive/lease, base stationary, flange at
    ``commanded_T_arm_ee`` within tolerance, nozzle below the horizon and clear of the keep-out
    cones, no person in either view, the nozzle in a thermal view). Handles an imminent Lepton FFC
    first (triggers it and waits it out). Re-arming while armed updates the pose.
    Raises SafetyError (state stays idle) or LockoutError.
``ignite(on_frames=None) -> dict[str, ThermalFrame]``
    armed → ignition_trial: gas open, then igniter on, supervised ticks until the flame is confirmed
    (→ burning, igniter off) within ``ignition_safety_time_s``. Otherwise gas closed, SafetyError;
    after ``max_failed_ignitions`` consecutive failures (persisted) → lockout, LockoutError.
``start_ignition()``: the first half of ``ignite()`` (gas open, state ignition_trial); then ``tick()``.
``tick() -> dict[str, ThermalFrame]``
    One supervision step while the gas is open: reads one frame from every thermal camera (within
    the frame-loss deadline), heartbeats the torch, checks interlocks and the flame. Returns the
    frames (so the mission can fit the flame while burning). On any trip: gas closed, SafetyError.
``burn(seconds, on_frames=None) -> BurnResult``
    Ignites first if armed; ticks for ``seconds`` of flame (<= ``max_burn_s``), calling
    ``on_frames(frames)`` after each tick, then :meth:`shutdown`. If a camera announces an FFC
    with more than :data:`FFC_RIDE_S` of burn left the burn ends early (``completed=False``), so the
    ~1 s stall never falls inside a burn. ``on_frames`` must return quickly (the software watchdog
    closes the gas if a tick takes longer than ``watchdog_timeout_s`` wall time).
``shutdown(reason)``: gas closed (if open), read back, → idle (from armed: disarm). Idempotent.
``close_gas_now(reason)``: close the gas immediately from any thread (no state lock needed).
``reset(by)``: clear a lockout (what ``flamectl torch reset`` does to the state file).
``state``, ``gas_open``, ``burning_since``, ``status()``; ``add_tick_hook(fn)``: ``fn(controller)`` at the start of
every tick (fault injection).

"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flamectl.config.schema import Config, SafetyConfig
from flamectl.errors import HardwareError, LockoutError, SafetyError
from flamectl.hardware.interfaces import Robot, ThermalFrame
from flamectl.io.events import EventLog
from flamectl.safety.checks import ControllerChecks, TripSignal
from flamectl.safety.interlocks import (
    CAMERA_HEIGHT_RANGE_M,
    PersonInterlock,
    RobotModel,
    Trip,
    burnt_ground_of,
)
from flamectl.safety.liveness import (
    NO_WATCHDOG_WARNING,
    SIM_WATCHDOG_TIMEOUT_S,
    SUPERVISED_WARNING,
    ControllerLiveness,
)
from flamectl.safety.lockout import LockoutStore, torch_id
from flamectl.safety.signals import (
    SignalGuard,
    TerminatedBySignal,
    defers_signals,
    install_signal_handlers,
)
from flamectl.safety.states import (
    GAS_STATES,
    TRANSITIONS,
    BurnResult,
    TorchInput,
    TorchState,
    next_state,
)
from flamectl.safety.supervision import (
    Evidence,
    Supervisor,
    backed_mask,
    gain_warnings,
    head_mask,
    probe_mask,
)

log = logging.getLogger(__name__)

Array = NDArray[np.float64]
Frames = dict[str, ThermalFrame]

FLAME_GROUND_MAX_M = 0.5
"""A mission's flame ground point this far from the nozzle axis's ground point is not believed."""

FFC_RIDE_S = 1.5
"""A burn with at most this much left rides out an announced FFC (it comes ~2 s after notice)."""

S, In = TorchState, TorchInput

__all__ = [
    "GAS_STATES",
    "NO_WATCHDOG_WARNING",
    "SIM_WATCHDOG_TIMEOUT_S",
    "SUPERVISED_WARNING",
    "TRANSITIONS",
    "BurnResult",
    "SignalGuard",
    "TerminatedBySignal",
    "TorchController",
    "TorchInput",
    "TorchState",
    "install_signal_handlers",
    "next_state",
]


class TorchController(ControllerChecks, ControllerLiveness):
    """See the module docstring."""

    def __init__(
        self,
        robot: Robot,
        safety: SafetyConfig,
        events: EventLog,
        *,
        torch_id: str = "torch",
        state_dir: Path | None = None,
        torch_has_watchdog: bool | None = None,
        heartbeat_period_s: float = 0.1,
        watchdog_timeout_s: float | None = None,
    ) -> None:
        self.robot = robot
        self.safety = safety
        self.events = events
        self.torch = robot.torch
        self.clock = robot.clock
        self.store = LockoutStore(torch_id, state_dir)
        self.cameras = list(robot.thermal)
        intrinsics = {n: cam.intrinsics for n, cam in robot.thermal.items()}
        self.model = RobotModel(robot.extrinsics, intrinsics, safety)
        self._person = PersonInterlock(self.model, safety)
        self.supervisor = Supervisor(safety, self.cameras)
        self._lock = threading.RLock()
        self._state = S.LOCKOUT if self.store.load().locked else S.IDLE
        self._gas_open = False
        self._gas_open_t: float | None = None
        self._last_ok_t: float | None = None
        self._commanded: Array | None = None
        self._masks: dict[str, NDArray[np.bool_] | None] = {}
        self._heads: dict[str, NDArray[np.bool_]] = {}
        self._backed: dict[str, NDArray[np.bool_]] = {}
        self.warnings: list[str] = []  # logged and recorded at every start (with the event log)
        self._pre_frames: Frames = {}
        self._flame_ground: Array | None = None
        self._axis_ground: Array | None = None  # where the armed nozzle's axis meets the ground
        self._trial_start_t = 0.0
        self._burn_start_t: float | None = None
        self._last_failure_t: float | None = None
        self._last_seq: dict[str, int] = {}
        self._last_trip: Trip | None = None
        self._hooks: list[Callable[[TorchController], None]] = []
        self._ffc_noted: set[str] = set()
        hw = torch_has_watchdog
        if hw is None:
            try:
                hw = bool(self.torch.hardware_watchdog)
            except Exception:
                hw = False
        self.hardware_watchdog = hw
        try:
            self.supervised = bool(getattr(self.torch, "supervised", False))
        except Exception:
            self.supervised = False
        self.heartbeat_period_s = float(heartbeat_period_s)
        from flamectl.hardware.clock import WallClock

        self.watchdog_timeout_s = float(watchdog_timeout_s or safety.watchdog_timeout_s)
        if watchdog_timeout_s is None and not isinstance(self.clock, WallClock):
            # a simulated clock: a tick's wall time is rendering time, not the loop's health
            self.watchdog_timeout_s = max(self.watchdog_timeout_s, SIM_WATCHDOG_TIMEOUT_S)
        self.watchdog = self._new_watchdog()
        self._entered = False
        self._signal_guards: list[SignalGuard] = []  # released after __exit__ closed the gas
        self._prev_tick_t: float | None = None
        self._last_hb = 0.0
        self._prev_pose: tuple[float, Array] | None = None

    @classmethod
    def from_config(
        cls, robot: Robot, config: Config, events: EventLog, *, state_dir: Path | None = None
    ) -> TorchController:
        """A controller whose lockout file is that of the configured torch (backend + port)."""
        tid = torch_id(config.torch.backend, config.torch.port)
        c = cls(
            robot,
            config.safety,
            events,
            torch_id=tid,
            state_dir=state_dir,
            heartbeat_period_s=config.torch.heartbeat_period_s,
        )
        c.warnings.extend(gain_warnings(config))
        return c

    # ----------------------------------------------------------------------------------------
    # state

    @property
    def state(self) -> TorchState:
        return self._state

    @property
    def burning_since(self) -> float | None:
        """Robot-clock time the flame was confirmed, while burning (else None)."""
        return self._burn_start_t if self._state == S.BURNING else None

    @property
    def gas_open(self) -> bool:
        """Whether this controller has the gas open (commanded)."""
        return self._gas_open

    def status(self) -> dict[str, Any]:
        st = self.store.load()
        return {
            "state": str(self._state),
            "gas_open": self._gas_open,
            "hardware_watchdog": self.hardware_watchdog,
            "locked": st.locked,
            "lockout_reason": st.reason,
            "failed_ignitions": st.failed_ignitions,
            "last_trip": str(self._last_trip) if self._last_trip else None,
        }

    def add_tick_hook(self, fn: Callable[[TorchController], None]) -> None:
        """Call ``fn(controller)`` at the start of every tick (and of arm/ignite)."""
        self._hooks.append(fn)

    def _fire(self, inp: TorchInput, reason: str, **fields: Any) -> TorchState:
        with self._lock:
            old = self._state
            new = next_state(old, inp)
            if new is None:
                msg = f"torch: {inp} is not allowed in state {old}"
                raise SafetyError(msg)
            if new not in GAS_STATES:
                self._close_gas(reason, **fields)
            self._state = new
            if new != old:
                self.events.emit(
                    "torch_state", **{"from": str(old), "to": str(new), "reason": reason}
                )
            return new

    # ----------------------------------------------------------------------------------------
    # the gas

    def _open_gas(self) -> None:
        """THE ONLY call of ``torch.open_gas()`` in flamectl."""
        with self._lock:
            if self._state not in GAS_STATES:
                msg = f"refusing to open the gas in state {self._state}"
                raise SafetyError(msg)
            self._gas_open = True
            self._gas_open_t = self.clock.now()
            self.torch.open_gas()
        self.events.emit("gas_open", state=str(self._state))

    def _close_gas(self, reason: str, **fields: Any) -> None:
        """Close the gas and switch the igniter off (both attempted; errors logged)."""
        errors: list[str] = []
        try:
            self.torch.close_gas()
        except Exception as err:
            errors.append(f"close_gas: {err}")
        try:
            self.torch.set_igniter(False)
        except Exception as err:
            errors.append(f"igniter: {err}")
        with self._lock:
            was_open = self._gas_open
            self._gas_open = False
            self.watchdog.watch(False)
        if was_open:
            now = self.clock.now()
            rec: dict[str, Any] = {"reason": reason}
            rec.update(fields)
            if self._gas_open_t is not None:
                rec["open_s"] = round(now - self._gas_open_t, 6)
            if "trip" in fields and self._last_ok_t is not None:
                rec["latency_s"] = round(now - self._last_ok_t, 6)
            if errors:
                # the torch did not acknowledge: the valve is closed only if the unit's own timer
                # (flamectl-tcu) or the loss of relay-board power (normally-closed valve) closed it
                rec["confirmed"] = False
                rec["errors"] = errors
            self.events.emit("gas_closed", **rec)
        if was_open:
            for e in errors:
                log.warning("closing the gas: %s", e)

    def close_gas_now(self, reason: str) -> None:
        """Close the gas at once, from any thread (watchdog, signal path). Then the state follows."""
        try:
            self.torch.close_gas()
        except Exception:
            log.exception("emergency close_gas failed")
        if self._lock.acquire(timeout=1.0):
            try:
                if self._state in GAS_STATES:
                    self._last_trip = Trip(reason, f"gas closed by {reason}")
                    self._fire(In.TRIP, reason, trip=reason)
                    self._finish_shutdown(reason)
                elif self._state == S.ARMED:
                    self._fire(In.TRIP, reason, trip=reason)
            finally:
                self._lock.release()

    def _finish_shutdown(self, reason: str) -> None:
        """shutdown → idle once the gas reads back closed; → lockout if the valve stays open."""
        if self._state != S.SHUTDOWN:
            return
        try:
            still_open = bool(self.torch.gas_is_open())
        except Exception as err:
            log.debug("gas read-back failed after closing (%s)", err)
            still_open = False
        if still_open:
            self._lockout(f"the gas valve did not close ({reason})")
            return
        self._fire(In.CLOSED, reason)

    def _lockout(self, reason: str) -> None:
        try:
            self.store.lock(reason)
        finally:
            self._fire(In.LOCKOUT, reason)
            self.events.emit("lockout", reason=reason)

    def _trip(self, trip: Trip, inp: TorchInput = TorchInput.TRIP) -> SafetyError:
        """Close the gas for ``trip`` and return the error to raise."""
        with self._lock:
            self._last_trip = trip
            state = self._state
            self.events.emit("interlock", name=trip.name, detail=trip.detail, state=str(state))
            if next_state(state, inp) is not None:
                self._fire(inp, str(trip), trip=trip.name)
            self._finish_shutdown(str(trip))
        return SafetyError(f"torch stopped: {trip}")

    # ----------------------------------------------------------------------------------------
    # context

    def __enter__(self) -> TorchController:
        self._entered = True
        self._ensure_watchdog()
        self._attach_event_log(self.events.path)
        self.events.emit(
            "torch_controller",
            state=str(self._state),
            hardware_watchdog=self.hardware_watchdog,
            supervised=self.supervised,
            torch=self.store.torch,
        )
        if not self.hardware_watchdog:
            warning = SUPERVISED_WARNING if self.supervised else NO_WATCHDOG_WARNING
            log.warning(warning)
            self.events.emit("torch_warning", message=warning)
        for warning in self.warnings:
            log.warning(warning)
            self.events.emit("torch_warning", message=warning)
        return self

    def adopt_signal_guard(self, guard: SignalGuard) -> bool:
        """Keep ``guard``'s handlers until :meth:`__exit__` has closed the gas (the guard's own
        exit comes first in ``with controller as c, install_signal_handlers(c)``)."""
        if not self._entered:
            return False
        self._signal_guards.append(guard)
        return True

    @defers_signals  # a signal landing here is raised after the gas is closed (issue 19)
    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: object
    ) -> None:
        # the gas first, then everything else
        try:
            self.torch.close_gas()
        except Exception as err:
            if self._gas_open:
                log.warning("closing the gas on exit failed: %s", err)
        reason = "controller closed" if exc is None else f"{type(exc).__name__}: {exc}".rstrip(": ")
        try:
            self.shutdown(reason)
        except Exception:
            log.exception("torch shutdown on exit failed")
        finally:
            self.watchdog.stop()
            self._entered = False
            self._attach_event_log(None)
            guards, self._signal_guards = self._signal_guards, []
            for guard in guards:
                guard.release()  # its handlers back only now: the gas is closed

    # ----------------------------------------------------------------------------------------
    # the API

    def arm(self, commanded_T_arm_ee: Array, flame_ground_xy: Array | None = None) -> None:
        """idle → armed if every interlock holds (see the module docstring). ``flame_ground_xy``
        (odom, metres): where the mission predicts this flame meets the ground — a wind-bent flame
        heats ground up to ~0.35 m from the nozzle axis's ground point. It only adds heat: ground
        near it backs the probe pixels and is remembered as burnt once the flame is confirmed;
        a point more than :data:`FLAME_GROUND_MAX_M` from the axis's ground point is ignored."""
        self._check_lockout()
        if self._state not in (S.IDLE, S.ARMED):
            msg = f"cannot arm the torch in state {self._state}"
            raise SafetyError(msg)
        T = np.asarray(commanded_T_arm_ee, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            msg = "arm(): the commanded flange pose must be a finite 4x4 matrix"
            raise SafetyError(msg)
        self._ensure_watchdog()
        self._run_hooks()
        self._commanded = T
        try:
            T_odom_body: Array | None = self.robot.base.T_odom_body()
        except HardwareError:
            T_odom_body = None  # the precheck trips on it
        self._axis_ground = (
            None if T_odom_body is None else self._person.nozzle_ground_point(T_odom_body, T)
        )
        self._flame_ground = self._checked_flame_ground(flame_ground_xy)
        self._prev_pose = None
        self._masks, self._heads = {}, {}
        self._person.reset()  # nothing persists from before this arming
        for n in self.cameras:
            cam, T_cn = self.robot.thermal[n].intrinsics, self.model.T_cam_nozzle(n, T)
            self._masks[n] = probe_mask(cam, T_cn, self.safety)
            self._heads[n] = head_mask(cam, T_cn, self.safety)
        self._backed = self._backed_masks(T, T_odom_body)
        try:
            self._handle_ffc()
            trip = self._precheck()
        except TripSignal as sig:
            trip = sig.trip
        if trip is None and all(m is None for m in self._masks.values()):
            trip = Trip("flame_unsupervisable", "the nozzle is in no thermal camera's view")
        if trip is not None:
            self._last_trip = trip
            self.events.emit(
                "interlock", name=trip.name, detail=trip.detail, state=str(self._state)
            )
            if self._state == S.ARMED:
                self._fire(In.TRIP, str(trip), trip=trip.name)
            msg = f"torch not armed: {trip}"
            raise SafetyError(msg)
        self._fire(In.ARM_OK, "interlocks satisfied")

    def _backed_masks(
        self, T_arm_ee: Array, T_odom_body: Array | None
    ) -> dict[str, NDArray[np.bool_]]:
        """Each view's probe pixels in front of ground this torch heats (the nozzle axis's ground
        point, the mission's flame ground point) or the robot burnt lately; all of them where the
        ground is not known."""
        masks = {n: m for n, m in self._masks.items() if m is not None}
        if T_odom_body is None:
            return {n: m.copy() for n, m in masks.items()}
        heat = burnt_ground_of(self.robot).points(self.clock.now())
        for p in (self._axis_ground, self._flame_ground):
            if p is not None:
                heat = np.vstack([heat, p[None, :]])
        out: dict[str, NDArray[np.bool_]] = {}
        for n, m in masks.items():
            T_gc = self._person.T_ground_cam(n, T_odom_body, T_arm_ee)
            lo, hi = CAMERA_HEIGHT_RANGE_M  # as the person interlock: else odom z = 0 is no ground
            if not lo <= float(T_gc[2, 3]) <= hi:
                out[n] = m.copy()
                continue
            cam = self.robot.thermal[n].intrinsics
            out[n] = backed_mask(cam, T_gc, m, heat, self.safety)
        return out

    def disarm(self, reason: str = "disarm") -> None:
        if self._state == S.ARMED:
            self._fire(In.DISARM, reason)

    def ignite(self, on_frames: Callable[[Frames], None] | None = None) -> Frames:
        """The ignition trial (see the module docstring). Returns the confirming tick's frames."""
        self.start_ignition()
        while True:
            try:
                frames = self.tick()
                if on_frames is not None:
                    self._guarded(on_frames, frames)
            except BaseException as err:
                self._fail_if_open(err)
                raise
            if self._state == S.BURNING:
                return frames

    def start_ignition(self) -> None:
        """armed → ignition_trial (igniter on, gas open) and return; then :meth:`tick` until
        ``state`` is ``burning`` (a tick raises SafetyError/LockoutError if the trial fails)."""
        self._check_lockout()
        if self._state != S.ARMED:
            msg = f"cannot ignite in state {self._state} (arm first)"
            raise SafetyError(msg)
        self._ensure_watchdog()
        if self._last_failure_t is not None:
            wait = self._last_failure_t + self.safety.purge_s - self.clock.now()
            if wait > 0:
                self.clock.sleep(wait)
        attempt = self.store.load().failed_ignitions + 1
        try:
            self._run_hooks()
            trip = self._precheck()
        except TripSignal as sig:
            trip = sig.trip
        if trip is not None:
            raise self._trip(trip)
        now = self.clock.now()
        self.supervisor.start(now, self._pre_frames)
        self._trial_start_t = now
        self._last_ok_t = now
        self._prev_tick_t = None
        self._fire(In.IGNITE, "ignition trial")
        self.events.emit(
            "ignition_trial",
            attempt=attempt,
            of=self.safety.max_failed_ignitions,
            safety_time_s=self.safety.ignition_safety_time_s,
        )
        try:
            self.watchdog.watch(True)
            # gas first: a unit refuses the igniter while the gas is closed (no sparks alone)
            self._open_gas()
            self.torch.set_igniter(True)
        except BaseException as err:
            self._fail(err)
            raise

    def _guarded(self, fn: Callable[[Frames], None], frames: Frames) -> None:
        try:
            fn(frames)
        except BaseException as err:
            self._fail(err)
            raise

    def _fail_if_open(self, err: BaseException) -> None:
        """An exception between the guarded calls (a signal lands anywhere): the gas closed now
        by this thread, not only once the unwinding reaches ``__exit__``."""
        if self._gas_open or self._state in GAS_STATES:
            self._fail(err)

    def _fail(self, err: BaseException) -> None:
        """An exception while the gas may be open: gas closed first, state follows."""
        self.close_gas_now(f"exception: {type(err).__name__}: {err}".rstrip(": "))

    def tick(self) -> Frames:
        """One supervision step while the gas is open (see the module docstring)."""
        if self._state not in GAS_STATES:
            why = f" ({self._last_trip})" if self._last_trip else ""
            msg = f"torch not burning (state {self._state}){why}"
            raise SafetyError(msg)
        try:
            self._run_hooks()
            self.watchdog.kick()
            frames = self._read_frames(supervised=True)
            self._kick()
            now = self.clock.now()
            if not frames and self._prev_tick_t is not None and now <= self._prev_tick_t:
                self.clock.sleep(0.01)  # no new frame and no time passed: do not spin
                now = self.clock.now()
            self._prev_tick_t = now
            trip = self.supervisor.frames_trip(frames, now) or self._check_interlocks(frames)
            if trip:
                raise TripSignal(trip)
            try:
                sensor = self.torch.flame_sensor()
            except HardwareError as err:
                raise TripSignal(Trip("torch_unreachable", str(err))) from err
            ev = self.supervisor.evidence(frames, self._masks, sensor, self._backed)
            if ev.trip:
                raise TripSignal(ev.trip)
            if self._state != S.IGNITION_TRIAL and self._state != S.BURNING:
                raise TripSignal(self._last_trip or Trip("stopped", "the gas was closed"))
            if self._state == S.IGNITION_TRIAL:
                self._ignition_step(ev, now)
            else:
                trip = self.supervisor.flame_trip(ev, now)
                if trip:
                    raise TripSignal(trip)
                assert self._burn_start_t is not None
                if now - self._burn_start_t >= self.safety.max_burn_s:
                    raise TripSignal(
                        Trip(
                            "max_burn_time",
                            f"burning for {now - self._burn_start_t:.1f} s "
                            f"(limit {self.safety.max_burn_s:g} s)",
                        ),
                        In.MAX_BURN,
                    )
            self._last_ok_t = now
            self._note_evidence()
            self._note_ffc(frames)
            return frames
        except TripSignal as sig:
            raise self._trip(sig.trip, sig.inp) from sig.__cause__
        except SafetyError as err:
            if self._state in GAS_STATES:
                self._fail(err)
            raise
        except HardwareError as err:
            raise self._trip(Trip("device_error", str(err))) from err
        except BaseException as err:
            self._fail(err)
            raise

    def _ignition_step(self, ev: Evidence, now: float) -> None:
        if self.supervisor.confirmed(ev, now):
            after = now - self._trial_start_t
            with self._lock:
                # another thread (the watchdog, a heartbeat failure, a signal) may have closed
                # the gas since this tick's state check: report its trip, not the transition
                if self._state != S.IGNITION_TRIAL:
                    raise TripSignal(self._last_trip or Trip("stopped", "the gas was closed"))
                self._burn_start_t = now
                self._fire(In.FLAME_CONFIRMED, "flame confirmed")
            self.torch.set_igniter(False)
            self.events.emit(
                "flame_confirmed", after_s=round(after, 6), source=ev.source, hot_px=ev.hot_px
            )
            self.store.record_success()
            self._note_burnt_ground(now)
            return
        if now - self._trial_start_t >= self.safety.ignition_safety_time_s:
            self._ignition_failed(now)

    def _note_burnt_ground(self, now: float) -> None:
        """Remember where this flame meets the ground (the robot's memory, which the next arming's
        backed masks and the person interlock read), whether or not the person check is on. The
        points are the arming's: the base and the flange hold still while burning (interlocks)."""
        memory = burnt_ground_of(self.robot)
        if self._flame_ground is not None:  # an aimed burn: the weed it doses (person interlock)
            memory.note_dose(now, self._flame_ground)
        for p in (self._axis_ground, self._flame_ground):
            if p is not None:
                memory.note(now, p)

    def _checked_flame_ground(self, xy: Array | None) -> Array | None:
        """``xy`` as a point (2,), if finite and near the nozzle axis's ground point."""
        if xy is None:
            return None
        p = np.asarray(xy, dtype=np.float64).reshape(-1)
        if p.shape != (2,) or not np.all(np.isfinite(p)):
            return None
        g = self._axis_ground
        if g is None or float(np.hypot(*(p - g))) > FLAME_GROUND_MAX_M:
            log.warning("flame ground point %s ignored: not near the nozzle axis's", p.round(3))
            return None
        return p

    def _ignition_failed(self, now: float) -> None:
        limit = self.safety.ignition_safety_time_s
        trip = Trip(
            "ignition_failed", f"no flame confirmed within the ignition safety time ({limit:g} s)"
        )
        self._last_trip = trip
        self._fire(In.IGNITION_TIMEOUT, str(trip), trip=trip.name)
        self._finish_shutdown(str(trip))
        self._last_failure_t = now
        count = self.store.record_failure()
        of = self.safety.max_failed_ignitions
        self.events.emit("ignition_failed", attempt=count, of=of)
        if count >= of:
            self._lockout(f"{count} consecutive failed ignition trials")
            msg = f"torch locked out after {count} consecutive failed ignition trials; clear with `flamectl torch reset`"
            raise LockoutError(msg)
        msg = f"ignition failed: {trip.detail} (trial {count} of {of} before lockout)"
        raise SafetyError(msg)

    def _note_ffc(self, frames: Frames) -> None:
        for name, f in frames.items():
            if f.ffc_imminent and name not in self._ffc_noted:
                self._ffc_noted.add(name)
                self.events.emit("ffc", cam=name, action="announced during a burn")
            elif not f.ffc_imminent:
                self._ffc_noted.discard(name)

    def burn(self, seconds: float, on_frames: Callable[[Frames], None] | None = None) -> BurnResult:
        """A supervised burn of ``seconds`` (see the module docstring); ends with :meth:`shutdown`."""
        if not 0 < seconds <= self.safety.max_burn_s:
            msg = f"burn of {seconds:g} s requested: must be > 0 and <= safety.max_burn_s ({self.safety.max_burn_s:g} s)"
            raise SafetyError(msg)
        try:
            if self._state == S.ARMED:
                frames = self.ignite()
                if on_frames is not None:
                    self._guarded(on_frames, frames)
            if self._state != S.BURNING:
                msg = f"cannot burn in state {self._state}"
                raise SafetyError(msg)
            assert self._burn_start_t is not None
            start = self._burn_start_t
            while True:
                frames = self.tick()
                if on_frames is not None:
                    self._guarded(on_frames, frames)
                elapsed = self.clock.now() - start
                if elapsed >= seconds:
                    self.shutdown("burn complete")
                    return BurnResult(elapsed, True, "burn complete")
                soon = [n for n, f in frames.items() if f.ffc_imminent]
                if soon and seconds - elapsed > FFC_RIDE_S:
                    reason = f"thermal camera FFC imminent ({', '.join(soon)}): burn ended early"
                    self.shutdown(reason)
                    return BurnResult(elapsed, False, reason)
        except BaseException as err:
            self._fail_if_open(err)  # e.g. a signal between the guarded calls: closed at once
            raise

    def shutdown(self, reason: str = "shutdown") -> None:
        """Gas closed (if open) and verified, → idle. From armed: disarm. Idempotent."""
        with self._lock:
            if self._state in GAS_STATES:
                self._fire(In.STOP, reason)
                self._finish_shutdown(reason)
            elif self._state == S.SHUTDOWN:
                self._finish_shutdown(reason)
            elif self._state == S.ARMED:
                self._fire(In.DISARM, reason)
            else:
                self._close_gas(reason)

    def reset(self, by: str | None = None) -> None:
        """Clear a lockout (what ``flamectl torch reset`` does, for an open controller)."""
        self.store.reset(by)
        with self._lock:
            if self._state == S.LOCKOUT:
                self._fire(In.RESET, f"manual reset{f' by {by}' if by else ''}")
