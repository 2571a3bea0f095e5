"""`flamectl run-trial`: the full weed-flaming mission (issue #7), N trials, Table II at the end."""

from __future__ import annotations

import time
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from flamectl.cli.common import (
    ConfigOpt,
    JsonOpt,
    SeedOpt,
    console,
    get_config,
    json_output,
    print_json,
    quiet,
)
from flamectl.errors import MissionAborted

if TYPE_CHECKING:  # the mission (scipy, OpenCV) loads when a trial runs, not for --help
    from flamectl.mission.runner import RunResult


class Wind(StrEnum):
    light = "light"
    strong = "strong"


class FlameModelName(StrEnum):
    arc = "arc"
    line = "line"
    clothoid = "clothoid"
    auto = "auto"


def results_table(res: RunResult, title: str = "Raised-bed plot experiment results") -> Table:
    """Table II's layout: trial index, precision, centre offset (cm), and the average."""
    t = Table(title=title, title_justify="left")
    t.add_column("Trial Index", justify="center")
    t.add_column("Precision", justify="right")
    t.add_column("Center Offset (cm)", justify="right")
    t.add_column("Status", justify="left")
    for r in res.results:
        p, o = r.get("precision"), r.get("center_offset_cm")
        status = r.get("status", "?")
        note = status if status == "ok" else f"[red]{status}[/red]: {r.get('reason') or ''}"
        t.add_row(
            str(r.get("trial")),
            f"{100 * p:.1f}%" if p is not None else "—",
            f"{o:.2f}" if o is not None else "—",
            note,
        )
    mp, mo = res.means()
    t.add_section()
    t.add_row(
        "Avg.",
        f"{100 * mp:.1f}%" if mp is not None else "—",
        f"{mo:.2f}" if mo is not None else "—",
        f"{len(res.ok)}/{len(res.results)} ok",
    )
    return t


def summary_document(res: RunResult, wind: str, flame_model: str) -> dict[str, Any]:
    """``run-trial --json``: the run folder and Table II as data (every trial's result.json)."""
    return {"run_dir": str(res.run_dir), "wind": wind, "flame_model": flame_model, **res.summary()}


class _Display:
    """The live view: one line per trial with its stage, the latest event, and results so far."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.rows: dict[int, dict[str, Any]] = {}
        self.t0 = time.perf_counter()

    def render(self) -> Group:
        from flamectl.mission.trial import STAGES

        t = Table(show_header=True, header_style="bold", box=None, pad_edge=False)
        t.add_column("trial", justify="right")
        t.add_column("stage")
        t.add_column("progress")
        t.add_column("last event")
        t.add_column("precision", justify="right")
        t.add_column("offset cm", justify="right")
        for i in range(1, self.n + 1):
            r = self.rows.get(i)
            if r is None:
                t.add_row(str(i), "[dim]waiting[/dim]", "", "", "", "")
                continue
            k = STAGES.index(r["stage"]) + 1 if r.get("stage") in STAGES else 0
            bar = "█" * k + "·" * (len(STAGES) - k)
            p, o = r.get("precision"), r.get("offset")
            t.add_row(
                str(i),
                r.get("stage_text", ""),
                bar,
                r.get("event", ""),
                f"{100 * p:.1f}%" if p is not None else "",
                f"{o:.2f}" if o is not None else "",
            )
        head = Text(f"flamectl run-trial — {time.perf_counter() - self.t0:5.1f} s", style="bold")
        return Group(head, t)

    def on_start(self, i: int, td: Any) -> None:
        self.rows[i] = {"stage_text": "[cyan]starting[/cyan]", "event": ""}
        td.events.subscribe(lambda rec, i=i: self.on_event(i, rec))

    def on_event(self, i: int, rec: dict[str, Any]) -> None:
        row = self.rows.setdefault(i, {})
        ev = rec.get("event", "")
        if ev == "stage":
            row["stage"] = rec.get("name")
            row["stage_text"] = f"[cyan]{rec.get('name')}[/cyan] {rec.get('detail', '')}"
        elif ev not in ("torch_state",):
            row["event"] = f"{ev} @ {rec.get('t', 0):.1f} s"

    def on_end(self, i: int, result: dict[str, Any]) -> None:
        row = self.rows.setdefault(i, {})
        ok = result.get("status") == "ok"
        row["stage"] = "verify" if ok else row.get("stage")
        row["stage_text"] = (
            "[green]done[/green]" if ok else f"[red]aborted[/red] {result.get('reason') or ''}"[:90]
        )
        row["precision"], row["offset"] = result.get("precision"), result.get("center_offset_cm")


def run_trial(
    trials: Annotated[
        int, typer.Option("--trials", "-n", min=1, max=1000, help="Number of trials.")
    ] = 5,
    seed: SeedOpt = None,
    wind: Annotated[
        Wind | None, typer.Option("--wind", help="Simulator wind (overrides sim.wind).")
    ] = None,
    out: Annotated[
        Path,
        typer.Option("--out", "-o", help="Parent folder of the run folder (never overwritten)."),
    ] = Path("trials"),
    config: ConfigOpt = None,
    flame_model: Annotated[
        FlameModelName | None,
        typer.Option(
            "--flame-model",
            help="Flame model used for aiming: the paper's arc, the straight line, the clothoid, "
            "or auto (arc or clothoid per fit, whichever explains the silhouettes better).",
        ),
    ] = None,
    inject: Annotated[
        list[str] | None,
        typer.Option(
            "--inject",
            help="Inject a fault: FAULT\\[@SECONDS] (simulator; repeatable; see flamectl/safety/faults.py).",
        ),
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """Run the weed-flaming mission: detect, approach, locate, estimate the flame, aim, flame, verify.

    Runs on the simulator with the default config and on the robot with its config. Each trial writes a folder (trial.yaml, events.jsonl, capture/, fits.jsonl, rgbd/, verify/, result.json) under OUT/run-<timestamp>/; the end shows the paper's Table II.

    Ctrl-C (or SIGTERM) shuts the torch off first and leaves the trial folder readable with status "aborted".
    """
    from flamectl.mission.runner import RunInterrupted, apply_overrides, run_trials

    json_output(as_json)
    # precedence: command-line flags > the config file > the built-in defaults
    cfg = apply_overrides(
        get_config(config),
        seed=seed,
        wind=wind.value if wind else None,
        flame_model=flame_model.value if flame_model else None,
    )
    if inject:
        from flamectl.safety.faults import parse_faults

        parse_faults(inject)  # a bad spec fails before anything moves
    disp = _Display(trials)
    res: RunResult | None = None
    interrupted: RunInterrupted | None = None
    live = Live(
        disp.render(), console=console, refresh_per_second=4, transient=False, redirect_stderr=False
    )
    if quiet():
        live = None  # type: ignore[assignment]
    try:
        if live is not None:
            live.start()
        try:
            res = run_trials(
                cfg,
                trials=trials,
                out=out,
                inject=inject or (),
                on_trial_start=lambda i, td: (
                    disp.on_start(i, td),
                    live and live.update(disp.render()),
                ),
                on_stage=lambda i, n, d: live and live.update(disp.render()),
                on_trial_end=lambda i, r: (disp.on_end(i, r), live and live.update(disp.render())),
            )
        except RunInterrupted as err:
            interrupted = err
    finally:
        if live is not None:
            live.update(disp.render())
            live.stop()
    if res is None:
        raise interrupted or MissionAborted("run-trial ended without results")
    wind_s = cfg.sim.wind if cfg.uses_simulator() else "field"
    if as_json:
        print_json(summary_document(res, wind_s, cfg.mission.flame_model))
    else:
        console.print(
            results_table(
                res,
                f"Raised-bed plot experiment results ({wind_s} wind, {cfg.mission.flame_model} model)",
            )
        )
        console.print(f"trial folders: {res.run_dir}", highlight=False)
    if res.interrupted:
        raise RunInterrupted(res.interrupted)
    if len(res.ok) < len(res.results):
        aborted = [r for r in res.results if r.get("status") != "ok"]
        first = aborted[0]
        why = f"trial {first.get('trial')}: {first.get('reason') or 'no reason recorded'}"
        more = f" (and {len(aborted) - 1} more, see their result.json)" if len(aborted) > 1 else ""
        msg = f"{len(aborted)} of {len(res.results)} trials aborted — {why}{more}"
        raise MissionAborted(msg)
