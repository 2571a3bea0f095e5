"""Re-fitting many sessions at once: a local process pool, or a Dask distributed cluster.

The work is cut into chunks of consecutive frames of one session and model (``FitJob``); a worker
opens the session once per chunk, fits each frame exactly as ``flamectl flame-fit`` does, and sends
the records back. Records are written per session and model in frame order as chunks arrive (to
``fits-<model>.jsonl.part``, renamed when the session is complete), so the files equal a serial
run's. A frame that cannot be fitted is an error record; a session that cannot be read, or whose
chunk dies with its worker, is a :class:`SessionFailure` — the rest of the batch goes on.

``distributed`` is imported only when a scheduler address is given.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flamectl.errors import ConfigError, FlamectlError
from flamectl.flame import FitParams, fit_frame
from flamectl.io.atomic import fsync_dir
from flamectl.io.capture import Frame, Session
from flamectl.io.fits import FitsWriter

CHUNK_FRAMES = 8  # a few seconds of fitting: amortises the session parse, keeps 2+ workers busy


@dataclass(frozen=True)
class FitJob:
    """Frames ``start:stop`` of one session, fitted with one model. ``frames`` are those frames,
    parsed once by the caller: a worker re-parsing the whole frame list for every chunk made a
    batch quadratic in the session length (issue 15)."""

    session: str
    model: str
    start: int
    stop: int
    threshold_K: float
    params: FitParams
    frames: tuple[Frame, ...] | None = None


@dataclass(frozen=True)
class SessionFailure:
    session: str
    model: str | None
    error: str


@dataclass
class BatchResult:
    records: dict[tuple[str, str], list[dict[str, Any]]] = field(default_factory=dict)
    outputs: dict[tuple[str, str], Path] = field(default_factory=dict)
    failures: list[SessionFailure] = field(default_factory=list)


def frame_record(
    session: Session,
    frame: Frame,
    threshold_K: float,
    params: FitParams,
    model: str,
    fit: Callable[..., Any] | None = None,
) -> dict[str, Any]:
    """One frame's fits.jsonl record, as every ``flame-fit`` path writes it (with ``_wind``, the
    frame's wind label, for Table I; not written). A frame that cannot be fitted or whose image
    cannot be read is an error record; a ConfigError (bad parameters) is raised. ``fit``:
    :func:`flamectl.flame.fit_frame` unless given."""
    rec: dict[str, Any]
    try:
        images = {c: frame.load_image(c) for c in frame.images if c in session.cameras}
        res = (fit or fit_frame)(
            images, session.cameras, frame.T_cam_nozzle, threshold_K, params, model
        )
        rec = res.record(frame.id)
    except ConfigError:
        raise
    except FlamectlError as err:  # unfittable (FitError), or an unreadable image
        rec = {"id": frame.id, "model": model, "error": str(err)}
    rec["_wind"] = frame.wind
    return rec


_SESSIONS: dict[tuple[str, int, int], Session] = {}  # a worker's open sessions


def _open(path: str) -> Session:
    """``Session.open``, once per worker process and session header version (a long-lived Dask
    worker sees an edited session.yaml anew)."""
    try:
        st = os.stat(Path(path) / "session.yaml")
    except OSError:
        return Session.open(path)  # its own one-line FormatError
    key = (os.path.realpath(path), st.st_mtime_ns, st.st_size)
    s = _SESSIONS.get(key)
    if s is None:
        if len(_SESSIONS) > 64:
            _SESSIONS.clear()
        s = _SESSIONS[key] = Session.open(path)
    return s


_ONE_BLAS_THREAD: list[Any] = []  # set once in a local pool's worker (see _init_local_worker)


def _init_local_worker() -> None:
    """A local pool worker: one BLAS thread for its whole life (the fit is many tiny solves),
    set once — threadpoolctl takes ~1 ms per call, per chunk that was 0.16 ms a frame."""
    try:
        from threadpoolctl import threadpool_limits

        _ONE_BLAS_THREAD.append(threadpool_limits(1))
    except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
        pass


def fit_chunk(job: FitJob) -> list[dict[str, Any]]:
    """Fit one chunk in a worker; per-frame failures become error records (as flame-fit's)."""
    limits: Any = None
    if not _ONE_BLAS_THREAD:  # a Dask worker: limited for this chunk only, then restored
        try:
            from threadpoolctl import threadpool_limits

            limits = threadpool_limits(1)
        except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
            pass
    try:
        s = _open(job.session)
        frames = job.frames
        if frames is None:  # a job built by hand: its slice of the frame list
            frames = tuple(s.frame_list()[job.start : job.stop])
        return [frame_record(s, f, job.threshold_K, job.params, job.model) for f in frames]
    finally:
        if limits is not None:
            limits.restore_original_limits()


class _Pool:
    """``submit`` / ``as_completed`` over a local process pool or a Dask client."""

    def __init__(self, jobs: int, scheduler: str | None) -> None:
        self.client: Any = None
        self.pool: ProcessPoolExecutor | None = None
        if scheduler:
            try:
                from distributed import Client
            except ImportError as err:
                msg = "--scheduler needs dask[distributed] (pip install 'flamectl[interop]')"
                raise ConfigError(msg) from err
            try:
                self.client = Client(scheduler, timeout="10s")
            except (OSError, TimeoutError, ValueError) as err:  # unreachable, or a bad address
                msg = f"--scheduler: no Dask scheduler answers at {scheduler} ({err})"
                raise ConfigError(msg) from err
        else:
            self.pool = ProcessPoolExecutor(jobs, initializer=_init_local_worker)

    def submit(self, job: FitJob) -> Any:
        if self.client is not None:
            # pure=False: a re-run of the same chunk is fitted again, not served from a cache
            return self.client.submit(fit_chunk, job, pure=False)
        assert self.pool is not None
        return self.pool.submit(fit_chunk, job)

    def completed(self, futures: list[Any]) -> Iterator[Any]:
        if self.client is not None:
            from distributed import as_completed as dask_completed

            yield from dask_completed(futures)
        else:
            yield from as_completed(futures)

    @staticmethod
    def result(fut: Any) -> list[dict[str, Any]]:
        return list(fut.result())

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
        if self.pool is not None:
            self.pool.shutdown(cancel_futures=True)


def default_jobs() -> int:
    return max(1, os.cpu_count() or 1)


def run_batch(
    sessions: list[Path],
    models: list[str],
    params: FitParams,
    threshold_K: float | None,
    out_path: Callable[[Path, str], Path],
    jobs: int | None = None,
    scheduler: str | None = None,
    on_frames: Callable[[int], None] | None = None,
    on_total: Callable[[int], None] | None = None,
    chunk: int = CHUNK_FRAMES,
) -> BatchResult:
    """Fit every frame of every session with every model; returns records per (session, model)."""
    result = BatchResult()
    jobs_list: list[FitJob] = []
    n_frames: dict[tuple[str, str], int] = {}
    for path in sessions:
        try:
            s = Session.open(path)
            frames = s.frame_list()  # parsed once here; each job carries its frames
            n = len(frames)
        except FlamectlError as err:
            result.failures.append(SessionFailure(str(path), None, str(err)))
            continue
        thr = threshold_K if threshold_K is not None else s.threshold_K
        for m in models:
            key = (str(path), m)
            starts = list(range(0, n, chunk)) or [0]
            n_frames[key] = n
            result.records[key] = []
            result.outputs[key] = out_path(path, m)
            jobs_list += [
                FitJob(
                    str(path), m, a, min(a + chunk, n), thr, params, tuple(frames[a : a + chunk])
                )
                for a in starts
            ]
    if on_total is not None:
        on_total(sum(j.stop - j.start for j in jobs_list))
    if not jobs_list:
        return result
    writers: dict[tuple[str, str], Any] = {}
    # chunks that arrived before one of their predecessors: start -> (stop, records)
    pending: dict[tuple[str, str], dict[int, tuple[int, list[dict[str, Any]]]]] = {
        k: {} for k in n_frames
    }
    written: dict[tuple[str, str], int] = dict.fromkeys(n_frames, 0)
    failed: set[tuple[str, str]] = set()
    for key, out in result.outputs.items():
        out.parent.mkdir(parents=True, exist_ok=True)
        part = out.with_name(out.name + ".part")
        part.unlink(missing_ok=True)
        writers[key] = FitsWriter(part)
    pool = _Pool(jobs or default_jobs(), scheduler)
    try:
        futures = {}
        for j in jobs_list:
            futures[pool.submit(j)] = j
        for fut in pool.completed(list(futures)):
            j = futures[fut]
            key = (j.session, j.model)
            try:
                recs = pool.result(fut)
            except Exception as err:  # a worker died, or the session broke under it
                if key not in failed:
                    failed.add(key)
                    why = str(err).splitlines()[0] if str(err) else type(err).__name__
                    result.failures.append(SessionFailure(j.session, j.model, why))
                continue
            if on_frames is not None:
                on_frames(j.stop - j.start)
            if key in failed:
                continue
            pending[key][j.start] = (j.stop, recs)
            # write what is contiguous from the start: the file's order is the session's
            while written[key] in pending[key]:
                stop, chunk_recs = pending[key].pop(written[key])
                for rec in chunk_recs:
                    wind = rec.pop("_wind", None)
                    writers[key].append(rec)
                    rec["_wind"] = wind
                result.records[key] += chunk_recs
                if stop == written[key]:  # an empty session: its one chunk is empty
                    break
                written[key] = stop
    finally:
        pool.close()
        for key, w in writers.items():
            w.close()
            part = result.outputs[key].with_name(result.outputs[key].name + ".part")
            if key not in failed and written[key] == n_frames[key]:
                os.replace(part, result.outputs[key])  # only a complete file takes the name
                fsync_dir(result.outputs[key].parent)
    for key in failed:
        result.records.pop(key, None)
    return result
