"""flame-fit output (``fits.jsonl``): one JSON object per input frame, same ``id``.

See ``shared/spec/capture-format.md``. Records are appended one by one and each is flushed to the
OS at once (:class:`FitsWriter`), so an interrupted, killed or crashed run keeps every fit made
so far; they reach the disk by an fsync at most :data:`FSYNC_INTERVAL_S` apart and at close.
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from flamectl.errors import FormatError
from flamectl.io.atomic import JsonlAppender, read_jsonl, to_jsonable

log = logging.getLogger(__name__)


FSYNC_INTERVAL_S = (
    0.25  # fits are derived data: an fsync at the first record this long after the last
)


class FitsWriter(JsonlAppender):
    """:class:`JsonlAppender` for fit records, at a frame rate of 150/s.

    Every record is written and flushed to the OS at once (a killed or crashed process loses
    none), but fsync'd at most every :data:`FSYNC_INTERVAL_S` and at :meth:`close` — an fsync per
    record took ~0.8 ms of wall time here, more than a tenth of a frame's budget; a fits file is
    re-computable from its session, which stays fsync'd frame by frame. ``close`` fsyncs before
    the caller renames the ``.partial`` file over the result, so the rename never outruns the
    data. A record that is plain JSON already (lists of Python floats, as
    :meth:`.FitResult.record` builds it) is dumped as it is — the line ``to_jsonable`` would give,
    without walking its ~200 numbers in Python; anything else (numpy values, NaN) is converted."""

    def __init__(self, path: Path, *, fsync: bool = True) -> None:
        super().__init__(path, fsync=fsync)
        self._synced_at = time.monotonic()
        self._dirty = False

    def append(self, record: dict[str, Any]) -> None:
        try:
            line = json.dumps(record, separators=(", ", ": "), allow_nan=False)
        except (TypeError, ValueError):  # numpy types, non-str keys, NaN/inf: convert first
            line = json.dumps(to_jsonable(record), separators=(", ", ": "))
        self._fh.write((line + "\n").encode("utf-8"))
        self._fh.flush()
        self._dirty = True
        if self._fsync and time.monotonic() - self._synced_at >= FSYNC_INTERVAL_S:
            self._sync()

    def _sync(self) -> None:
        os.fsync(self._fh.fileno())
        self._synced_at = time.monotonic()
        self._dirty = False

    def close(self) -> None:
        if not self._fh.closed:
            if self._fsync and self._dirty:
                self._sync()
            self._fh.close()


def read_fits(path: Path | str) -> dict[str, dict[str, Any]]:
    """Read a fits file into ``{frame id: record}``. A truncated last line is skipped with a warning.

    Raises FormatError if the file is missing, or a record lacks ``id`` or has a malformed
    ``center``/``radius`` pair.
    """
    path = Path(path)
    if not path.is_file():
        msg = f"{path}: fits file not found"
        raise FormatError(msg)
    out: dict[str, dict[str, Any]] = {}
    for n, rec in enumerate(read_jsonl(path, warn=log.warning), start=1):
        if "id" not in rec:
            msg = f"{path}: record {n}: missing 'id'"
            raise FormatError(msg)
        if "error" not in rec:
            try:
                c = np.asarray(rec["center"], dtype=np.float64)
                r = np.asarray(rec["radius"], dtype=np.float64)
            except (KeyError, TypeError, ValueError) as err:
                msg = f"{path}: record {rec['id']}: 'center' (N,3) and 'radius' (N) are required"
                raise FormatError(msg) from err
            if c.ndim != 2 or c.shape[1] != 3 or r.shape != (c.shape[0],) or c.shape[0] < 2:
                msg = (
                    f"{path}: record {rec['id']}: center must be (N,3) with N >= 2 and radius (N,)"
                )
                raise FormatError(msg)
        out[str(rec["id"])] = rec
    return out
