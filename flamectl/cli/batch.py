"""`flamectl flame-fit SESSION... --jobs N [--scheduler ADDR]`: many sessions on a process pool or
a Dask cluster (:mod:`flamectl.interop.batch`), with the same progress bar and output files."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from flamectl.cli.common import console, err_console, quiet
from flamectl.errors import ConfigError, FlamectlError

if TYPE_CHECKING:
    from flamectl.flame import FitParams

BOTH = ("arc", "line")  # --model both: the paper's pair (Table I)


def fit_models(choice: str) -> list[str]:
    """The models of ``--model CHOICE`` (``both``: the paper's pair); ConfigError if unknown."""
    from flamectl.flame.curves import CURVES, MODEL_SETS

    models = list(BOTH) if choice == "both" else [choice]
    for m in models:
        if m not in CURVES and m not in MODEL_SETS:
            names = [*sorted(CURVES), *MODEL_SETS, "both"]
            msg = f"--model: expected one of {', '.join(names)}, got {m!r}"
            raise ConfigError(msg)
    return models


def check_threshold(threshold_K: float | None) -> None:
    """ConfigError unless ``threshold_K`` is None (the session's) or a positive temperature."""
    if threshold_K is not None and not threshold_K > 0:
        msg = f"--threshold: expected a positive temperature in Kelvin, got {threshold_K}"
        raise ConfigError(msg)


def fits_path(session: Path, model: str, out: Path | None, n_models: int) -> Path:
    """Where ``model``'s fits go: SESSION/fits-<model>.jsonl, or ``--out`` (with -<model> added
    to its name when several models are fitted)."""
    if out is None:
        return session / f"fits-{model}.jsonl"
    if n_models > 1:
        return out.with_name(f"{out.stem}-{model}{out.suffix or '.jsonl'}")
    return out


def fit_batch(
    sessions: list[Path],
    choice: str,
    out: Path | None,
    params: FitParams,
    threshold_K: float | None,
    jobs: int | None,
    scheduler: str | None,
    table: Callable[[dict[str, list[dict[str, Any]]]], Table],
) -> None:
    """Fit every session and print ``table`` of all records per model (Table I). Raises after
    the whole batch if any session failed, naming them; every other session's files are written."""
    from flamectl.interop.batch import run_batch

    models = fit_models(choice)
    check_threshold(threshold_K)
    if jobs is not None and jobs < 1:
        msg = f"--jobs: expected at least 1, got {jobs}"
        raise ConfigError(msg)
    if out is not None and len(sessions) > 1:
        msg = "--out: names one file; with several sessions each gets SESSION/fits-<model>.jsonl"
        raise ConfigError(msg)

    def out_path(session: Path, m: str) -> Path:
        return fits_path(session, m, out, len(models))

    progress = Progress(
        TextColumn(f"flame-fit [bold]{choice}[/bold] × {len(sessions)} session(s)"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=console,
        disable=quiet(),
        transient=False,
    )
    with progress:
        task = progress.add_task("fit", total=None)
        res = run_batch(
            sessions,
            models,
            params,
            threshold_K,
            out_path,
            jobs=jobs,
            scheduler=scheduler,
            on_total=lambda n: progress.update(task, total=n),
            on_frames=lambda n: progress.advance(task, n),
        )
    if not quiet():
        for key, path in res.outputs.items():
            if key in res.records:
                console.print(f"wrote {path}")
    for f in res.failures:
        what = f"{f.session} ({f.model})" if f.model else f.session
        err_console.print(
            f"[bold red]error:[/bold red] {escape(what)}: {escape(f.error)}",
            highlight=False,
            soft_wrap=True,
        )
    results: dict[str, list[dict[str, Any]]] = {m: [] for m in models}
    for (_, m), recs in res.records.items():
        results[m] += recs
    if not quiet():
        console.print(table(results))
    if res.failures:
        bad = sorted({f.session for f in res.failures})
        msg = f"{len(bad)} of {len(sessions)} session(s) failed ({', '.join(bad)}); the others were written"
        raise FlamectlError(msg)
