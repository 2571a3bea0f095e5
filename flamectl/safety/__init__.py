"""Torch safety: the controller state machine (the only code that opens the gas), interlocks,
flame supervision, the software watchdog, the ``flamectl-tcu`` heartbeat protocol, fault injection
and credentials handling. See :mod:`flamectl.safety.controller` for the API."""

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
