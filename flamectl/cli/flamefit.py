"""`flamectl flame-fit`: fit the flame model to every frame of a capture session."""

from __future__ import annotations

import os
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from flamectl.cli.common import ConfigOpt, console, get_config, quiet
from flamectl.errors import ConfigError, FitError, FlamectlError
from flamectl.flame import FitParams, fit_frame
from flamectl.flame.curves import CURVES
from flamectl.io.capture import Session
from flamectl.io.fits import FitsWriter
from flamectl.io.fused import fuse_session

MODEL_NAMES = {"arc": "Circular Arc", "line": "Straight Line"}

_worker: dict[str, Any] = {}


def _params_from_config(config: Path | None) -> tuple[FitParams, str | None, float | None]:
    """FitParams from the config's ``flame_fit`` section (defaults if there is no config file).

    Precedence (highest first): command-line flags, the config file, FitParams' defaults.
    """
    try:
        cfg = get_config(config, check_files=False)
    except ConfigError:
        if config is not None:
            raise
        return FitParams(), None, None
    sec = cfg.flame_fit
    return sec.fit_params(), sec.model, sec.threshold_K


def _init_worker(session: str, params: FitParams, threshold: float) -> None:
    try:  # one BLAS thread per worker: the fit is many tiny solves
        from threadpoolctl import threadpool_limits

        _worker["limits"] = threadpool_limits(1)
    except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
        pass
    _worker["session"] = Session.open(session)
    _worker["params"] = params
    _worker["threshold"] = threshold


def _fit_one(job: tuple[int, str]) -> dict[str, Any]:
    """Fit frame number ``job[0]`` with model ``job[1]`` in a (worker) process."""
    index, model = job
    s: Session = _worker["session"]
    frame = _worker.setdefault("frames", s.frame_list())[index]
    rec: dict[str, Any]
    try:
        images = {c: frame.load_image(c) for c in frame.images if c in s.cameras}
        res = fit_frame(
            images, s.cameras, frame.T_cam_nozzle, _worker["threshold"], _worker["params"], model
        )
        rec = res.record(frame.id)
    except FitError as err:
        rec = {"id": frame.id, "model": model, "error": str(err)}
    except ConfigError:
        raise
    except FlamectlError as err:  # an unreadable image: this frame cannot be fitted
        rec = {"id": frame.id, "model": model, "error": str(err)}
    rec["_wind"] = frame.wind
    return rec


def _run(
    session: Path, model: str, out: Path, params: FitParams, threshold: float, workers: int, n: int
) -> list[dict[str, Any]]:
    out.parent.mkdir(parents=True, exist_ok=True)
    out.unlink(missing_ok=True)
    writer = FitsWriter(out)
    records: list[dict[str, Any]] = []
    jobs = [(i, model) for i in range(n)]
    progress = Progress(
        TextColumn(f"flame-fit [bold]{model}[/bold]"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=console,
        disable=quiet(),
        transient=False,
    )

    def results() -> Iterator[dict[str, Any]]:
        if workers <= 1:
            _init_worker(str(session), params, threshold)
            for j in jobs:
                yield _fit_one(j)
            return
        with ProcessPoolExecutor(
            workers, initializer=_init_worker, initargs=(str(session), params, threshold)
        ) as ex:
            yield from ex.map(_fit_one, jobs, chunksize=2)

    try:
        with progress:
            task = progress.add_task("fit", total=n)
            for rec in results():
                wind = rec.pop("_wind", None)
                writer.append(rec)
                rec["_wind"] = wind
                records.append(rec)
                progress.advance(task)
    finally:
        writer.close()
    return records


def _summary(records: list[dict[str, Any]]) -> dict[str, tuple[float, float, int]]:
    """Mean (precision, IoU, n) per wind label and ``overall``; error frames count as zero."""
    groups: dict[str, list[tuple[float, float]]] = {}
    for rec in records:
        sc = rec.get("score") or {}
        if "error" in rec or not sc:
            p = i = 0.0
        else:
            p = sum(v["precision"] for v in sc.values()) / len(sc)
            i = sum(v["iou"] for v in sc.values()) / len(sc)
        groups.setdefault(str(rec.get("_wind") or "unlabelled"), []).append((p, i))
        groups.setdefault("overall", []).append((p, i))
    return {
        k: (sum(a for a, _ in v) / len(v), sum(b for _, b in v) / len(v), len(v))
        for k, v in groups.items()
    }


def _table(results: dict[str, list[dict[str, Any]]]) -> Table:
    sums = {m: _summary(r) for m, r in results.items()}
    labels = sorted({k for s in sums.values() for k in s if k != "overall"})
    table = Table(
        title="Flame estimation (paper Table I): mean reprojection precision / mean IoU",
        caption="per frame: mean of both views; unfittable frames count as 0",
    )
    table.add_column("")
    first = next(iter(sums.values()))
    for lab in [*labels, "overall"]:
        name = f"{lab.capitalize()} Wind" if lab in ("light", "strong") else lab.capitalize()
        n = first[lab][2] if lab in first else 0
        table.add_column(f"{name} (n={n})", justify="right")
    for m in sorted(results, key=lambda k: (k != "line", k)):  # paper order: line, then arc
        s = sums[m]
        cells = [
            f"{100 * s[lab][0]:.1f}% / {100 * s[lab][1]:.1f}%" if lab in s else "–"
            for lab in [*labels, "overall"]
        ]
        table.add_row(MODEL_NAMES.get(m, m), *cells)
    return table


def flame_fit(
    session: Annotated[
        Path,
        typer.Argument(help="Capture session folder (flamectl-capture/1).", show_default=False),
    ],
    model: Annotated[
        str | None,
        typer.Option(
            "--model",
            "-m",
            help="Centre-curve model: arc, line, or both. Default: the config's flame_fit.model, "
            "else arc.",
            show_default=False,
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            "-o",
            help="Output fits file. Default: SESSION/fits-<model>.jsonl. With --model both, "
            "-arc/-line is added to the file name.",
            show_default=False,
        ),
    ] = None,
    threshold: Annotated[
        float | None,
        typer.Option(
            "--threshold", help="Silhouette threshold in Kelvin (default: the session's)."
        ),
    ] = None,
    workers: Annotated[int, typer.Option("--workers", "-j", min=1, help="Worker processes.")] = 1,
    fuse: Annotated[
        bool,
        typer.Option(
            "--fuse",
            help="Also fit each burn jointly and write fused-<model>.jsonl beside the fits "
            "(docs/fused-format.md).",
        ),
    ] = False,
    config: ConfigOpt = None,
) -> None:
    """Fit the flame model (paper's arc + GP width + IoU refinement) to every frame of a session.

    Writes one fits.jsonl record per frame (error records for frames that cannot be fitted) and
    prints mean precision / IoU per wind label in the layout of the paper's Table I.
    """
    params, cfg_model, cfg_threshold = _params_from_config(config)
    sess = Session.open(session)
    choice = model or cfg_model or "arc"
    models = ["arc", "line"] if choice == "both" else [choice]  # both: the paper's pair
    for m in models:
        if m not in CURVES:
            msg = f"--model: expected one of {', '.join([*sorted(CURVES), 'both'])}, got {m!r}"
            raise ConfigError(msg)
    thr = threshold if threshold is not None else (cfg_threshold or sess.threshold_K)
    if not thr > 0:
        msg = f"--threshold: expected a positive temperature in Kelvin, got {thr}"
        raise ConfigError(msg)
    n = len(sess.frame_list())
    workers = max(1, min(workers, os.cpu_count() or 1, max(n, 1)))
    results: dict[str, list[dict[str, Any]]] = {}
    for m in models:
        if out is None:
            path = session / f"fits-{m}.jsonl"
        elif len(models) > 1:
            path = out.with_name(f"{out.stem}-{m}{out.suffix or '.jsonl'}")
        else:
            path = out
        results[m] = _run(session, m, path, params, thr, workers, n)
        if not quiet():
            console.print(f"wrote {path}")
        if fuse:
            fused = path.with_name(f"fused-{m}.jsonl")
            fuse_session(sess, m, fused, params, thr, {str(r["id"]): r for r in results[m]})
            if not quiet():
                console.print(f"wrote {fused}")
    if not quiet():
        console.print(_table(results))
