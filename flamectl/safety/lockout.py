"""The persisted lockout state of a torch (manual reset only: ``flamectl torch reset``).

The state file lives in the state dir: ``$FLAMECTL_STATE_DIR``, else the per-user state dir of
``platformdirs`` (Linux: ``$XDG_STATE_HOME/flamectl``, else ``~/.local/state/flamectl``); one file per torch, ``torch-<id>.json``, written atomically::

    {"locked": true, "reason": "2 consecutive failed ignition trials",
     "failed_ignitions": 2, "since": "2026-12-14T10:00:00+00:00", "history": [...]}

The consecutive-failure counter is persisted too, so restarting the program does not grant extra
ignition attempts.

The lockout **fails closed**. :meth:`LockoutStore.load` (what the controller checks before it
arms and before every ignition) reports *locked*, with a one-line reason, whenever it cannot
prove the torch is unlocked *and* that a failure could be recorded:

- the state dir cannot be created or written (probed with a real write each time);
- the state file is not a regular file (a dangling or any other symlink, a FIFO — never
  opened blocking —, a directory, a device), cannot be read, is over 1 MB, is not UTF-8 JSON;
- a field is malformed: ``locked`` not exactly ``true``/``false`` (``null``, ``0``, missing),
  ``failed_ignitions`` not an integer in 0..1000 (negative, ``1e400``, a string), ``reason``/
  ``since`` not strings, ``history`` not a list.

A missing file is the normal "never locked" case only when the state dir itself is healthy.
:meth:`LockoutStore.reset` (``flamectl torch reset``) is the only way out: it replaces whatever
is there with a fresh, unlocked state. If a failure cannot be persisted, the store stays locked
in this process and raises (``record_failure`` persists or locks).

The torch id (:func:`torch_id`) is the device's identity, not the spelling of its port: the USB
serial number where pyserial knows the device, else the resolved path (``/dev/serial/by-id/...``
and ``/dev/ttyUSB0`` are the same torch).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import os
import re
import stat
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import platformdirs

from flamectl.errors import SafetyError
from flamectl.io.atomic import atomic_write_text

ENV_STATE_DIR = "FLAMECTL_STATE_DIR"
_HISTORY = 20
_MAX_STATE_BYTES = 1024 * 1024
_MAX_FAILED = 1000  # far above any max_failed_ignitions; larger is corruption, not a count

# paths whose failure this process could not persist: locked until reset, whatever the file says
_unpersisted: dict[Path, str] = {}


def state_dir() -> Path:
    """Where flamectl keeps state that outlives a run (the torch lockout): per user, not per cwd."""
    env = os.environ.get(ENV_STATE_DIR)
    if env:
        return Path(env).expanduser()
    return platformdirs.user_state_path("flamectl", appauthor=False)


def _usb_serial(device: str) -> str | None:
    """``usb-<vid>-<pid>-<serial>`` of a serial device pyserial lists with a serial number."""
    try:
        from serial.tools import list_ports
    except ImportError:  # pragma: no cover - pyserial is a dependency
        return None
    try:
        ports = list_ports.comports()
    except Exception:  # enumeration is best effort (sysfs may be absent in a container)
        return None
    for p in ports:
        if not p.serial_number:
            continue
        if os.path.realpath(p.device) == device:
            vid = f"{p.vid:04x}" if p.vid is not None else "x"
            pid = f"{p.pid:04x}" if p.pid is not None else "x"
            return f"usb-{vid}-{pid}-{p.serial_number}"
    return None


def torch_id(backend: str, port: str | None = None) -> str:
    """A file-name-safe id of one physical torch: ``sim``, ``relay-dev-ttyUSB0``, ``tcu-usb-...``.

    The port is resolved (symlinks, ``..``, relative spelling) and, where pyserial lists the
    device with a USB serial number, identified by that number — so two spellings of one device
    share one lockout.
    """
    if not port:
        raw = backend
    else:
        device = os.path.realpath(os.path.expanduser(port))
        raw = f"{backend}-{_usb_serial(device) or device}"
    return re.sub(r"[^A-Za-z0-9_.]+", "-", raw).strip("-") or "torch"


def _now_iso() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


@dataclass
class LockoutState:
    locked: bool = False
    reason: str | None = None
    failed_ignitions: int = 0
    since: str | None = None
    history: list[dict[str, Any]] = field(default_factory=list)


class _Malformed(Exception):
    """The state file exists but cannot be trusted; the message is the one-line reason."""


def _parse(data: object) -> LockoutState:
    if not isinstance(data, dict):
        raise _Malformed("not a JSON object")
    locked = data.get("locked")
    if not isinstance(locked, bool):
        raise _Malformed(f"'locked' is {_brief(locked)}, not true/false")
    n = data.get("failed_ignitions", 0)
    if not isinstance(n, int) or isinstance(n, bool) or not 0 <= n <= _MAX_FAILED:
        raise _Malformed(f"'failed_ignitions' is {_brief(n)}, not an integer 0..{_MAX_FAILED}")
    reason, since = data.get("reason"), data.get("since")
    for key, v in (("reason", reason), ("since", since)):
        if v is not None and not isinstance(v, str):
            raise _Malformed(f"'{key}' is {_brief(v)}, not a string")
    history = data.get("history", [])
    if not isinstance(history, list):
        raise _Malformed(f"'history' is {_brief(history)}, not a list")
    return LockoutState(
        locked=locked,
        reason=reason,
        failed_ignitions=n,
        since=since,
        history=[h for h in history if isinstance(h, dict)][-_HISTORY:],
    )


def _brief(v: object) -> str:
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    s = json.dumps(v) if isinstance(v, str | int | float | bool | type(None)) else type(v).__name__
    return s if len(s) <= 30 else s[:27] + "..."


class LockoutStore:
    """Read/write one torch's lockout state file (fail closed: see the module docstring)."""

    def __init__(self, torch: str = "torch", directory: Path | None = None) -> None:
        self.torch = torch
        self.directory = Path(directory) if directory is not None else state_dir()
        self.path = self.directory / f"torch-{torch}.json"

    def _locked(self, why: str) -> LockoutState:
        return LockoutState(locked=True, reason=why)

    def _dir_problem(self) -> str | None:
        """Why the state dir cannot hold a lockout (``None``: it is healthy and writable)."""
        d = self.directory
        try:
            d.mkdir(parents=True, exist_ok=True, mode=0o700)
        except OSError as err:
            return f"the lockout state dir {d} cannot be created ({err.strerror or err})"
        if not d.is_dir():
            return f"the lockout state dir {d} is not a directory"
        try:  # a real write: os.access cannot see a full disk, a read-only mount or root's view
            fd, probe = tempfile.mkstemp(prefix=".probe-", dir=d)
            try:
                os.write(fd, b"ok")
            finally:
                os.close(fd)
                os.unlink(probe)
        except OSError as err:
            return f"the lockout state dir {d} is not writable ({err.strerror or err})"
        return None

    def _read(self) -> LockoutState | None:
        """The file's state; ``None`` if there is no file; locked if it cannot be trusted."""
        try:
            st = os.lstat(self.path)
        except FileNotFoundError:
            return None
        except OSError as err:
            return self._locked(f"lockout state {self.path} cannot be checked ({err.strerror})")
        if stat.S_ISLNK(st.st_mode):
            target = os.readlink(self.path)
            dangling = "" if os.path.exists(self.path) else "dangling "
            return self._locked(f"lockout state {self.path} is a {dangling}symlink (to {target})")
        if not stat.S_ISREG(st.st_mode):
            return self._locked(f"lockout state {self.path} is not a regular file")
        flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
        try:  # non-blocking and re-checked on the open file: it may be swapped for a FIFO
            fd = os.open(self.path, flags)
            try:
                if not stat.S_ISREG(os.fstat(fd).st_mode):
                    return self._locked(f"lockout state {self.path} is not a regular file")
                raw = os.read(fd, _MAX_STATE_BYTES + 1)
            finally:
                os.close(fd)
        except OSError as err:
            return self._locked(f"lockout state {self.path} is unreadable ({err.strerror})")
        if len(raw) > _MAX_STATE_BYTES:
            return self._locked(f"lockout state {self.path} is over 1 MB")
        try:
            return _parse(json.loads(raw.decode("utf-8")))
        except (ValueError, RecursionError) as err:  # JSON, UTF-8, int digits limit
            first = str(err).splitlines()[0][:60] if str(err) else type(err).__name__
            return self._locked(f"lockout state {self.path} is not valid JSON ({first})")
        except _Malformed as err:
            return self._locked(f"lockout state {self.path} is malformed: {err}")

    def load(self) -> LockoutState:
        """The state, failing closed: locked unless the file (or its healthy absence) says not.

        Also checks that the state dir is writable, so a failed ignition could be recorded:
        call this before any gas opens.
        """
        if self.path in _unpersisted:
            return self._locked(_unpersisted[self.path])
        problem = self._dir_problem()
        st = self._read()
        if problem is not None:
            return self._locked(problem) if st is None or not st.locked else st
        return st if st is not None else LockoutState()

    def save(self, state: LockoutState) -> None:
        data = {
            "locked": state.locked,
            "reason": state.reason,
            "failed_ignitions": state.failed_ignitions,
            "since": state.since,
            "history": state.history[-_HISTORY:],
        }
        try:
            atomic_write_text(self.path, json.dumps(data, indent=1) + "\n")
        except OSError as err:
            why = self._dir_problem() or f"{err.strerror or err}"
            msg = f"cannot write the torch lockout state {self.path}: {why}"
            raise SafetyError(msg) from err

    def record_failure(self) -> int:
        """Count one failed ignition trial; returns the consecutive count.

        Persists or locks: if the count cannot be written, the torch is locked (on disk if that
        still works, else in this process) and SafetyError is raised.
        """
        st = self.load()
        st.failed_ignitions = min(st.failed_ignitions + 1, _MAX_FAILED)
        try:
            self.save(st)
        except SafetyError as err:
            why = f"a failed ignition could not be recorded ({err})"
            _unpersisted[self.path] = why
            # if this fails too, the in-process lock above holds; the next run probes the dir
            with contextlib.suppress(SafetyError):
                self.lock(why)
            raise
        return st.failed_ignitions

    def record_success(self) -> None:
        st = self.load()
        if st.failed_ignitions:
            st.failed_ignitions = 0
            self.save(st)

    def lock(self, reason: str) -> None:
        st = self.load()
        st.locked, st.reason, st.since = True, reason, _now_iso()
        st.history.append({"event": "lockout", "reason": reason, "at": st.since})
        self.save(st)

    def reset(self, by: str | None = None) -> LockoutState:
        """Clear the lockout and the failure counter (the manual reset); returns the old state.

        Whatever is at the state path (a corrupt file, a symlink, a FIFO) is replaced by a fresh
        unlocked state; SafetyError if that cannot be written.
        """
        old = self.load()
        new = LockoutState(history=[*old.history, {"event": "reset", "by": by, "at": _now_iso()}])
        if old.locked and old.reason:
            new.history[-1]["cleared"] = old.reason
        self.save(new)
        _unpersisted.pop(self.path, None)
        return old
