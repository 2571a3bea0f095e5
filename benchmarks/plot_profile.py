"""Where a simulated plot's mission time goes, measured on the simulator's clock.

Every second of mission time passes in one ``SimClock.sleep`` call; :class:`TimeProfile` wraps the
clock and the devices of the robot the plot runs on and charges each sleep to

- the mission's **phase** then (from the plot's status: the stage and its detail, numbers dropped;
  :func:`phase_of` groups them: survey, walking, parking burn, close-up, sighting, dwell, ...), and
- the **activity** that slept: the gas open with the igniter on (the ignition trial, until the
  flame is confirmed), the gas open with a confirmed flame, an arm move, a walk (or stand), a
  thermal or RGB-D frame wait, or anything else (the controller's waits).

It only observes: the wrapped calls go straight through (same arguments, same order), so the run
is the one ``flamectl run-plot`` makes. Used by ``benchmarks/plot.py --profile``.
"""

from __future__ import annotations

import functools
import json
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

#: (phase, stage name, detail prefix): the first that matches names the phase of a status
PHASES: tuple[tuple[str, str, str], ...] = (
    ("survey", "survey", ""),
    ("walking", "base", "walking"),
    ("planning", "base", ""),
    ("parking burn", "flame_fit", ""),
    ("close-up", "locate", ""),
    ("close-up", "approach", ""),
    ("sighting", "aim", "sighting"),
    ("dwell", "aim", "moving to the flaming pose"),
    ("dwell", "aim", "flaming"),
    ("dwell", "aim", "retreat"),
    ("dwell", "aim", "dose"),
    ("aim", "aim", ""),
    ("verification", "verify", ""),
)

ACTIVITIES = ("ignition", "flame", "arm", "walk", "thermal", "rgbd", "other")


def phase_of(stage: str, detail: str) -> str:
    """The phase of a status (``stage``, ``detail``), see :data:`PHASES`; else ``stage``."""
    for phase, name, prefix in PHASES:
        if stage == name and detail.startswith(prefix):
            return phase
    return stage or "start"


def _clean(detail: str) -> str:
    d = re.sub(r"[\d.]+ (m|s)\b|\d+ pairs|stop \d+", "", detail)
    return " ".join(d.split())


class TimeProfile:
    """Mission seconds by (phase, activity) and by stage, for one robot (see the module docstring)."""

    def __init__(self) -> None:
        self.by_phase: dict[str, dict[str, float]] = {}
        self.by_stage: dict[str, float] = {}
        self.stage = ("start", "")
        self._doing: list[str] = []
        self._world: Any = None
        self.moves: list[list[Any]] = []

    # -- what the mission is doing ----------------------------------------------------------
    def status(self, s: dict[str, Any]) -> None:
        """The plot's status callback (``run_plot(on_status=...)``)."""
        self.stage = (str(s.get("stage") or ""), str(s.get("detail") or ""))

    def attach(self, robot: Any) -> Any:
        """Wrap ``robot``'s clock and devices (a simulated robot); returns it."""
        self._world = getattr(robot, "sim", None)
        clock = robot.clock
        sleep = clock.sleep

        def timed_sleep(seconds: float) -> None:
            if seconds > 0:
                self._charge(float(seconds))
            sleep(seconds)

        clock.sleep = timed_sleep
        self._wrap(robot.arm, "move_joints", "arm")
        self._log_moves(robot)
        self._wrap(robot.base, "walk_to", "walk")
        self._wrap(robot.base, "stand", "walk")
        for cam in robot.thermal.values():
            self._wrap(cam, "read", "thermal")
        if robot.rgbd is not None:
            self._wrap(robot.rgbd, "read", "rgbd")
        return robot

    def _log_moves(self, robot: Any) -> None:
        """Each arm move's phase, its seconds and its largest joint move (joint index, rad)."""
        fn = robot.arm.move_joints
        clock = robot.clock

        @functools.wraps(fn)
        def move(q: Any, *a: Any, **kw: Any) -> Any:
            q0 = [float(v) for v in robot.arm.joint_positions()]
            t0 = clock.now()
            try:
                return fn(q, *a, **kw)
            finally:
                d = [abs(float(b) - x) for x, b in zip(q0, q, strict=True)]
                j = max(range(len(d)), key=d.__getitem__)
                phase = phase_of(*self.stage)
                self.moves.append([phase, round(clock.now() - t0, 3), j, round(d[j], 3)])

        robot.arm.move_joints = move

    def _wrap(self, obj: Any, name: str, activity: str) -> None:
        fn: Callable[..., Any] = getattr(obj, name)

        @functools.wraps(fn)
        def inner(*a: Any, **kw: Any) -> Any:
            self._doing.append(activity)
            try:
                return fn(*a, **kw)
            finally:
                self._doing.pop()

        setattr(obj, name, inner)

    def _activity(self) -> str:
        w = self._world
        if w is not None:  # (the relay's state read as is: no device call)
            ch, tr = w.torch["channels"], w.torch
            if ch[tr["gas_ch"] - 1]:
                return "ignition" if ch[tr["ign_ch"] - 1] else "flame"
        return self._doing[-1] if self._doing else "other"

    def _charge(self, dt: float) -> None:
        stage, detail = self.stage
        ph = self.by_phase.setdefault(phase_of(stage, detail), {})
        act = self._activity()
        ph[act] = ph.get(act, 0.0) + dt
        key = f"{stage}: {_clean(detail)}".rstrip(": ")
        self.by_stage[key] = self.by_stage.get(key, 0.0) + dt

    # -- reading it ---------------------------------------------------------------------------
    def to_record(self) -> dict[str, Any]:
        r = {
            "by_phase": {
                p: {a: round(v, 3) for a, v in d.items()} for p, d in self.by_phase.items()
            },
            "by_stage": {k: round(v, 3) for k, v in self.by_stage.items()},
            "arm_moves": self.moves,
        }
        return r

    def save(self, path: Path) -> None:
        path.write_text(json.dumps(self.to_record(), indent=1) + "\n")


def profile_lines(rec: dict[str, Any], n_weeds: int) -> list[str]:
    """The profile per treated weed: one line per phase (its total and its activities), the
    total last; ``rec``: :meth:`TimeProfile.to_record`."""
    n = max(n_weeds, 1)
    phases = rec["by_phase"]
    head = f"            {'s/weed':<14}{'total':>7}" + "".join(f"{a:>9}" for a in ACTIVITIES)
    out = [head]
    col = dict.fromkeys(ACTIVITIES, 0.0)
    for p, acts in sorted(phases.items(), key=lambda kv: -sum(kv[1].values())):
        for a, v in acts.items():
            col[a] = col.get(a, 0.0) + v
        cells = "".join(f"{acts.get(a, 0.0) / n:9.2f}" for a in ACTIVITIES)
        out.append(f"            {p:<14}{sum(acts.values()) / n:7.2f}{cells}")
    cells = "".join(f"{col[a] / n:9.2f}" for a in ACTIVITIES)
    out.append(f"            {'all':<14}{sum(col.values()) / n:7.2f}{cells}")
    return out
