"""flamectl-tcu/2: seeded fuzzing of the link in both directions, version refusal, the host link's
answer deadline and the igniter rules (issues 16 and 19 item 4)."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from flamectl.errors import HardwareError
from flamectl.hardware.real.tcu import ANSWER_TIMEOUT_S, TcuTorch
from flamectl.io.tcu_protocol import (
    PROTOCOL,
    TcuUnit,
    decode,
    decode_v1,
    encode,
    encode_v1,
)

TIMEOUT_S = 0.3
STREAMS = 2000
HOST_RUNS = 1500

# --------------------------------------------------------------------------------------------
# host → unit: corrupted, dropped, duplicated and reordered frames


def _script(rng: np.random.Generator) -> list[tuple[float, str, bytes]]:
    """A host session: (time, command, frame) with increasing sequence numbers."""
    out = [(0.0, "HELLO", encode(f"0 HELLO {PROTOCOL}"))]
    t = 0.0
    for seq in range(1, int(rng.integers(11, 41))):
        t += float(rng.choice([0.02, 0.05, 0.1, 0.1, 0.1, 0.25, 0.45]))
        cmd = str(rng.choice(["OPEN", "HB", "HB", "HB", "HB", "IGN 1", "IGN 0", "CLOSE", "STATUS"]))
        out.append((t, cmd, encode(f"{seq} {cmd}")))
    return out


def _mutate(rng: np.random.Generator, frame: bytes) -> bytes:
    b = bytearray(frame)
    kind = int(rng.integers(0, 5))
    if kind == 0:  # flip 1..3 bits
        for _ in range(int(rng.integers(1, 4))):
            i = int(rng.integers(0, len(b)))
            b[i] ^= 1 << int(rng.integers(0, 8))
    elif kind == 1:  # delete a byte
        del b[int(rng.integers(0, len(b)))]
    elif kind == 2:  # insert a random byte
        b.insert(int(rng.integers(0, len(b) + 1)), int(rng.integers(0, 256)))
    elif kind == 3:  # swap two neighbouring bytes
        i = int(rng.integers(0, len(b) - 1))
        b[i], b[i + 1] = b[i + 1], b[i]
    else:  # truncate
        b = b[: int(rng.integers(1, len(b)))]
    return bytes(b)


def _deliveries(rng: np.random.Generator, script: list[tuple[float, str, bytes]]):
    """What reaches the unit: each frame dropped, corrupted, duplicated later, or swapped with
    its successor; the stream is cut at a random point."""
    items = list(script)
    cut = int(rng.integers(len(items) // 2, len(items) + 1))
    items = items[:cut]
    out: list[tuple[float, bytes, bool]] = []  # (time, bytes, genuine)
    i = 0
    while i < len(items):
        t, _cmd, frame = items[i]
        r = rng.random()
        if r < 0.05:
            pass  # dropped
        elif r < 0.12:
            out.append((t, _mutate(rng, frame), False))
        elif r < 0.17 and i + 1 < len(items):  # reordered: the next one first
            t2, _c2, f2 = items[i + 1]
            out.append((t2, f2, True))
            out.append((t2, frame, True))
            i += 1
        else:
            out.append((t, frame, True))
        if rng.random() < 0.05 and out:  # an earlier frame duplicated (a replay)
            j = int(rng.integers(0, len(out)))
            out.append((out[-1][0], out[j][1], out[j][2]))
        i += 1
    return out


def test_fuzz_gas_opens_only_on_a_fresh_valid_open_and_closes_when_the_link_degrades() -> None:
    opens = closes_on_cut = 0
    for stream in range(STREAMS):
        rng = np.random.default_rng(stream)
        script = _script(rng)
        open_seqs = {int(f.split(b" ")[0]) for _, c, f in script if c == "OPEN"}
        refreshers = [f for _, c, f in script if c in ("OPEN", "HB")]
        unit = TcuUnit(timeout_ms=round(TIMEOUT_S * 1000))
        refreshed: list[float] = []  # times of genuine OPEN/HB deliveries
        opened_by: list[int] = []
        t_last = 0.0
        for t, data, _genuine in _deliveries(rng, script):
            before = len(unit.events)
            unit.feed(data, t)  # never raises
            t_last = t
            if any(f in data for f in refreshers):  # an original OPEN/HB arrived intact
                refreshed.append(t)
            for ev in unit.events[before:]:
                if ev.event == "gas_open":
                    opened_by.append(ev.seq)  # type: ignore[arg-type]
            if unit.gas:
                # open only within the timeout of a genuine refresh
                assert refreshed and t - refreshed[-1] <= TIMEOUT_S + 1e-9, stream
                assert unit.igniter in (False, True)
            else:
                assert not unit.igniter, f"stream {stream}: igniter on with the gas closed"
            # poll between deliveries: the dead-man holds at any instant
            tp = t + float(rng.uniform(0, 0.5))
            unit.poll(tp)
            if unit.gas:
                assert tp - unit.last_refresh <= TIMEOUT_S + 1e-9
        # every opening came from a distinct OPEN the host sent, in sequence order: a duplicate,
        # a replay or a reordered OPEN never opened the gas
        assert all(s in open_seqs for s in opened_by), stream
        assert len(set(opened_by)) == len(opened_by), stream
        assert opened_by == sorted(opened_by), stream
        opens += len(opened_by)
        # the link is cut: closed within the timeout of the last refresh
        was_open = unit.gas
        unit.poll(t_last + TIMEOUT_S + 1e-6)
        assert not unit.gas, stream
        closes_on_cut += was_open
    print(f"{STREAMS} streams: {opens} openings, {closes_on_cut} closed by the timer after a cut")
    assert opens > STREAMS // 2  # the fuzz did open the gas, often
    assert closes_on_cut > 50


# --------------------------------------------------------------------------------------------
# unit → host: corrupted, dropped, duplicated and stale answers


class _FuzzedPort:
    """A fake serial port in front of a TcuUnit whose answers reach the host mutated."""

    def __init__(self, unit: TcuUnit, rng: np.random.Generator, p_bad: float) -> None:
        self.unit, self.rng, self.p_bad = unit, rng, p_bad
        self.t = 0.0
        self.rx = b""
        self.prev = b""

    def reset_input_buffer(self) -> None:
        self.rx = b""

    def write(self, data: bytes) -> int:
        self.t += 0.01
        reply = self.unit.feed(data, self.t)
        if self.rng.random() < self.p_bad:
            kind = int(self.rng.integers(0, 4))
            if kind == 0:
                reply = _mutate(self.rng, reply)
            elif kind == 1:
                reply = b""
            elif kind == 2:
                reply = self.prev  # a stale answer (reordered/delayed)
            else:
                reply = reply + reply  # duplicated
        self.prev = reply or self.prev
        self.rx += reply
        return len(data)

    def flush(self) -> None:
        return None

    def readline(self) -> bytes:
        line, nl, rest = self.rx.partition(b"\n")
        self.rx = rest
        return line + nl

    def close(self) -> None:
        return None


def test_fuzz_host_never_believes_an_answer_it_did_not_get(monkeypatch: pytest.MonkeyPatch) -> None:
    # the fake port answers at once or never: a short answer deadline keeps the run fast
    monkeypatch.setattr("flamectl.hardware.real.tcu.ANSWER_TIMEOUT_S", 0.001)
    errors = 0
    for run in range(HOST_RUNS):
        rng = np.random.default_rng(10_000 + run)
        unit = TcuUnit(timeout_ms=1000)
        port = _FuzzedPort(unit, rng, p_bad=0.0)
        torch = TcuTorch("fuzz", port)
        port.p_bad = 0.25
        for _ in range(20):
            op = str(rng.choice(["open", "hb", "close", "ign1", "status"]))
            try:
                if op == "open":
                    torch.open_gas()
                    assert unit.gas  # an OK OPEN means the gas is open
                elif op == "hb":
                    torch.heartbeat()
                    if torch._open:
                        assert unit.gas
                elif op == "close":
                    torch.close_gas()
                    assert not unit.gas  # an OK CLOSE means closed
                elif op == "ign1":
                    torch.set_igniter(True)
                    assert unit.igniter and unit.gas
                else:
                    assert torch.gas_is_open() == unit.gas
            except HardwareError:
                errors += 1
    print(f"{HOST_RUNS} host runs: {errors} mutated answers refused as HardwareError")
    assert errors > HOST_RUNS  # the mutations did reach the host, and were all refused


# --------------------------------------------------------------------------------------------
# versions


def test_v1_host_is_refused_with_a_clear_message() -> None:
    """What the v1 host (flamectl ≤ 0.1, ``hardware/real/tcu.py``) sends: ``HELLO*XX``."""
    unit = TcuUnit()
    answer = decode_v1(unit.feed(encode_v1("HELLO"), 0.0))
    assert answer == "ERR VERSION unit speaks flamectl-tcu/2: update flamectl"
    # and a v1 OPEN never opens the gas
    unit.feed(encode_v1("OPEN"), 0.1)
    assert not unit.gas
    # the v1 host shows it as "refused 'HELLO': ERR VERSION ..." (its ERR branch)


class _V1Unit:
    """A flamectl-tcu/1 unit as the v1 firmware/emulator answers a v2 frame: its decoder sees no
    two-digit checksum and answers ``ERR SYNTAX no checksum`` (old ``safety/tcu.py``)."""

    def __init__(self) -> None:
        self.rx = b""

    def reset_input_buffer(self) -> None:
        self.rx = b""

    def write(self, data: bytes) -> int:
        self.rx += encode_v1("ERR SYNTAX no checksum")
        return len(data)

    def flush(self) -> None:
        return None

    def readline(self) -> bytes:
        line, nl, self.rx = self.rx.partition(b"\n")
        return line + nl

    def close(self) -> None:
        return None


def test_v2_host_refuses_a_v1_unit_with_a_clear_message() -> None:
    with pytest.raises(
        HardwareError, match=r"speaks flamectl-tcu/1.*needs flamectl-tcu/2.*firmware"
    ):
        TcuTorch("/dev/ttyTCU", _V1Unit())


def test_v2_hello_with_another_version_is_refused() -> None:
    unit = TcuUnit()
    assert "ERR VERSION" in decode(unit.feed(encode("0 HELLO flamectl-tcu/3"), 0.0))


# --------------------------------------------------------------------------------------------
# issue 19 item 4: the host link's deadline, the igniter


class _Babbler:
    """A port that answers HELLO properly, then streams bytes without a newline (a unit stuck in
    a loop, a wrong device): pyserial's readline returns what came within its timeout."""

    def __init__(self) -> None:
        self.unit = TcuUnit()
        self.rx = b""
        self.babble = False

    def reset_input_buffer(self) -> None:
        self.rx = b""

    def write(self, data: bytes) -> int:
        if not self.babble:
            self.rx += self.unit.feed(data, 0.0)
        return len(data)

    def flush(self) -> None:
        return None

    def readline(self) -> bytes:
        if self.babble:
            time.sleep(0.005)
            return b"x" * 8
        line, nl, self.rx = self.rx.partition(b"\n")
        return line + nl

    def close(self) -> None:
        return None


def test_a_newline_less_stream_ends_in_an_error_and_never_blocks_close_gas() -> None:
    port = _Babbler()
    torch = TcuTorch("/dev/ttyTCU", port)
    port.babble = True
    results: dict[str, object] = {}

    def call(name: str, fn) -> None:
        t0 = time.monotonic()
        try:
            fn()
            results[name] = "ok"
        except HardwareError as err:
            results[name] = err
        results[name + "_s"] = time.monotonic() - t0

    a = threading.Thread(target=call, args=("status", torch.gas_is_open), daemon=True)
    a.start()
    time.sleep(0.02)
    b = threading.Thread(target=call, args=("close", torch.close_gas), daemon=True)
    b.start()
    a.join(3.0)
    b.join(3.0)
    assert not a.is_alive() and not b.is_alive(), "the answer loop never ended (port lock held)"
    assert isinstance(results["status"], HardwareError)
    assert "unterminated" in str(results["status"])
    assert results["status_s"] <= ANSWER_TIMEOUT_S + 0.1
    # close_gas waited for the lock at most one answer deadline, then got its own
    assert results["close_s"] <= 2 * ANSWER_TIMEOUT_S + 0.2


def test_unit_refuses_the_igniter_while_the_gas_is_closed() -> None:
    unit = TcuUnit()
    assert "ERR BUSY" in decode(unit.feed(encode("1 IGN 1"), 0.0))
    assert not unit.igniter
    unit.feed(encode("2 OPEN"), 0.1)
    assert "OK IGN 1" in decode(unit.feed(encode("3 IGN 1"), 0.1))
    assert unit.igniter
    unit.poll(0.1 + TIMEOUT_S + 0.01)  # the dead-man takes the igniter with the gas
    assert not unit.gas and not unit.igniter


def test_controller_opens_the_gas_before_the_igniter() -> None:
    from safety_fakes import FakeRobot

    from flamectl.config.schema import SafetyConfig
    from flamectl.io.events import EventLog
    from flamectl.safety.controller import TorchController

    robot = FakeRobot()
    with TorchController(
        robot, SafetyConfig(watchdog_timeout_s=2.0), EventLog(None, robot.clock.now)
    ) as c:
        c.arm(robot.arm.forward_kinematics())
        c.start_ignition()
        calls = robot.torch.calls
        assert calls.index("open_gas") < calls.index("igniter_on")
        c.shutdown()


def test_stale_answers_are_link_faults() -> None:
    unit = TcuUnit()
    port = SimpleNamespace()
    answers: list[bytes] = []

    class _Port(_FuzzedPort):
        def write(self, data: bytes) -> int:
            reply = self.unit.feed(data, 0.0)
            answers.append(reply)
            # the answer to the previous command arrives instead of this one's
            self.rx += answers[-2] if len(answers) > 2 else reply
            return len(data)

    del port
    p = _Port(unit, np.random.default_rng(0), 0.0)
    torch = TcuTorch("/dev/ttyTCU", p)
    with pytest.raises(HardwareError, match="does not echo seq"):
        torch.gas_is_open()
