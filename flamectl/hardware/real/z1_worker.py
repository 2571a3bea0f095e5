"""The process that hosts Unitree's ``unitree_arm_interface`` binding (run as ``python -m``).

Why a process of its own: the pybind11 binding never releases the GIL, and ``setFsm``,
``startTrack``, ``MoveJ``, ``MoveL`` and ``backToStart`` spin on ``usleep`` until z1_ctrl reports
the state they asked for (z1_sdk ``src/control/unitreeArm.cpp``, ``examples_py/
arm_python_interface.cpp``: no ``py::call_guard<py::gil_scoped_release>``). If z1_ctrl dies
mid-call, the call never returns and every thread of its process stops, a safety watchdog
included. Here it can only stall this worker, which the mission process kills on a timeout
(:mod:`flamectl.hardware.real.z1_link`).

Protocol: length-prefixed pickles on the worker's stdin / a private duplicate of its stdout
(fd 1 itself is pointed at stderr, so the SDK's ``std::cout`` prints cannot corrupt the stream).
A request is ``(op, args)``; the answer ``("ok", value)`` or ``("err", type name, message)``.
FSM states cross the pipe **by name** (the binding's stub numbers them unlike the C++ enum).
Standard library and numpy only: nothing of flamectl beyond this module is imported here.
"""

from __future__ import annotations

import ctypes
import importlib
import os
import pickle
import signal
import struct
import sys
import time
from typing import IO, Any

import numpy as np

BINDING = "unitree_arm_interface"
_HEADER = struct.Struct(">I")
MAX_MESSAGE_BYTES = 16 * 1024 * 1024
PARENT_PID_ENV = "FLAMECTL_Z1_PARENT_PID"
PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def write_message(stream: IO[bytes], obj: Any) -> None:
    """One length-prefixed pickle, flushed."""
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_HEADER.pack(len(data)) + data)
    stream.flush()


def read_message(stream: IO[bytes]) -> Any | None:
    """The next message, or None at end of stream (the other side is gone)."""
    head = stream.read(_HEADER.size)
    if len(head) < _HEADER.size:
        return None
    (n,) = _HEADER.unpack(head)
    if n > MAX_MESSAGE_BYTES:
        msg = f"message of {n} bytes exceeds the limit"
        raise ValueError(msg)
    data = stream.read(n)
    if len(data) < n:
        return None
    return pickle.loads(data)  # our own child process, over our own pipe


def state_name(state: Any) -> str:
    """An FSM state's enum name; C++ states the binding does not export become ``#<int>``."""
    name = getattr(state, "name", None)
    if isinstance(name, str) and name and name != "???":
        return name
    try:
        return f"#{int(state)}"
    except (TypeError, ValueError):
        return str(state)


class Host:
    """The binding and its ``ArmInterface``; one method per request op."""

    def __init__(self) -> None:
        self.mod: Any = None
        self.arm: Any = None

    def op_import(self, sdk_lib_dir: str | None) -> list[str]:
        if sdk_lib_dir and sdk_lib_dir not in sys.path:
            sys.path.insert(0, sdk_lib_dir)
        self.mod = importlib.import_module(BINDING)
        return [n for n in dir(self.mod.ArmFSMState) if n.isupper()]

    def op_create(self, has_gripper: bool) -> None:
        self.arm = self.mod.ArmInterface(bool(has_gripper))

    def _fsm(self, name: str) -> Any:
        return getattr(self.mod.ArmFSMState, name)

    def op_loopOn(self) -> None:
        self.arm.loopOn()

    def op_loopOff(self) -> None:
        self.arm.loopOff()

    def op_setWait(self, flag: bool) -> None:
        self.arm.setWait(bool(flag))

    def op_setFsm(self, name: str) -> Any:
        return self.arm.setFsm(self._fsm(name))

    def op_startTrack(self, name: str) -> None:
        self.arm.startTrack(self._fsm(name))

    def op_setArmCmd(self, q: Any, qd: Any) -> None:
        self.arm.setArmCmd(np.asarray(q, np.float64), np.asarray(qd, np.float64), np.zeros(6))

    def op_MoveJ(self, posture: Any, speed: float) -> Any:
        return self.arm.MoveJ(np.asarray(posture, np.float64), float(speed))

    def op_MoveL(self, posture: Any, speed: float) -> Any:
        return self.arm.MoveL(np.asarray(posture, np.float64), float(speed))

    def op_backToStart(self) -> None:
        self.arm.backToStart()

    def op_state(self) -> tuple[Any, Any, str]:
        """(q rad, qd rad/s, FSM state name) as z1_ctrl last reported them."""
        q = np.asarray(self.arm.lowstate.getQ(), np.float64).reshape(-1)[:6].copy()
        qd = np.asarray(self.arm.lowstate.getQd(), np.float64).reshape(-1)[:6].copy()
        return q, qd, state_name(self.arm.getCurrentState())

    def op_dt(self) -> float:
        return float(getattr(self.arm._ctrlComp, "dt", 0.002) or 0.002)

    def op_limits(self) -> tuple[Any, Any] | None:
        """The controller model's joint limits, or None if this binding does not expose them."""
        try:
            model = self.arm._ctrlComp.armModel
            lo = np.asarray(model.getJointQMin(), np.float64).reshape(-1)[:6].copy()
            hi = np.asarray(model.getJointQMax(), np.float64).reshape(-1)[:6].copy()
        except AttributeError:
            return None
        return lo, hi

    def op_model_fk(self, qs: list[Any]) -> list[Any] | None:
        """z1_ctrl's own ``armModel.forwardKinematics(q, 6)`` for each q, or None if absent."""
        try:
            fk = self.arm._ctrlComp.armModel.forwardKinematics
        except AttributeError:
            return None
        return [np.asarray(fk(np.asarray(q, np.float64), 6), np.float64).copy() for q in qs]

    def op_track(self, q0: Any, q1: Any, duration_s: float, dt_s: float) -> int:
        """Stream a quintic joint profile q0 → q1 over ``duration_s`` through ``setArmCmd`` at
        the SDK's period ``dt_s`` (real-time work stays here, next to the binding)."""
        a, b = np.asarray(q0, np.float64), np.asarray(q1, np.float64)
        t0 = time.monotonic()
        n = 0
        while True:
            tau = 1.0 if duration_s <= 0 else min(1.0, (time.monotonic() - t0) / duration_s)
            s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
            ds = 30.0 * tau * tau * (1.0 - tau) ** 2 / duration_s if duration_s > 0 else 0.0
            self.op_setArmCmd(a + s * (b - a), ds * (b - a))
            n += 1
            if tau >= 1.0:
                return n
            time.sleep(dt_s)


def serve(host: Host, inp: IO[bytes], out: IO[bytes]) -> None:
    """Answer requests until the stream ends."""
    while True:
        req = read_message(inp)
        if req is None:
            return
        op, args = req
        fn = getattr(host, f"op_{op}", None)
        if fn is None:
            write_message(out, ("err", "ValueError", f"unknown op {op!r}"))
            continue
        try:
            value = fn(*args)
        except BaseException as err:  # every failure goes back as an answer
            write_message(out, ("err", type(err).__name__, str(err)))
            continue
        write_message(out, ("ok", value))


def _die_with_parent(parent_pid: int) -> None:
    """SIGKILL this worker when the mission process dies (Linux ``PR_SET_PDEATHSIG``): a worker
    stuck in a binding call cannot notice the end of its input, and must not outlive the mission
    holding z1_ctrl's UDP port. Ctrl-C is the mission's to handle (it still homes the arm)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the end of stdin still ends an idle worker
        return
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)


def main() -> None:
    parent = int(os.environ.get(PARENT_PID_ENV, os.getppid()))
    _die_with_parent(parent)
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # the SDK prints with std::cout: keep it out of the protocol stream
    serve(Host(), sys.stdin.buffer, out)


if __name__ == "__main__":
    main()
