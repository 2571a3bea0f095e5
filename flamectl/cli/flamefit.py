"""`flamectl flame-fit`: fit the flame model to every frame of a capture session."""

from __future__ import annotations

import os
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from flamectl.cli.batch import check_threshold, fit_models, fits_path
from flamectl.cli.common import (
    ConfigOpt,
    JsonOpt,
    console,
    err_console,
    get_config,
    json_output,
    print_json,
    quiet,
)
from flamectl.errors import ConfigError

if TYPE_CHECKING:  # the fit (scipy, OpenCV) and numpy load when a fit runs, not for --help
    from flamectl.flame import FitParams
    from flamectl.io.capture import Frame, Session

MODEL_NAMES = {"arc": "Circular Arc", "line": "Straight Line"}

_worker: dict[str, Any] = {}


def fit_frame(*args: Any, **kwargs: Any) -> Any:
    """:func:`flamectl.flame.fit_frame`, imported on the first fit (scipy, OpenCV: not for --help)."""
    from flamectl.flame import fit_frame as fit

    return fit(*args, **kwargs)


def _params_from_config(config: Path | None) -> tuple[FitParams, str | None, float | None]:
    """FitParams from the config's ``flame_fit`` section (defaults if there is no config file).

    Precedence (highest first): command-line flags, the config file, FitParams' defaults.
    """
    from flamectl.flame import FitParams

    try:
        cfg = get_config(config, check_files=False)
    except ConfigError:
        if config is not None:
            raise
        return FitParams(), None, None
    sec = cfg.flame_fit
    return sec.fit_params(), sec.model, sec.threshold_K


def _init_worker(
    session: str,
    params: FitParams,
    threshold: float,
    frames: list[Frame] | None = None,
    opened: Session | None = None,
) -> None:
    try:  # one BLAS thread per worker: the fit is many tiny solves
        from threadpoolctl import threadpool_limits

        _worker["limits"] = threadpool_limits(1)
    except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
        pass
    from flamectl.io.capture import Session

    s = opened if opened is not None else Session.open(session)  # the serial run's: opened once
    _worker["session"] = s
    # the frame list is parsed once per process, here (not per frame: that made a run quadratic)
    _worker["frames"] = frames if frames is not None else s.frame_list()
    _worker["params"] = params
    _worker["threshold"] = threshold


def _fit_one(job: tuple[int, str]) -> dict[str, Any]:
    """Fit frame number ``job[0]`` with model ``job[1]`` in a (worker) process."""
    from flamectl.interop.batch import frame_record  # the one record of every flame-fit path

    index, model = job
    s: Session = _worker["session"]
    frame: Frame = _worker["frames"][index]
    return frame_record(s, frame, _worker["threshold"], _worker["params"], model, fit_frame)


def _identity(path: Path) -> tuple[str, tuple[int, int] | None]:
    """A path's resolved spelling and, if it exists, its (device, inode): two names of one file
    (a symlink, a hard link, ``..``) compare equal."""
    real = os.path.realpath(path)
    try:
        st = os.stat(real)
    except OSError:
        return real, None
    return real, (st.st_dev, st.st_ino)


def check_outputs(sess: Session, frames: list[Frame], outs: list[Path]) -> None:
    """Refuse (ConfigError, before anything is written) an output that is one of the inputs:
    the session folder, session.yaml, the frames file or a frame's image."""
    inputs: dict[str, str] = {}
    by_inode: dict[tuple[int, int], str] = {}

    def add(path: Path, what: str) -> None:
        real, ino = _identity(path)
        inputs.setdefault(real, what)
        if ino is not None:
            by_inode.setdefault(ino, what)

    add(sess.root, "the session folder")
    add(sess.root / "session.yaml", "the session header")
    add(sess.frames_file, "the session's frame list")
    for f in frames:
        for cam, img in f.images.items():
            add(img, f"the {cam} image of frame {f.id}")
    for out in outs:
        real, ino = _identity(out)
        what = inputs.get(real) or (by_inode.get(ino) if ino is not None else None)
        if what is None and os.path.isdir(real):
            what = "a folder"
        if what is not None:
            msg = f"--out {out}: is {what}; refusing to overwrite an input (nothing was changed)"
            raise ConfigError(msg)


def _run(
    session: Path,
    model: str,
    out: Path,
    params: FitParams,
    threshold: float,
    workers: int,
    frames: list[Frame],
    sess: Session | None = None,
) -> list[dict[str, Any]]:
    """Fit every frame into ``out``: appended to ``out.partial`` as they come, renamed over
    ``out`` only when all are done, so an interrupted run leaves the previous ``out`` intact (and
    the fits made so far in ``out.partial``)."""
    from flamectl.io.atomic import fsync_dir
    from flamectl.io.fits import FitsWriter

    n = len(frames)
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_name(out.name + ".partial")
    partial.unlink(missing_ok=True)
    writer = FitsWriter(partial)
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
            _init_worker(str(session), params, threshold, frames, sess)
            for j in jobs:
                yield _fit_one(j)
            return
        with ProcessPoolExecutor(
            workers, initializer=_init_worker, initargs=(str(session), params, threshold)
        ) as ex:
            yield from ex.map(_fit_one, jobs, chunksize=2)

    done = False
    try:
        with progress:
            task = progress.add_task("fit", total=n)
            for rec in results():
                wind = rec.pop("_wind", None)
                writer.append(rec)
                rec["_wind"] = wind
                records.append(rec)
                progress.advance(task)
        done = True
    finally:
        writer.close()
        if done:
            os.replace(partial, out)
            fsync_dir(out.parent)
        elif not quiet():
            err_console.print(
                f"interrupted: {escape(str(out))} left as it was; the {len(records)} fit(s) "
                f"made so far are in {escape(str(partial))}",
                highlight=False,
                soft_wrap=True,
            )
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
        list[Path],
        typer.Argument(help="Capture session folder(s) (flamectl-capture/1).", show_default=False),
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
    jobs: Annotated[
        int | None,
        typer.Option(
            "--jobs",
            help="Batch over the sessions: N local worker processes (default: one per core), or "
            "the workers of --scheduler's cluster.",
            show_default=False,
        ),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            help="Dask scheduler, tcp://HOST:PORT: batch on that cluster.",
            envvar="DASK_SCHEDULER_ADDRESS",
            show_default=False,
        ),
    ] = None,
    fuse: Annotated[
        bool,
        typer.Option(
            "--fuse",
            help="Also fit each burn jointly and write fused-<model>.jsonl beside the fits "
            "(docs/fused-format.md).",
        ),
    ] = False,
    temporal: Annotated[
        str,
        typer.Option(
            "--temporal",
            help="Per-frame fits with the burn's other frames as prior: off (each frame alone), "
            "causal (only earlier frames: what the mission can do in real time) or smooth (all "
            "the burn's frames, both ways: offline).",
        ),
    ] = "off",
    config: ConfigOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Fit the flame model (paper's arc + GP width + IoU refinement) to every frame of a session.

    Writes one fits.jsonl record per frame (error records for frames that cannot be fitted) and
    prints mean precision / IoU per wind label in the layout of the paper's Table I.
    """
    from flamectl.io.capture import Session

    json_output(as_json)
    params, cfg_model, cfg_threshold = _params_from_config(config)
    if temporal not in ("off", "causal", "smooth"):
        msg = f"--temporal: expected off, causal or smooth, got {temporal!r}"
        raise ConfigError(msg)
    if len(session) > 1 or jobs is not None or scheduler is not None:
        if temporal != "off":
            msg = "--temporal: fits one session at a time (not with several sessions or --jobs)"
            raise ConfigError(msg)
        from flamectl.cli.batch import fit_batch  # sessions in chunks on a pool or a Dask cluster

        thr_b = threshold if threshold is not None else cfg_threshold
        fit_batch(session, model or cfg_model or "arc", out, params, thr_b, jobs, scheduler, _table)
        return
    session = session[0]  # type: ignore[assignment]
    sess = Session.open(session)
    models = fit_models(model or cfg_model or "arc")
    thr = threshold if threshold is not None else (cfg_threshold or sess.threshold_K)
    check_threshold(thr)
    frames = sess.frame_list()
    n = len(frames)
    workers = max(1, min(workers, os.cpu_count() or 1, max(n, 1)))
    paths = {m: fits_path(session, m, out, len(models)) for m in models}
    check_outputs(sess, frames, list(paths.values()))
    results: dict[str, list[dict[str, Any]]] = {}
    for m, path in paths.items():
        if temporal == "off":
            results[m] = _run(session, m, path, params, thr, workers, frames, sess)
        else:
            from flamectl.io.fused import temporal_fits  # burn by burn, in time order

            winds = {f.id: f.wind for f in frames}
            results[m] = temporal_fits(sess, m, path, params, thr, temporal, frames)
            for rec in results[m]:
                rec["_wind"] = winds.get(str(rec["id"]))
        if not quiet():
            console.print(f"wrote {path}")
        if fuse:
            from flamectl.io.fused import fuse_session  # the joint fit: numpy/scipy

            fused = path.with_name(f"fused-{m}.jsonl")
            fuse_session(sess, m, fused, params, thr, {str(r["id"]): r for r in results[m]})
            if not quiet():
                console.print(f"wrote {fused}")
    if as_json:
        print_json(table_one_document(session, paths, results))
    elif not quiet():
        console.print(_table(results))


def table_one_document(
    session: Path, paths: dict[str, Path], results: dict[str, list[dict[str, Any]]]
) -> dict[str, Any]:
    """``flame-fit --json``: Table I as data: per model and wind label, the mean reprojection
    precision and IoU (0..1, unfittable frames as 0) over ``n`` frames, and the fits files."""
    return {
        "session": str(session),
        "fits": {m: str(p) for m, p in paths.items()},
        "table1": {
            m: {lab: {"precision": p, "iou": i, "n": n} for lab, (p, i, n) in _summary(r).items()}
            for m, r in results.items()
        },
        "failed_frames": {m: sum(1 for rec in r if "error" in rec) for m, r in results.items()},
    }
