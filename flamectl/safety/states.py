"""The torch's state machine: states, inputs, the transition table (pure; no I/O).

The gas may be open only in :data:`GAS_STATES`; :class:`flamectl.safety.controller.TorchController`
closes it *before* every transition to any other state.

States and transitions (:data:`TRANSITIONS`; the gas may be open only in ``ignition_trial`` and
``burning``, and every transition to any other state closes the gas *before* anything else)::

    idle ──arm_ok──▶ armed ──ignite──▶ ignition_trial ──flame_confirmed──▶ burning
     ▲                 │ disarm/trip         │ timeout/trip/stop                │ trip/max_burn/stop
     │                 ▼                     ▼                                  ▼
     └───────────── idle ◀──closed── shutdown ◀─────────────────────────────────┘
    any ──lockout──▶ lockout ──reset──▶ idle      (reset only by ``flamectl torch reset``)
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class TorchState(enum.StrEnum):
    IDLE = "idle"
    ARMED = "armed"
    IGNITION_TRIAL = "ignition_trial"
    BURNING = "burning"
    SHUTDOWN = "shutdown"
    LOCKOUT = "lockout"


class TorchInput(enum.StrEnum):
    """Inputs of the state machine."""

    ARM_OK = "arm_ok"
    DISARM = "disarm"
    IGNITE = "ignite"
    FLAME_CONFIRMED = "flame_confirmed"
    IGNITION_TIMEOUT = "ignition_timeout"
    TRIP = "trip"
    MAX_BURN = "max_burn"
    STOP = "stop"
    CLOSED = "closed"
    LOCKOUT = "lockout"
    RESET = "reset"


S, In = TorchState, TorchInput
GAS_STATES = frozenset({S.IGNITION_TRIAL, S.BURNING})
"""The only states in which the gas may be open."""

TRANSITIONS: dict[tuple[TorchState, TorchInput], TorchState] = {
    (S.IDLE, In.ARM_OK): S.ARMED,
    (S.IDLE, In.DISARM): S.IDLE,
    (S.IDLE, In.TRIP): S.IDLE,
    (S.IDLE, In.STOP): S.IDLE,
    (S.ARMED, In.ARM_OK): S.ARMED,
    (S.ARMED, In.DISARM): S.IDLE,
    (S.ARMED, In.TRIP): S.IDLE,
    (S.ARMED, In.STOP): S.IDLE,
    (S.ARMED, In.IGNITE): S.IGNITION_TRIAL,
    (S.IGNITION_TRIAL, In.FLAME_CONFIRMED): S.BURNING,
    (S.IGNITION_TRIAL, In.IGNITION_TIMEOUT): S.SHUTDOWN,
    (S.IGNITION_TRIAL, In.TRIP): S.SHUTDOWN,
    (S.IGNITION_TRIAL, In.STOP): S.SHUTDOWN,
    (S.BURNING, In.TRIP): S.SHUTDOWN,
    (S.BURNING, In.MAX_BURN): S.SHUTDOWN,
    (S.BURNING, In.STOP): S.SHUTDOWN,
    (S.SHUTDOWN, In.CLOSED): S.IDLE,
    (S.SHUTDOWN, In.TRIP): S.SHUTDOWN,
    (S.SHUTDOWN, In.STOP): S.SHUTDOWN,
    (S.LOCKOUT, In.RESET): S.IDLE,
    (S.LOCKOUT, In.TRIP): S.LOCKOUT,
    (S.LOCKOUT, In.STOP): S.LOCKOUT,
    **{(s, In.LOCKOUT): S.LOCKOUT for s in S},
}


def next_state(state: TorchState, inp: TorchInput) -> TorchState | None:
    """The state after ``inp`` in ``state``, or None if that input is not allowed there."""
    return TRANSITIONS.get((state, inp))


@dataclass(frozen=True)
class BurnResult:
    """How a :meth:`TorchController.burn` ended: seconds of confirmed flame, completed or why not."""

    burn_s: float
    completed: bool
    reason: str
