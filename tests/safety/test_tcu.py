"""The flamectl-tcu protocol: unit logic, the pty emulator, the host backend, the dead-man timer."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flamectl.errors import HardwareError
from flamectl.hardware.emulators.tcu import TcuEmulator
from flamectl.hardware.real.tcu import TcuTorch, open_torch
from flamectl.io.tcu_protocol import ProtocolError, TcuUnit, crc16, decode, encode

REPO = Path(__file__).resolve().parents[2]


class _Host:
    """Numbers the commands like the host backend does."""

    def __init__(self, unit: TcuUnit) -> None:
        self.unit = unit
        self.seq = 0

    def __call__(self, body: str, now: float) -> str:
        if body.startswith("HELLO"):
            seq = 0
        else:
            self.seq += 1
            seq = self.seq
        answer = decode(self.unit.feed(encode(f"{seq} {body}"), now))
        head, _, rest = answer.partition(" ")
        assert head == str(seq)
        return rest


def test_framing_roundtrip() -> None:
    assert encode("1 HB") == b"1 HB*" + f"{crc16(b'1 HB'):04X}".encode() + b"\n"
    assert crc16(b"123456789") == 0x29B1  # CRC-16/CCITT-FALSE check value
    assert decode(encode("STATUS")) == "STATUS"
    assert decode(encode("STATUS").replace(b"\n", b"\r\n")) == "STATUS"
    for bad in (
        b"STATUS\n",
        b"STATUS*0000\n",
        b"STATUS*ZZZZ\n",
        b"ST\x01ATUS*" + b"%04X\n" % crc16(b"ST\x01ATUS"),
        b"X" * 80 + b"*0000\n",
    ):
        with pytest.raises(ProtocolError):
            decode(bad)


def test_unit_dead_man_timer() -> None:
    u = TcuUnit(timeout_ms=300)
    _ask = _Host(u)
    assert _ask("HELLO flamectl-tcu/2", 0.0) == (
        "OK HELLO flamectl-tcu/2 timeout_ms=300 sensor=none next=1"
    )
    assert _ask("OPEN", 0.0) == "OK OPEN"
    assert u.gas
    for t in (0.1, 0.2, 0.3, 0.4, 0.5):
        assert _ask("HB", t).startswith("OK HB gas=1")
    u.poll(0.79)
    assert u.gas
    u.poll(0.80)
    assert not u.gas
    assert u.events[-1].reason == "timeout"
    # a late heartbeat does not reopen, and tells the host
    assert "gas=0" in _ask("HB", 0.9)
    assert not u.gas
    assert "trip=timeout" in _ask("STATUS", 1.0)


def test_unit_fails_safe_on_garbage() -> None:
    u = TcuUnit()
    _ask = _Host(u)
    _ask("OPEN", 0.0)
    assert decode(u.feed(b"9 OPEN*0000\n", 0.05)).startswith("- ERR CHECKSUM")
    assert not u.gas
    assert u.events[-1].reason == "bad_frame"
    _ask("OPEN", 0.1)
    assert _ask("FLY", 0.1).startswith("ERR UNKNOWN")
    assert not u.gas
    _ask("OPEN", 0.2)
    assert _ask("TIMEOUT 500", 0.2).startswith("ERR BUSY")
    assert u.gas
    _ask("CLOSE", 0.3)
    assert _ask("TIMEOUT 50", 0.3).startswith("ERR RANGE")
    assert _ask("TIMEOUT 500", 0.3) == "OK TIMEOUT 500"


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.one_of(
            st.binary(max_size=40), st.sampled_from([encode("1 OPEN"), encode("2 HB"), b"\n"])
        ),
        max_size=20,
    )
)
def test_unit_never_opens_without_open_and_never_raises(chunks: list[bytes]) -> None:
    u = TcuUnit()
    t = 0.0
    for c in chunks:
        t += 0.05
        u.feed(c, t)
        if u.gas:
            # gas open only after a valid OPEN whose refresh is recent
            assert t - u.last_refresh <= 0.3 + 1e-9
            assert any(e.event == "gas_open" for e in u.events)
    u.poll(t + 0.31)
    assert not u.gas


@pytest.fixture
def emu(tmp_path: Path):
    with TcuEmulator(link=tmp_path / "ttyTCU", record=tmp_path / "tcu.jsonl") as e:
        yield e


def _torch(emu: TcuEmulator) -> TcuTorch:
    section = SimpleNamespace(port=emu.port, baud=115200, unit_timeout_s=0.3)
    return open_torch(section, None)


def test_backend_over_the_pty(emu: TcuEmulator) -> None:
    torch = _torch(emu)
    try:
        assert torch.hardware_watchdog
        assert torch.flame_sensor() is None
        torch.open_gas()
        torch.set_igniter(True)
        assert emu.gas
        assert torch.gas_is_open()
        for _ in range(5):
            torch.heartbeat()
            time.sleep(0.1)
        assert emu.gas
        torch.close_gas()
        assert not emu.gas
        assert not torch.gas_is_open()
        assert b"HELLO" in emu.rx
        assert [r["reason"] for r in emu.of("gas_closed")] == ["host"]
    finally:
        torch.close()


def test_unit_closes_by_itself_when_heartbeats_stop(emu: TcuEmulator) -> None:
    torch = _torch(emu)
    try:
        torch.open_gas()
        torch.heartbeat()
        t_last = time.monotonic()
        rec = emu.wait_for("gas_closed", timeout_s=2.0)
        assert rec["reason"] == "timeout"
        assert 0.3 - 0.005 <= rec["mono"] - t_last <= 0.3 + 0.05
        assert 0.3 - 1e-3 <= rec["since_refresh_s"] <= 0.3 + 0.02
        with pytest.raises(HardwareError, match="closed the gas by itself"):
            torch.heartbeat()
    finally:
        torch.close()


def _heartbeats(torch: TcuTorch, n: int) -> None:
    for _ in range(n):
        torch.heartbeat()


def test_unplugged_unit_is_a_hardware_error(emu: TcuEmulator) -> None:
    torch = _torch(emu)
    torch.open_gas()
    emu.close()
    with pytest.raises(HardwareError):
        _heartbeats(torch, 3)
    torch.close()


def test_wrong_device_is_refused(tmp_path: Path) -> None:
    section = SimpleNamespace(port=str(tmp_path / "nope"), baud=9600, unit_timeout_s=0.3)
    with pytest.raises(HardwareError, match="not found"):
        open_torch(section, None)


def test_emulator_runs_as_a_process_and_survives_its_host(tmp_path: Path) -> None:
    link, record = tmp_path / "tty", tmp_path / "rec.jsonl"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "flamectl.hardware.emulators.tcu",
            "--link",
            str(link),
            "--record",
            str(record),
        ],
        stdout=subprocess.PIPE,
        text=True,
        cwd=REPO,
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == str(link)
        host = subprocess.Popen(
            [
                sys.executable,
                "-c",
                "import sys, time; from types import SimpleNamespace as S;"
                "from flamectl.hardware.real.tcu import open_torch;"
                f"t = open_torch(S(port={str(link)!r}, baud=115200, unit_timeout_s=0.3), None);"
                "t.open_gas(); print('open', flush=True)\n"
                "while True: t.heartbeat(); time.sleep(0.1)",
            ],
            stdout=subprocess.PIPE,
            text=True,
            cwd=REPO,
        )
        assert host.stdout is not None
        assert host.stdout.readline().strip() == "open"
        time.sleep(0.3)
        t_kill = time.time()
        os.kill(host.pid, 9)
        host.wait()
        deadline = time.time() + 2
        closed = []
        while time.time() < deadline and not closed:
            import json

            closed = [json.loads(x) for x in record.read_text().splitlines() if '"gas_closed"' in x]
            time.sleep(0.02)
        assert closed
        assert closed[0]["reason"] == "timeout"
        assert closed[0]["wall"] - t_kill <= 0.3 + 0.05
    finally:
        proc.terminate()
        proc.wait(5)
