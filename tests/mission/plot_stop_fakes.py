"""Fakes for one plot stop's loop (:func:`flamectl.mission.plot_stop.treat_stop`) without a robot:
an event sink, and the plot run and stage context the loop reads (a base that stands still, a
mission clock the test drives, every unit run inline)."""

from __future__ import annotations

from collections.abc import Callable
from types import SimpleNamespace
from typing import Any


class Events:
    """An event log that keeps its rows (``event`` plus the fields)."""

    def __init__(self) -> None:
        self.rows: list[dict[str, Any]] = []

    def emit(self, event: str, **kw: Any) -> None:
        self.rows.append({"event": event, **kw})


def fake_stop_run(
    plot: Any, plot_ev: Events, stop_ev: Events, now: Callable[[], float]
) -> SimpleNamespace:
    """A plot run for ``treat_stop``: no weed done yet, ``plot`` its config, each unit run at
    once on a stage context whose robot's base is at the origin and whose clock is ``now``."""
    pose = SimpleNamespace(x=0.0, y=0.0, yaw=0.0)
    ctx = SimpleNamespace(
        ev=stop_ev,
        stage=lambda *a: None,
        stow=lambda: None,
        robot=SimpleNamespace(
            base=SimpleNamespace(pose=lambda: pose, walk_to=lambda *a, **k: None),
            clock=SimpleNamespace(now=now),
        ),
        config=SimpleNamespace(base=SimpleNamespace(walk_timeout_s=1.0)),
    )
    return SimpleNamespace(
        pd=SimpleNamespace(events=plot_ev, state=lambda: SimpleNamespace(done=lambda w: False)),
        plot=plot,
        status=lambda **kw: None,
        unit=lambda name, fn: {"status": "ok", **fn(ctx)},
        truth_after=lambda *a: None,
    )
