"""Crash-safe writes: whole files by temp-file + rename, JSONL by fsync'd appends.

A crash or Ctrl-C at any moment leaves either the old file or the new one (never a half-written
file), and every JSONL line that was appended before it.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

from flamectl.errors import FormatError


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write(path: Path, write: Callable[[IO[bytes]], None]) -> None:
    """Write ``path`` atomically: ``write`` fills a temp file beside it, which then replaces it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


def fsync_dir(path: Path) -> None:
    """Make a rename in folder ``path`` durable (best effort: not every filesystem allows it)."""
    _fsync_dir(Path(path))


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write bytes to ``path`` atomically."""
    atomic_write(path, lambda fh: fh.write(data))


def atomic_write_text(path: Path, text: str) -> None:
    """Write UTF-8 text to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def to_jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays (recursively) to plain Python for ``json.dumps``."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        v = float(obj)
        return v if np.isfinite(v) else None
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


class JsonlAppender:
    """Append-only JSONL file: each ``append`` writes one whole line and fsyncs it.

    If the file ends in a partial line (a crash mid-write), a newline is added first, so the
    partial line stays an isolated bad line (readers skip it) and new records stay readable.
    """

    def __init__(self, path: Path, *, fsync: bool = True) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fsync = fsync
        self._fh = open(self.path, "ab")  # noqa: SIM115 - closed in close()
        if self._fh.tell() > 0:
            with open(self.path, "rb") as rf:
                rf.seek(-1, os.SEEK_END)
                if rf.read(1) != b"\n":
                    self._fh.write(b"\n")

    def append(self, record: dict[str, Any]) -> None:
        line = json.dumps(to_jsonable(record), separators=(", ", ": ")) + "\n"
        self._fh.write(line.encode("utf-8"))
        self._fh.flush()
        if self._fsync:
            os.fsync(self._fh.fileno())

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self) -> JsonlAppender:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


MAX_LINE_BYTES = 4 * 1024 * 1024  # a frame/fit/event line is a few kB; a longer one is not ours


class LineTooLong(FormatError, ValueError):
    """A JSONL line longer than :data:`MAX_LINE_BYTES` (the file is not a flamectl record file)."""


def read_jsonl(
    path: Path, warn: Callable[[str], None] | None = None, max_line: int = MAX_LINE_BYTES
) -> list[dict[str, Any]]:
    """Read a JSONL file; lines that do not parse (e.g. a truncated last line) are skipped.

    ``warn`` is called with one message per skipped line, naming file and line number. Lines are
    read bounded: one longer than ``max_line`` bytes raises :class:`LineTooLong` (one line naming
    file and line number) after reading at most ``max_line`` bytes of it.
    """
    out: list[dict[str, Any]] = []
    with open(path, "rb") as fh:
        n = 0
        while raw := fh.readline(max_line + 1):
            n += 1
            if len(raw) > max_line:
                msg = f"{path}:{n}: line longer than {max_line // 1024} kB: not a flamectl record"
                raise LineTooLong(msg)
            s = raw.decode("utf-8", errors="replace").strip()
            if not s:
                continue
            try:
                rec = json.loads(s)
            except (json.JSONDecodeError, RecursionError):
                if warn:
                    warn(f"{path}:{n}: skipped an unreadable line (truncated by a crash?)")
                continue
            if not isinstance(rec, dict):
                if warn:
                    warn(f"{path}:{n}: skipped a line that is not a JSON object")
                continue
            out.append(rec)
    return out
