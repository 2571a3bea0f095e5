"""Issue 19 #5: small inputs that declare huge ones end in one clear line, fast and small.

Each attack runs in a child process (capped at 2 GB of address space and 30 s, so the unfixed
code fails instead of taking the machine down) that measures its own time and peak memory.
"""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

_CHILD = r"""
import json, resource, sys, time, tracemalloc
# capped here, not by a preexec_fn: forking a pytest worker that has loaded grpc (the Spot tests)
# and running Python before exec aborts in grpc's fork handlers
resource.setrlimit(resource.RLIMIT_AS, (2 * 2**30, 2 * 2**30))
from pathlib import Path
from flamectl.errors import FlamectlError
from flamectl.io.capture import Session
from flamectl.io.thermal import read_thermal_png
kind, arg = sys.argv[1], Path(sys.argv[2])
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
tracemalloc.start()
t0 = time.perf_counter()
try:
    if kind == "session":
        Session.open(arg).frame_list()
    elif kind == "png":
        read_thermal_png(arg)
    msg = None
except FlamectlError as err:
    msg = str(err)
dt = time.perf_counter() - t0
peak = tracemalloc.get_traced_memory()[1]
rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"error": msg, "s": dt, "peak_mb": peak / 2**20, "rss_growth_mb": (rss1 - rss0) / 1024}))
"""


def _attack(kind: str, path: Path) -> dict:
    r = subprocess.run(
        [sys.executable, "-c", _CHILD, kind, str(path)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["error"] and "\n" not in out["error"], out
    assert len(out["error"]) < 300, out
    assert out["s"] < 0.5, out  # "well under 1 s"
    assert out["peak_mb"] < 100 and out["rss_growth_mb"] < 100, out
    return out


def _session(root: Path, threshold: str = "400.0") -> Path:
    root.mkdir(parents=True)
    (root / "session.yaml").write_text(
        "format: flamectl-capture/1\n"
        f"threshold_K: {threshold}\n"
        "cameras:\n  cam0: {model: pinhole, width: 160, height: 120, "
        "K: [[100, 0, 80], [0, 100, 60], [0, 0, 1]], dist: [0, 0, 0, 0, 0]}\n"
    )
    (root / "frames.jsonl").write_text("")
    return root


def test_billion_laughs_session(tmp_path: Path) -> None:
    root = _session(tmp_path / "s")
    laughs = ["a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    laughs += [
        f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join(['*' + chr(97 + i)] * 9)}]" for i in range(8)
    ]
    text = (root / "session.yaml").read_text().replace("threshold_K: 400.0\n", "")
    (root / "session.yaml").write_text("\n".join(laughs) + "\n" + text + "threshold_K: *i\n")
    out = _attack("session", root)
    assert "session.yaml" in out["error"] and "not allowed" in out["error"]


def _png_header_only(path: Path, width: int, height: int) -> None:
    """A valid-looking 16-bit grey PNG declaring ``width`` x ``height`` with a little data."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    ihdr = struct.pack(">IIBBBBB", width, height, 16, 0, 0, 0, 0)
    rows = zlib.compress(b"\x00" * (1 + 2 * width) * 64, 9)  # 64 rows of zeros: small
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", rows) + chunk(b"IEND", b"")
    )


def test_png_declaring_20000_by_20000(tmp_path: Path) -> None:
    png = tmp_path / "big.png"
    _png_header_only(png, 20000, 20000)
    assert png.stat().st_size < 2**20
    out = _attack("png", png)
    assert "20000x20000" in out["error"] and "too large" in out["error"]


def test_png_of_the_wrong_size_for_its_camera_is_refused_before_decoding(tmp_path: Path) -> None:
    from flamectl.errors import FormatError
    from flamectl.io.thermal import read_thermal_png

    png = tmp_path / "big.png"
    _png_header_only(png, 20000, 20000)
    with pytest.raises(FormatError, match="expected size 160x120, got 20000x20000"):
        read_thermal_png(png, expect_shape=(120, 160))


def test_one_gigabyte_frames_line(tmp_path: Path) -> None:
    root = _session(tmp_path / "s")
    with open(root / "frames.jsonl", "wb") as fh:  # sparse: 1 GB without a newline, no disk used
        fh.write(b'{"id": "')
        fh.truncate(2**30)
    out = _attack("session", root)
    assert "frames.jsonl:1" in out["error"] and "line longer than" in out["error"]
