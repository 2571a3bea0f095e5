"""Torch safety: the controller state machine (the only code that opens the gas), interlocks,
flame supervision, the software watchdog, the ``flamectl-tcu`` heartbeat protocol, fault injection
and credentials handling. See :mod:`flamectl.safety.controller` for the API.

Events (``events.emit``; ``t`` is the robot clock): ``torch_state`` {from, to, reason},
``interlock`` {name, detail, state}, ``ignition_trial`` {attempt}, ``gas_open``,
``flame_confirmed`` {after_s, source, hot_px}, ``ignition_failed`` {attempt, of},
``gas_closed`` {reason, trip, open_s, latency_s: robot-clock seconds since the last tick at which
everything was fine — an upper bound on the time from the fault's onset to closing},
``lockout`` {reason}, ``watchdog_trip`` {age_s}, ``ffc`` {cam, action}, ``torch_controller``
{state, hardware_watchdog, supervised, torch} and ``torch_warning`` {message} (at every trial
start: a torch without a hardware dead-man). The torch supervisor process appends its own
``gas_closed`` {reason, trip: ``supervisor_timeout`` / ``supervisor_evidence_stale`` /
``supervisor_host_lost`` / ..., source: ``supervisor``, since_refresh_s, pid} when it closes the
gas by itself (``t``: the robot clock the host last reported; ``wall``: when it closed).

Trip names (``interlock.name``, ``gas_closed.trip``): ``estop``, ``estop_keepalive``, ``lease``,
``base_moving``, ``base_unreachable``, ``arm_pose``, ``arm_moving``, ``nozzle_horizon``,
``keep_out``, ``person``, ``thermal_frames_lost``, ``ffc_stall``, ``flame_unsupervisable``,
``flame_lost``, ``ignition_failed``, ``max_burn_time``, ``torch_unreachable``, ``device_error``,
``watchdog``, ``signal``, ``exception: ...``.
"""

from flamectl.safety.controller import (
    GAS_STATES,
    TRANSITIONS,
    BurnResult,
    TerminatedBySignal,
    TorchController,
    TorchInput,
    TorchState,
    install_signal_handlers,
    next_state,
)
from flamectl.safety.interlocks import Trip
from flamectl.safety.lockout import LockoutStore, state_dir, torch_id

__all__ = [
    "GAS_STATES",
    "TRANSITIONS",
    "BurnResult",
    "LockoutStore",
    "TerminatedBySignal",
    "TorchController",
    "TorchInput",
    "TorchState",
    "Trip",
    "install_signal_handlers",
    "next_state",
    "state_dir",
    "torch_id",
]
