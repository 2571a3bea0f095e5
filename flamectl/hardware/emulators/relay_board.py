"""Relay boards emulated on a pseudo-terminal: LCUS (CH340 hex frames) and Numato (ASCII).

An emulator opens a pty pair; :attr:`RelayBoardEmulator.port` is the slave's path (``/dev/pts/N``,
or a symlink you name, e.g. ``tmp/ttyUSB0``), which a backend opens with pyserial like a real board.
A thread on the master side implements the protocol and records **every byte** both ways
(:attr:`~RelayBoardEmulator.rx`, :attr:`~RelayBoardEmulator.tx`) and every decoded command.
:meth:`~RelayBoardEmulator.vanish` simulates unplugging the board mid-session (closes the master,
removes the path): the backend's next read or write fails as with a real USB disconnect.

Run one by hand (for ``flamectl hw check`` demos)::

    python -m flamectl.hardware.emulators.relay_board --protocol numato --link /tmp/ttyRELAY
"""

from __future__ import annotations

import os
import select
import threading
import time
from pathlib import Path
from typing import Literal

from flamectl.hardware.emulators.pty import PtyPort

LCUS_HEADER = 0xA0


class RelayBoardEmulator:
    """Base: the pty, the I/O thread and the byte log. Subclasses implement :meth:`_feed`."""

    protocol = "none"

    def __init__(self, channels: int = 2, *, link: str | Path | None = None) -> None:
        self.channels = channels
        self.states = [False] * channels  # index 0 = channel 1
        self.commands: list[tuple[str, int | None]] = []  # decoded, e.g. ("on", 1)
        self.errors: list[bytes] = []  # frames / lines the board rejected
        self._rx = bytearray()
        self._tx = bytearray()
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._pty = PtyPort(link)
        self._master, self._slave = self._pty.master, self._pty.slave
        self.pts, self.link, self.port = self._pty.pts, self._pty.link, self._pty.port
        self.vanished = False
        self._thread = threading.Thread(
            target=self._run, name=f"{self.protocol}-emulator", daemon=True
        )
        self._thread.start()

    # -- what tests look at ------------------------------------------------------------------
    @property
    def rx(self) -> bytes:
        """Every byte the board received, in order."""
        with self._cond:
            return bytes(self._rx)

    @property
    def tx(self) -> bytes:
        """Every byte the board sent, in order."""
        with self._cond:
            return bytes(self._tx)

    def state(self, channel: int) -> bool:
        """Relay state of a 1-based channel."""
        return self.states[channel - 1]

    def wait_rx(self, n_bytes: int, timeout_s: float = 2.0) -> bytes:
        """Block until at least ``n_bytes`` were received (and processed); returns :attr:`rx`."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while len(self._rx) < n_bytes:
                left = deadline - time.monotonic()
                if left <= 0:
                    msg = f"emulator received {len(self._rx)} bytes, expected {n_bytes}"
                    raise TimeoutError(msg)
                self._cond.wait(left)
            return bytes(self._rx)

    def clear(self) -> None:
        """Forget the logged bytes and commands (the relay states stay)."""
        with self._cond:
            self._rx.clear()
            self._tx.clear()
            self.commands.clear()
            self.errors.clear()

    # -- lifecycle ---------------------------------------------------------------------------
    def vanish(self) -> None:
        """Unplug: stop answering, close the pty master and remove the device path."""
        self._shutdown()
        self.vanished = True

    def close(self) -> None:
        self._shutdown()

    def _shutdown(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._pty.close()

    def __enter__(self) -> RelayBoardEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- I/O thread --------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], 0.02)
                if not ready:
                    continue
                data = os.read(self._master, 4096)
            except OSError:
                return
            if not data:
                continue
            with self._cond:
                reply = bytearray()
                for b in data:
                    self._rx.append(b)
                    reply += self._feed(b)
                if reply:
                    self._tx += reply
                self._cond.notify_all()
            if reply:
                try:
                    os.write(self._master, bytes(reply))
                except OSError:
                    return

    def _feed(self, byte: int) -> bytes:  # pragma: no cover - abstract
        raise NotImplementedError

    def _switch(self, channel: int, on: bool) -> bool:
        if not 1 <= channel <= self.channels:
            return False
        self.states[channel - 1] = on
        return True


class LcusBoardEmulator(RelayBoardEmulator):
    """CH340 LCUS board: ``A0 <ch> <op> <sum>`` frames; silently ignores anything invalid."""

    protocol = "lcus"

    def __init__(self, channels: int = 2, *, link: str | Path | None = None) -> None:
        self._frame = bytearray()
        super().__init__(channels, link=link)

    def _feed(self, byte: int) -> bytes:
        if not self._frame and byte != LCUS_HEADER:
            self.errors.append(bytes([byte]))
            return b""
        self._frame.append(byte)
        if len(self._frame) < 4:
            return b""
        frame, self._frame = bytes(self._frame), bytearray()
        _, ch, op, total = frame
        if (
            total != (LCUS_HEADER + ch + op) & 0xFF
            or op not in (0, 1)
            or not self._switch(ch, op == 1)
        ):
            self.errors.append(frame)
            return b""
        self.commands.append(("on" if op else "off", ch))
        return b""  # the real board never answers


class NumatoBoardEmulator(RelayBoardEmulator):
    """Numato USB relay module: echoes input, executes lines on CR, answers and prompts ``>``."""

    protocol = "numato"
    version = "00000008"

    def __init__(self, channels: int = 2, *, link: str | Path | None = None) -> None:
        self._line = bytearray()
        super().__init__(channels, link=link)

    @staticmethod
    def _index(text: str) -> int | None:
        if len(text) != 1:
            return None
        if text.isdigit():
            return int(text) + 1
        if "A" <= text.upper() <= "V":
            return ord(text.upper()) - ord("A") + 11
        return None

    def _feed(self, byte: int) -> bytes:
        if byte == 0x0A:  # LF: ignored (some hosts send \n\r)
            return b""
        if byte != 0x0D:
            self._line.append(byte)
            return bytes([byte])  # echo
        line, self._line = self._line.decode("ascii", errors="replace").strip(), bytearray()
        words = line.split()
        answer = ""
        if not words:
            pass
        elif words == ["ver"]:
            answer = self.version
            self.commands.append(("ver", None))
        elif len(words) == 3 and words[0] == "relay" and words[1] in ("on", "off", "read"):
            ch = self._index(words[2])
            if ch is None or not 1 <= ch <= self.channels:
                self.errors.append(line.encode())
            elif words[1] == "read":
                answer = "on" if self.states[ch - 1] else "off"
                self.commands.append(("read", ch))
            else:
                self._switch(ch, words[1] == "on")
                self.commands.append((words[1], ch))
        else:
            self.errors.append(line.encode())
        out = "\n\r" + (answer + "\n\r" if answer else "") + ">"
        return out.encode("ascii")


def emulate(
    protocol: Literal["lcus", "numato"], channels: int = 2, *, link: str | Path | None = None
) -> RelayBoardEmulator:
    """An emulated board of ``protocol`` (``lcus`` or ``numato``)."""
    if protocol == "lcus":
        return LcusBoardEmulator(channels, link=link)
    if protocol == "numato":
        return NumatoBoardEmulator(channels, link=link)
    msg = f"unknown relay protocol {protocol!r}"
    raise ValueError(msg)


def main(argv: list[str] | None = None) -> None:
    """Run an emulated board until Ctrl-C, printing its port and every command."""
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", choices=("lcus", "numato"), default="lcus")
    parser.add_argument("--channels", type=int, default=2)
    parser.add_argument("--link", help="also expose the port at this path (a symlink)")
    args = parser.parse_args(argv)
    board = emulate(args.protocol, args.channels, link=args.link)
    print(f"{args.protocol} relay board emulated on {board.port}", flush=True)
    seen = 0
    try:
        while True:
            time.sleep(0.1)
            while seen < len(board.commands):
                op, ch = board.commands[seen]
                print(f"{op} {ch if ch is not None else ''}  states={board.states}", flush=True)
                seen += 1
    except KeyboardInterrupt:
        pass
    finally:
        board.close()


if __name__ == "__main__":
    main()
