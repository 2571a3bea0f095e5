"""The lockout fails closed: a fuzz of broken states never reads as unlocked without a reset."""

from __future__ import annotations

import errno
import json
import os
import threading
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from safety_fakes import FakeRobot
from typer.testing import CliRunner

from flamectl.cli.main import app
from flamectl.config.schema import SafetyConfig
from flamectl.errors import LockoutError, SafetyError
from flamectl.io.events import EventLog
from flamectl.safety import lockout
from flamectl.safety.controller import TorchController
from flamectl.safety.lockout import LockoutStore, torch_id

runner = CliRunner()


def _write(d: Path, text: str, tid: str = "torch") -> None:
    d.mkdir(parents=True, exist_ok=True)
    (d / f"torch-{tid}.json").write_text(text)


def _write_bytes(d: Path, data: bytes, tid: str = "torch") -> None:
    d.mkdir(parents=True, exist_ok=True)
    (d / f"torch-{tid}.json").write_bytes(data)


def _dangling(d: Path, tid: str = "torch") -> None:
    d.mkdir(parents=True, exist_ok=True)
    (d / f"torch-{tid}.json").symlink_to(d / "gone.json")


def _fifo(d: Path, tid: str = "torch") -> None:
    d.mkdir(parents=True, exist_ok=True)
    os.mkfifo(d / f"torch-{tid}.json")


def _dir_is_a_file(d: Path, tid: str = "torch") -> None:
    d.parent.mkdir(parents=True, exist_ok=True)
    d.write_text("not a folder\n")  # the state dir cannot exist: nothing can ever be recorded


def _state(**kw: object) -> str:
    base: dict[str, object] = {"locked": False, "reason": None, "failed_ignitions": 0}
    base.update(kw)
    return json.dumps(base)


ATTACKS: dict[str, Callable[[Path, str], None]] = {
    "dangling symlink": _dangling,
    "fifo": _fifo,
    "unwritable state dir": _dir_is_a_file,
    "locked null": lambda d, t: _write(d, _state(locked=None), t),
    "locked 0": lambda d, t: _write(d, _state(locked=0), t),
    "locked missing": lambda d, t: _write(d, json.dumps({"failed_ignitions": 0}), t),
    "negative count": lambda d, t: _write(d, _state(failed_ignitions=-98), t),
    "huge count 1e400": lambda d, t: _write(d, '{"locked": false, "failed_ignitions": 1e400}', t),
    "huge int count": lambda d, t: _write(
        d, '{"locked": false, "failed_ignitions": 1' + "0" * 5000 + "}", t
    ),
    "string count": lambda d, t: _write(d, _state(failed_ignitions="0"), t),
    "not json": lambda d, t: _write(d, "{locked: false", t),
    "a list": lambda d, t: _write(d, "[false]", t),
    "null": lambda d, t: _write(d, "null", t),
    "empty file": lambda d, t: _write(d, "", t),
    "not utf-8": lambda d, t: _write_bytes(d, b"\xff\xfe\x00", t),
}


def _load_in_thread(store: LockoutStore) -> lockout.LockoutState:
    """``load()``, failing the test (not hanging it) if it blocks (a FIFO opened blocking)."""
    out: list[lockout.LockoutState] = []
    th = threading.Thread(target=lambda: out.append(store.load()), daemon=True)
    th.start()
    th.join(5.0)
    assert out, "LockoutStore.load() blocked"
    return out[0]


@pytest.mark.parametrize("attack", sorted(ATTACKS))
def test_broken_state_is_locked_until_reset(
    attack: str, state_dir_path: Path, robot: FakeRobot, events: EventLog
) -> None:
    ATTACKS[attack](state_dir_path, "torch")
    store = LockoutStore("torch")
    st = _load_in_thread(store)
    assert st.locked, attack
    assert st.reason and "\n" not in st.reason
    # the controller refuses to arm (so no gas can open) and names the way out
    with TorchController(robot, SafetyConfig(watchdog_timeout_s=2.0), events) as c:
        with pytest.raises(LockoutError, match="flamectl torch reset"):
            c.arm(robot.arm.T)
        assert not robot.ftorch.gas
    if attack == "unwritable state dir":
        with pytest.raises(SafetyError, match="lockout state"):
            store.reset(by="test")
        assert store.load().locked
        return
    store.reset(by="test")  # the only way out
    assert not store.load().locked


@pytest.mark.parametrize("attack", sorted(ATTACKS))
def test_torch_status_and_reset_never_crash(attack: str, state_dir_path: Path) -> None:
    ATTACKS[attack](state_dir_path, "sim")
    r = runner.invoke(app, ["torch", "status", "--json"])
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
    assert r.exit_code == 0 and json.loads(r.output)["locked"] is True
    r = runner.invoke(app, ["torch", "status"])
    assert r.exit_code == 0 and "LOCKED OUT" in r.output
    r = runner.invoke(app, ["torch", "reset", "--yes"])
    if attack == "unwritable state dir":  # a SafetyError: main() prints it as one line, exit 5
        assert isinstance(r.exception, SafetyError), r.exception
        assert "not a directory" in str(r.exception) or "cannot be created" in str(r.exception)
    else:
        assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
        assert r.exit_code == 0, r.output
        assert (
            json.loads(runner.invoke(app, ["torch", "status", "--json"]).output)["locked"] is False
        )


def test_missing_file_in_a_healthy_dir_is_unlocked(state_dir_path: Path) -> None:
    assert not LockoutStore("torch").load().locked
    assert state_dir_path.is_dir()


def test_unpersistable_failure_locks(
    state_dir_path: Path, robot: FakeRobot, events: EventLog, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A failed ignition that cannot be written locks the torch instead of granting retries."""
    safety = SafetyConfig(watchdog_timeout_s=2.0)

    def full_disk(path: Path, text: str) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(lockout, "atomic_write_text", full_disk)
    robot.world.ignites = False
    with TorchController(robot, safety, events) as c:
        c.arm(robot.arm.T)
        with pytest.raises(SafetyError):
            c.ignite()
        assert not robot.ftorch.gas
        with pytest.raises(LockoutError):
            c.arm(robot.arm.T)
    # a new controller of the same torch in this process: still locked
    with TorchController(robot, safety, events) as c2, pytest.raises(LockoutError):
        c2.arm(robot.arm.T)
    monkeypatch.undo()
    LockoutStore("torch").reset(by="test")
    assert not LockoutStore("torch").load().locked


def test_other_spellings_of_a_port_share_one_lockout(
    tmp_path: Path, state_dir_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    dev = tmp_path / "dev" / "ttyUSB0"
    dev.parent.mkdir()
    dev.write_text("")
    link = tmp_path / "by-id-usb-FTDI_1234-if00-port0"
    link.symlink_to(dev)
    LockoutStore(torch_id("tcu", str(dev))).lock("2 consecutive failed ignition trials")
    monkeypatch.chdir(tmp_path)
    for spelling in (
        str(link),
        "dev/ttyUSB0",
        "./dev//ttyUSB0",
        str(dev.parent / ".." / "dev" / "ttyUSB0"),
    ):
        assert torch_id("tcu", spelling) == torch_id("tcu", str(dev)), spelling
        assert LockoutStore(torch_id("tcu", spelling)).load().locked, spelling


def test_usb_serial_number_is_the_identity(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from serial.tools import list_ports
    from serial.tools.list_ports_common import ListPortInfo

    dev = tmp_path / "ttyUSB3"
    dev.write_text("")
    info = ListPortInfo(str(dev), skip_link_detection=True)
    info.vid, info.pid, info.serial_number = 0x0403, 0x6001, "A10K2XYZ"
    monkeypatch.setattr(list_ports, "comports", lambda: [info])
    assert torch_id("tcu", str(dev)) == "tcu-usb-0403-6001-A10K2XYZ"


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    data=st.dictionaries(
        st.sampled_from(["locked", "reason", "failed_ignitions", "since", "history"]),
        st.none()
        | st.booleans()
        | st.integers(-(10**6), 10**6)
        | st.floats()
        | st.text(max_size=5)
        | st.lists(st.integers(), max_size=2),
    )
)
def test_fuzzed_state_unlocked_only_when_well_formed(data: dict, state_dir_path: Path) -> None:
    _write(state_dir_path, json.dumps(data), "fuzz")
    st_ = LockoutStore("fuzz").load()
    well_formed = (
        data.get("locked") is False
        and isinstance(data.get("failed_ignitions", 0), int)
        and not isinstance(data.get("failed_ignitions", 0), bool)
        and 0 <= data.get("failed_ignitions", 0) <= 1000
        and all(data.get(k) is None or isinstance(data.get(k), str) for k in ("reason", "since"))
        and isinstance(data.get("history", []), list)
    )
    assert st_.locked is not well_formed
    assert 0 <= st_.failed_ignitions <= 1000


def test_cli_reset_of_unwritable_state_is_one_line(tmp_path: Path) -> None:
    import subprocess
    import sys

    state = tmp_path / "state"
    state.write_text("a file, not a folder\n")
    env = {**os.environ, "FLAMECTL_STATE_DIR": str(state)}
    for cmd in (["torch", "status"], ["torch", "reset", "--yes"]):
        r = subprocess.run(
            [sys.executable, "-m", "flamectl", *cmd],
            env=env,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert "Traceback" not in r.stderr + r.stdout
    assert r.returncode == 5 and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_status_prints_a_reason_with_markup_literally(state_dir_path: Path) -> None:
    LockoutStore("sim").lock("valve [/bold red] stuck [red]x")
    r = runner.invoke(app, ["torch", "status"])
    assert r.exit_code == 0, r.exception
    assert "valve [/bold red] stuck [red]x" in r.output
