"""`flamectl run-plot`: flame every weed of a plot, crops unharmed, resumable (issue #14)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from flamectl.cli.common import ConfigOpt, SeedOpt, console, get_config, quiet
from flamectl.cli.trial import FlameModelName, Wind

if TYPE_CHECKING:
    from flamectl.mission.plot import PlotOutcome, PlotStopped


def plot_table(result: dict[str, Any], title: str) -> Table:
    """One line per weed, then the totals."""
    t = Table(title=title, title_justify="left")
    for col, just in (
        ("Weed", "left"),
        ("Stop", "right"),
        ("Outcome", "left"),
        ("Precision", "right"),
        ("Offset (cm)", "right"),
        ("Burn (s)", "right"),
        ("Note", "left"),
    ):
        t.add_column(col, justify=just)  # type: ignore[arg-type]
    for r in result.get("weeds", []):
        p, o, b = r.get("precision"), r.get("center_offset_cm"), r.get("burn_s")
        oc = r.get("outcome", "?")
        style = {"treated": "green", "skipped": "yellow"}.get(oc, "red")
        t.add_row(
            str(r.get("weed")),
            "" if r.get("stop") is None else str(r.get("stop")),
            f"[{style}]{oc}[/{style}]",
            f"{100 * p:.1f}%" if p is not None else "—",
            f"{o:.2f}" if o is not None else "—",
            f"{b:.1f}" if b is not None else "—",
            str(r.get("reason") or ""),
        )
    return t


def totals_lines(result: dict[str, Any]) -> list[str]:
    mp, mo = result.get("mean_precision"), result.get("mean_center_offset_cm")
    lines = [
        f"weeds: {result.get('weeds_detected')} detected, {result.get('weeds_treated')} treated, "
        f"{len(result.get('weeds_skipped') or {})} skipped, {len(result.get('weeds_failed') or {})} "
        f"failed, {len(result.get('weeds_pending') or [])} pending; crops damaged "
        f"(mission's check): {result.get('crops_damaged')}",
        f"mean precision {'—' if mp is None else f'{100 * mp:.1f}%'}, mean offset "
        f"{'—' if mo is None else f'{mo:.2f} cm'}; time {result.get('time_s')} s "
        f"({result.get('time_per_weed_s')} s/weed), {result.get('stops')} stops, walk "
        f"{result.get('walk_m')} m, gas {result.get('gas_open_s')} s = {result.get('propane_g')} g propane",
    ]
    tr = result.get("truth")
    if tr:
        tp, to = tr.get("mean_precision"), tr.get("mean_center_offset_cm")
        lines.append(
            f"truth: {tr.get('weeds_killed')}/{tr.get('weeds_total')} weeds killed, "
            f"{len(tr.get('weeds_missed') or [])} missed, {tr.get('crop_plants_heated')} crop plants "
            f"heated ({tr.get('crop_hot_cm2')} cm²), precision "
            f"{'—' if tp is None else f'{100 * tp:.1f}%'}, offset {'—' if to is None else f'{to:.2f} cm'}"
        )
    return lines


class _Status:
    def __init__(self) -> None:
        self.t0 = time.perf_counter()
        self.s: dict[str, Any] = {}

    def render(self) -> Group:
        s = self.s
        head = Text(f"flamectl run-plot — {time.perf_counter() - self.t0:5.1f} s", style="bold")
        line = Text(
            f"stop {s.get('stop', '—')}  weed {s.get('weed') or '—'}  "
            f"{s.get('stage', 'starting')}: {s.get('detail', '')}"[:120]
        )
        return Group(head, line)


def run_plot_cmd(
    weeds: Annotated[
        int | None,
        typer.Option("--weeds", min=0, max=400, help="Simulator: weeds in the plot (15)."),
    ] = None,
    rows: Annotated[
        int | None, typer.Option("--rows", min=1, max=20, help="Simulator: crop rows (2).")
    ] = None,
    length: Annotated[
        float | None,
        typer.Option("--length", min=1.0, max=100.0, help="Simulator: row length, m (6)."),
    ] = None,
    seed: SeedOpt = None,
    wind: Annotated[
        Wind | None, typer.Option("--wind", help="Simulator wind (overrides sim.wind).")
    ] = None,
    flame_model: Annotated[
        FlameModelName | None, typer.Option("--flame-model", help="Flame model used for aiming.")
    ] = None,
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Parent folder of the plot folder.")
    ] = Path("plots"),
    resume: Annotated[
        Path | None,
        typer.Option("--resume", help="Continue this plot folder (never flames a weed twice)."),
    ] = None,
    config: ConfigOpt = None,
    inject: Annotated[
        list[str] | None,
        typer.Option("--inject", help="Inject a fault: FAULT\\[@SECONDS] (simulator; repeatable)."),
    ] = None,
) -> None:
    """Treat a plot: survey, weed map, base stops, then per stop one flame estimate and per weed
    close-up, aim, crop keep-out, sighting, dwell, verification.

    Writes OUT/plot-<timestamp>/ (plot.json, events.jsonl, one trial folder per weed, result.json);
    --resume PLOTDIR continues a stopped plot with the first untreated weed. Ctrl-C, a fault or a
    kill closes the gas first; the plot folder stays resumable.
    """
    # the mission (numpy, OpenCV, shapely) only when the command runs, not for --help
    from flamectl.mission.plot import PlotStopped, plot_config, run_plot
    from flamectl.mission.runner import apply_overrides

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
    plot = None if resume is not None else plot_config(cfg, rows=rows, length_m=length, weeds=weeds)
    st = _Status()
    live = None if quiet() else Live(st.render(), console=console, refresh_per_second=4)

    def on_status(s: dict[str, Any]) -> None:
        st.s = s
        if live is not None:
            live.update(st.render())

    res: PlotOutcome | None = None
    stopped: PlotStopped | None = None
    if live is not None:
        live.start()
    try:
        res = run_plot(
            cfg, plot=plot, out=out, resume=resume, inject=inject or (), on_status=on_status
        )
    except PlotStopped as err:
        stopped = err
    finally:
        if live is not None:
            live.stop()
    root = res.root if res is not None else None
    if stopped is not None:
        root = stopped.root
    import json

    result = json.loads((root / "result.json").read_text()) if root is not None else {}
    wind_s = cfg.sim.wind if cfg.uses_simulator() else "field"
    console.print(
        plot_table(result, f"Plot results ({wind_s} wind, {cfg.mission.flame_model} model)")
    )
    for ln in totals_lines(result):
        console.print(ln, highlight=False)
    console.print(f"plot folder: {root}", highlight=False)
    if stopped is not None:
        raise stopped
