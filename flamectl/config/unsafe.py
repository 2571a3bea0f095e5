"""Safety-weakening settings and their explicit acknowledgement (``safety.unsafe_ok``).

Each entry of :data:`WEAKENING` names a :class:`~flamectl.config.schema.SafetyConfig` field and
says when its value weakens a protection the defaults give (an interlock off, a margin gone, a
dead-man time beyond EN 298's 1 s flame-failure response in operation). A config file that sets
one of them must list the field in ``safety.unsafe_ok``, or it is refused with one line; the
acknowledged ones are printed by ``flamectl hw check`` and logged at every trial start
(:func:`unsafe_acknowledgements`).

Hard limits that no acknowledgement lifts stay in the schema's ``Field`` bounds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol


class SafetySettings(Protocol):
    """What these checks read of :class:`~flamectl.config.schema.SafetyConfig` (which calls them,
    so this module cannot import it: a structural type keeps the config package acyclic)."""

    @property
    def unsafe_ok(self) -> tuple[str, ...]: ...


class HasSafety(Protocol):
    """A :class:`~flamectl.config.schema.Config`, structurally."""

    @property
    def safety(self) -> SafetySettings: ...


EN298_RESPONSE_S = 1.0  # EN 298: flame-failure response time in operation <= 1 s


@dataclass(frozen=True)
class Weakening:
    """``field`` weakens safety when ``weak(value)``; ``why`` says what is lost."""

    field: str
    weak: Callable[[Any], bool]
    why: str


WEAKENING: tuple[Weakening, ...] = (
    Weakening("person_check", lambda v: v is False, "no check for people in the flame's path"),
    Weakening("keep_out", lambda v: len(v) == 0, "no keep-out zones on the robot's body"),
    Weakening("purge_s", lambda v: v < 1.0, "under 1 s of purge after a failed ignition trial"),
    Weakening(
        "nozzle_min_below_horizon_deg",
        lambda v: v < 5.0,
        "the nozzle may point (almost) level with the horizon",
    ),
    Weakening(
        "keep_out_cone_half_angle_deg", lambda v: v < 5.0, "the keep-out cone is (almost) a line"
    ),
    Weakening(
        "keep_out_reach_m", lambda v: v < 0.5, "the keep-out check ends before the flame does"
    ),
    Weakening(
        "flame_backed_threshold_K",
        lambda v: v < 473.15,
        "ground the torch heated (up to ~100 C wet, more dry) may pass for a flame",
    ),
    Weakening(
        "flame_heat_radius_m",
        lambda v: v < 0.2,
        "ground the flame heats downwind of the nozzle axis is not treated as torch-heated",
    ),
    Weakening(
        "flame_heat_height_m",
        lambda v: v < 0.05,
        "heated plants above the ground are not treated as torch-heated",
    ),
    Weakening(
        "flame_min_rise_K",
        lambda v: v < 20.0,
        "a probe pixel already hot before the gas opened may pass for a flame",
    ),
    Weakening("camera_keep_out_radius_m", lambda v: v == 0, "no keep-out around the cameras"),
    Weakening("arm_base_keep_out_radius_m", lambda v: v == 0, "no keep-out around the arm base"),
    Weakening(
        "watchdog_timeout_s",
        lambda v: v > EN298_RESPONSE_S,
        f"a frozen control loop closes the gas after more than EN 298's {EN298_RESPONSE_S:g} s",
    ),
    Weakening(
        "estop_keepalive_max_age_s",
        lambda v: v > EN298_RESPONSE_S,
        f"a lost E-stop keep-alive is noticed after more than {EN298_RESPONSE_S:g} s",
    ),
    Weakening(
        "arm_position_tol_m", lambda v: v > 0.05, "the arm may be over 5 cm off its commanded pose"
    ),
    Weakening(
        "arm_rotation_tol_deg",
        lambda v: v > 10.0,
        "the arm may be over 10° off its commanded orientation",
    ),
)
NAMES = tuple(w.field for w in WEAKENING)


def weakened(safety: SafetySettings) -> list[Weakening]:
    """The settings of ``safety`` that weaken a protection (acknowledged or not)."""
    return [w for w in WEAKENING if w.weak(getattr(safety, w.field))]


def _show(v: Any) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, tuple | list):
        return "[]" if not v else f"[{len(v)} zone(s)]"
    return f"{v:g}" if isinstance(v, float) else str(v)


def check_acknowledged(safety: SafetySettings) -> None:
    """ValueError (one line) for an unknown ``unsafe_ok`` name or an unacknowledged weakening."""
    unknown = [n for n in safety.unsafe_ok if n not in NAMES]
    if unknown:
        msg = f"unsafe_ok: unknown setting {unknown[0]!r} (one of {', '.join(NAMES)})"
        raise ValueError(msg)
    missing = [w for w in weakened(safety) if w.field not in safety.unsafe_ok]
    if missing:
        w = missing[0]
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        msg = (
            f"{w.field}: {_show(getattr(safety, w.field))} weakens safety ({w.why}); "
            f"acknowledge it with safety.unsafe_ok: [{', '.join(m.field for m in missing)}]{more}"
        )
        raise ValueError(msg)


def unsafe_acknowledgements(config: HasSafety) -> list[str]:
    """One line per acknowledged safety-weakening setting in force (for hw check / trial start)."""
    s = config.safety
    return [
        f"UNSAFE (acknowledged): safety.{w.field} = {_show(getattr(s, w.field))}: {w.why}"
        for w in weakened(s)
        if w.field in s.unsafe_ok
    ]
