"""Relay boards through pyserial against emulated boards on a pseudo-terminal."""

from __future__ import annotations

import os
import threading
from pathlib import Path
from types import SimpleNamespace

import pytest

from flamectl.errors import HardwareError
from flamectl.hardware.emulators.relay_board import (
    LcusBoardEmulator,
    NumatoBoardEmulator,
    emulate,
)
from flamectl.hardware.interfaces import Relay, Torch
from flamectl.hardware.real.relay import (
    LcusRelay,
    NumatoRelay,
    lcus_frame,
    numato_command,
    numato_index,
    open_relay,
    open_torch,
    parse_numato_read,
)

pytestmark = pytest.mark.timeout(30)


@pytest.fixture
def lcus():
    with LcusBoardEmulator(channels=2) as board:
        yield board


@pytest.fixture
def numato():
    with NumatoBoardEmulator(channels=4) as board:
        yield board


# -- pure protocol -------------------------------------------------------------------------------


def test_lcus_frames_are_the_documented_bytes() -> None:
    assert lcus_frame(1, True) == bytes.fromhex("A00101A2")
    assert lcus_frame(1, False) == bytes.fromhex("A00100A1")
    assert lcus_frame(2, True) == bytes.fromhex("A00201A3")
    assert lcus_frame(2, False) == bytes.fromhex("A00200A2")
    for ch in (1, 4, 200, 255):
        for on in (False, True):
            f = lcus_frame(ch, on)
            assert f[3] == sum(f[:3]) % 256
    with pytest.raises(ValueError, match="1..255"):
        lcus_frame(0, True)


def test_numato_commands_and_indices() -> None:
    assert numato_command("on", 1) == b"relay on 0\r"
    assert numato_command("off", 2) == b"relay off 1\r"
    assert numato_command("read", 1) == b"relay read 0\r"
    assert [numato_index(c) for c in (1, 10, 11, 16)] == ["0", "9", "A", "F"]
    assert parse_numato_read(b"relay read 0\r", b"relay read 0\n\ron\n\r>") is True
    assert parse_numato_read(b"relay read 0\r", b"relay read 0\n\roff\n\r>") is False
    with pytest.raises(ValueError, match="unexpected answer"):
        parse_numato_read(b"relay read 0\r", b"relay read 0\n\r>")


# -- LCUS through pyserial on a pty --------------------------------------------------------------


def test_lcus_exact_bytes_on_the_wire(lcus: LcusBoardEmulator) -> None:
    relay = open_relay("lcus", lcus.port, baud=9600, channels=2)
    assert isinstance(relay, LcusRelay)
    assert isinstance(relay, Relay)
    try:
        relay.set(1, True)
        relay.set(2, True)
        relay.set(1, False)
        rx = lcus.wait_rx(12)
        assert rx == bytes.fromhex("A00101A2A00201A3A00100A1")
        assert lcus.commands == [("on", 1), ("on", 2), ("off", 1)]
        assert lcus.states == [False, True]
        assert lcus.tx == b""  # the board never answers
        assert relay.get(1) is None  # ... so there is no read-back
        with pytest.raises(HardwareError, match="out of range"):
            relay.set(3, True)
    finally:
        relay.close()


def test_lcus_vanished_mid_session_is_reported_not_crashed(lcus: LcusBoardEmulator) -> None:
    relay = open_relay("lcus", lcus.port, channels=2)
    relay.set(1, True)
    lcus.wait_rx(4)
    lcus.vanish()
    with pytest.raises(HardwareError, match="vanished"):
        relay.set(1, False)
    relay.close()  # closing a vanished board does not raise


def test_lcus_vanished_by_unlinking_the_device_node(tmp_path: Path) -> None:
    with LcusBoardEmulator(link=tmp_path / "ttyUSB0") as board:
        relay = open_relay("lcus", board.port)
        relay.set(1, True)
        board.wait_rx(4)
        os.unlink(board.port)  # udev removed the node; the pty itself is still there
        with pytest.raises(HardwareError, match=r"vanished \(device node gone"):
            relay.set(1, False)
        relay.close()


# -- Numato through pyserial on a pty ------------------------------------------------------------


def test_numato_exact_bytes_and_read_back(numato: NumatoBoardEmulator) -> None:
    relay = open_relay("numato", numato.port, channels=4)
    assert isinstance(relay, NumatoRelay)
    try:
        assert numato.commands == [("ver", None)]  # probed at open
        numato.clear()
        relay.set(1, True)
        assert numato.rx == b"relay on 0\r"
        assert relay.get(1) is True
        assert relay.get(2) is False
        relay.set(1, False)
        assert relay.get(1) is False
        assert numato.rx == (b"relay on 0\rrelay read 0\rrelay read 1\rrelay off 0\rrelay read 0\r")
        assert numato.commands == [("on", 1), ("read", 1), ("read", 2), ("off", 1), ("read", 1)]
        assert numato.tx.startswith(b"relay on 0\n\r>relay read 0\n\ron\n\r>")
        relay.set(4, True)
        assert numato.rx.endswith(b"relay on 3\r")
        assert numato.state(4)
    finally:
        relay.close()


def test_numato_vanished_mid_session(numato: NumatoBoardEmulator) -> None:
    relay = open_relay("numato", numato.port, channels=4)
    relay.set(1, True)
    numato.vanish()
    with pytest.raises(HardwareError, match="vanished"):
        relay.get(1)
    with pytest.raises(HardwareError, match="vanished"):
        relay.set(1, False)
    relay.close()


def test_numato_silent_port_fails_at_open(lcus: LcusBoardEmulator) -> None:
    # an LCUS board (never answers) configured as Numato: the probe times out with one line
    with pytest.raises(HardwareError, match="did not answer"):
        open_relay("numato", lcus.port, timeout_s=0.2)


def test_missing_port_is_one_clear_line() -> None:
    with pytest.raises(HardwareError, match=r"^serial port /dev/ttyUSB_nope not found"):
        open_relay("lcus", "/dev/ttyUSB_nope")


def test_port_held_by_another_process_is_reported(lcus: LcusBoardEmulator) -> None:
    first = open_relay("lcus", lcus.port)
    try:
        with pytest.raises(HardwareError, match="in use"):
            open_relay("lcus", lcus.port)
    finally:
        first.close()


# -- the torch on a relay ------------------------------------------------------------------------


def _torch_section(port: str, protocol: str) -> SimpleNamespace:
    return SimpleNamespace(
        protocol=protocol,
        port=port,
        baud=9600,
        relay_channels=2,
        serial_timeout_s=0.5,
        gas_channel=1,
        igniter_channel=2,
    )


@pytest.mark.parametrize("protocol", ["lcus", "numato"])
def test_relay_torch_switches_gas_and_igniter(protocol: str) -> None:
    with emulate(protocol, channels=2) as board:  # type: ignore[arg-type]
        torch = open_torch(_torch_section(board.port, protocol), None)
        assert isinstance(torch, Torch)
        assert torch.hardware_watchdog is False
        assert torch.flame_sensor() is None
        torch.heartbeat()  # no-op
        assert not torch.gas_is_open()
        torch.set_igniter(True)
        torch.open_gas()
        assert torch.gas_is_open()
        if protocol == "lcus":
            board.wait_rx(4 * 4)
        assert board.states == [True, True]
        torch.close_gas()
        torch.close_gas()  # idempotent
        assert not torch.gas_is_open()
        torch.close()
        torch.close()
        if protocol == "lcus":
            board.wait_rx(8 * 4)
            # open: gas off, igniter off; igniter on, gas on; gas off x2; close: gas off, igniter off
            expected = [(1, False), (2, False), (2, True), (1, True), (1, False), (1, False)]
            expected += [(1, False), (2, False)]
            assert board.rx == b"".join(lcus_frame(c, on) for c, on in expected)
        assert board.states == [False, False]


def test_relay_torch_gas_unknown_after_failed_close_counts_as_open() -> None:
    with LcusBoardEmulator() as board:
        torch = open_torch(_torch_section(board.port, "lcus"), None)
        torch.open_gas()
        board.vanish()
        with pytest.raises(HardwareError, match="vanished"):
            torch.close_gas()
        assert torch.gas_is_open()  # unknown: assume the worst
        with pytest.raises(HardwareError):
            torch.close()


def test_relay_torch_close_gas_from_another_thread() -> None:
    with NumatoBoardEmulator(channels=2) as board:
        torch = open_torch(_torch_section(board.port, "numato"), None)
        torch.open_gas()
        errors: list[BaseException] = []

        def closer() -> None:
            try:
                for _ in range(20):
                    torch.close_gas()
            except BaseException as err:
                errors.append(err)

        threads = [threading.Thread(target=closer) for _ in range(3)]
        for t in threads:
            t.start()
        for _ in range(10):
            torch.gas_is_open()
        for t in threads:
            t.join()
        assert not errors
        assert not board.state(1)
        assert not board.errors  # no interleaved (garbled) commands
        torch.close()
