"""The mission-side end of :mod:`flamectl.hardware.real.z1_worker`: every binding call with a
real timeout.

A call that does not answer within its timeout is ended the only way a GIL-holding native call
can be ended: the worker process is killed (SIGKILL) and a :class:`HardwareError` raised, so the
caller's exception path (the torch controller closes the gas on any exception) runs on time.
After that the link is dead and every further call fails at once with the same reason.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import select
import subprocess
import sys
import time
from typing import Any

from flamectl.errors import HardwareError
from flamectl.hardware.real.z1_worker import (
    _HEADER,
    MAX_MESSAGE_BYTES,
    PARENT_PID_ENV,
    write_message,
)

WORKER_MODULE = "flamectl.hardware.real.z1_worker"
START_TIMEOUT_S = 20.0  # interpreter + numpy start-up on a loaded machine; not a z1_ctrl wait


class Z1Link:
    """A worker process hosting the binding; :meth:`call` sends one op and waits for its answer."""

    def __init__(self, python: str | None = None) -> None:
        self._dead: str | None = None
        root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(__file__))))
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        env[PARENT_PID_ENV] = str(os.getpid())
        try:
            self.proc = subprocess.Popen(
                [python or sys.executable, "-m", WORKER_MODULE],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                env=env,
                close_fds=True,
            )
        except OSError as err:
            msg = f"Z1: cannot start the binding's worker process: {err}"
            raise HardwareError(msg) from err
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self._in = self.proc.stdin
        self._fd = self.proc.stdout.fileno()

    @property
    def alive(self) -> bool:
        return self._dead is None and self.proc.poll() is None

    def call(self, what: str, op: str, *args: Any, timeout_s: float) -> Any:
        """Run ``op(*args)`` in the worker; HardwareError if it fails, dies or overruns."""
        if self._dead is not None:
            msg = f"Z1: {what} not sent: {self._dead}"
            raise HardwareError(msg)
        try:
            write_message(self._in, (op, args))
        except (BrokenPipeError, OSError) as err:
            self._bury(f"the binding's worker process is gone ({self._exit_text()})")
            msg = f"Z1: {what} failed: {self._dead}"
            raise HardwareError(msg) from err
        deadline = time.monotonic() + timeout_s
        try:
            head = self._read_exact(_HEADER.size, deadline)
            (n,) = _HEADER.unpack(head)
            if n > MAX_MESSAGE_BYTES:
                self._bury(f"the worker sent a {n}-byte answer")
                msg = f"Z1: {what} failed: {self._dead}"
                raise HardwareError(msg)
            answer = _loads(self._read_exact(n, deadline))
        except TimeoutError:
            self.kill()
            self._dead = (
                f"{what} did not return within {timeout_s:g} s; the binding's worker was killed"
            )
            msg = f"Z1: {self._dead} (is z1_ctrl running and the arm powered?)"
            raise HardwareError(msg) from None
        except EOFError:
            self._bury(f"the binding's worker process died ({self._exit_text()})")
            msg = f"Z1: {what} failed: {self._dead}"
            raise HardwareError(msg) from None
        if answer[0] == "ok":
            return answer[1]
        _, kind, text = answer
        msg = f"Z1: {what} failed: {kind}: {text}"
        raise HardwareError(msg)

    def _read_exact(self, n: int, deadline: float) -> bytes:
        buf = b""
        while len(buf) < n:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError
            ready, _, _ = select.select([self._fd], [], [], left)
            if not ready:
                raise TimeoutError
            chunk = os.read(self._fd, n - len(buf))
            if not chunk:
                raise EOFError
            buf += chunk
        return buf

    def _exit_text(self) -> str:
        try:
            rc = self.proc.wait(timeout=1.0)
        except subprocess.TimeoutExpired:
            return "still running"
        return f"exit code {rc}"

    def _bury(self, reason: str) -> None:
        self.kill()
        self._dead = reason

    def kill(self) -> None:
        """End the worker now (SIGKILL: a GIL-holding call cannot be interrupted otherwise)."""
        if self.proc.poll() is None:
            self.proc.kill()
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=5.0)
        for f in (self._in, self.proc.stdout):
            try:
                if f is not None:
                    f.close()
            except OSError:
                pass
        if self._dead is None:
            self._dead = "the binding's worker process was stopped"

    def close(self, timeout_s: float = 2.0) -> None:
        """Let the worker end by itself (end of its input), else kill it."""
        if self.proc.poll() is None and self._dead is None:
            try:
                self._in.close()
                self.proc.wait(timeout=timeout_s)
            except (OSError, subprocess.TimeoutExpired):
                pass
        self.kill()


def _loads(data: bytes) -> Any:
    return pickle.loads(data)  # our own child process, over our own pipe
