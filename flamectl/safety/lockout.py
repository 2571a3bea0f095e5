"""The persisted lockout state of a torch (manual reset only: ``flamectl torch reset``).

The state file lives in the state dir: ``$FLAMECTL_STATE_DIR``, else ``$XDG_STATE_HOME/flamectl``,
else ``~/.local/state/flamectl``; one file per torch, ``torch-<id>.json``, written atomically::

    {"locked": true, "reason": "2 consecutive failed ignition trials",
     "failed_ignitions": 2, "since": "2026-12-14T10:00:00+00:00", "history": [...]}

The consecutive-failure counter is persisted too, so restarting the program does not grant extra
ignition attempts. A corrupt or unreadable state file counts as *locked* (fail safe).
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flamectl.errors import SafetyError
from flamectl.io.atomic import atomic_write_text

ENV_STATE_DIR = "FLAMECTL_STATE_DIR"
_HISTORY = 20


def state_dir() -> Path:
    """Where flamectl keeps state that outlives a run (the torch lockout)."""
    env = os.environ.get(ENV_STATE_DIR)
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_STATE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".local" / "state"
    return base / "flamectl"


def torch_id(backend: str, port: str | None = None) -> str:
    """A file-name-safe id of one physical torch: ``sim``, ``relay-dev-ttyUSB0``, ``tcu-tmp-x``."""
    raw = backend if not port else f"{backend}-{port}"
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


class LockoutStore:
    """Read/write one torch's lockout state file."""

    def __init__(self, torch: str = "torch", directory: Path | None = None) -> None:
        self.torch = torch
        self.directory = Path(directory) if directory is not None else state_dir()
        self.path = self.directory / f"torch-{torch}.json"

    def load(self) -> LockoutState:
        """The state; a missing file is 'not locked', an unreadable one is 'locked' (fail safe)."""
        if not self.path.exists():
            return LockoutState()
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
            if not isinstance(data, dict):
                raise ValueError("not a JSON object")
            return LockoutState(
                locked=bool(data.get("locked", True)),
                reason=data.get("reason"),
                failed_ignitions=int(data.get("failed_ignitions", 0)),
                since=data.get("since"),
                history=list(data.get("history", []))[-_HISTORY:],
            )
        except (OSError, ValueError, TypeError) as err:
            return LockoutState(
                locked=True, reason=f"lockout state file {self.path} is unreadable ({err})"
            )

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
            msg = f"cannot write the torch lockout state {self.path}: {err}"
            raise SafetyError(msg) from err

    def record_failure(self) -> int:
        """Count one failed ignition trial; returns the consecutive count."""
        st = self.load()
        st.failed_ignitions += 1
        self.save(st)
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
        """Clear the lockout and the failure counter (the manual reset); returns the old state."""
        old = self.load()
        new = LockoutState(history=[*old.history, {"event": "reset", "by": by, "at": _now_iso()}])
        if old.locked and old.reason:
            new.history[-1]["cleared"] = old.reason
        self.save(new)
        return old
