"""Open a report page in headless Chromium (Debian's ``chromium``) and check what rendered."""

from __future__ import annotations

import html
import json
import os
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-extensions",
    "--hide-scrollbars",
    "--force-device-scale-factor=1",
]


def chromium_or_skip() -> str:
    """The chromium binary; skip (fail in CI, where .ci/run installs it) if it is absent."""
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    if os.environ.get("CI"):
        pytest.fail("chromium is not installed (CI must have Debian's chromium package)")
    pytest.skip("chromium is not installed (apt-get install chromium); not in CI, so skipped")


@dataclass
class PageCheck:
    n_images: int
    broken: list[str]
    rects: dict[str, tuple[int, int, int, int]]
    dom: str
    screenshot: np.ndarray


def _run(cmd: list[str], timeout: float = 90) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False)


def open_page(page: Path, workdir: Path, width: int = 1280) -> PageCheck:
    exe = chromium_or_skip()
    url = page.resolve().as_uri()
    prof = workdir / "chromium-profile"
    base = [exe, *_FLAGS, f"--user-data-dir={prof}", "--virtual-time-budget=10000"]
    r = _run([*base, f"--window-size={width},2000", "--dump-dom", url])
    assert r.returncode == 0, f"chromium --dump-dom failed: {r.stderr[-2000:]}"
    dom = r.stdout
    m = re.search(r"<body([^>]*)>", dom)
    assert m, "no <body> in the DOM dump"
    attrs = dict(re.findall(r'([\w-]+)="([^"]*)"', m.group(1)))
    assert attrs.get("data-ready") == "1", f"the page's load script did not run: {m.group(0)[:300]}"
    rects = {
        str(n): (int(x), int(y), int(w), int(h))
        for n, x, y, w, h in json.loads(html.unescape(attrs["data-rects"]))
    }
    height = min(int(attrs["data-height"]) + 20, 30000)
    shot = workdir / "page.png"
    r = _run([*base, f"--window-size={width},{height}", f"--screenshot={shot}", url])
    assert r.returncode == 0 and shot.is_file(), f"chromium --screenshot failed: {r.stderr[-2000:]}"
    img = cv2.imread(str(shot), cv2.IMREAD_COLOR)
    assert img is not None, "screenshot not readable"
    broken = [b for b in attrs.get("data-broken-images", "").split() if b]
    return PageCheck(int(attrs["data-images"]), broken, rects, dom, img)


def region_is_drawn(img: np.ndarray, rect: tuple[int, int, int, int]) -> bool:
    """Whether a screenshot region holds a drawing: not one flat colour, some non-white ink."""
    x, y, w, h = rect
    crop = img[max(y, 0) : y + h, max(x, 0) : x + w]
    if crop.size == 0 or w < 20 or h < 20:
        return False
    grey = crop.mean(axis=2)
    return bool(grey.std() > 8.0 and np.mean(grey < 200) > 0.01)


def assert_page_renders(page: Path, workdir: Path, figure_names: list[str]) -> PageCheck:
    """Both tables and every figure are laid out, decoded, and visibly drawn in the screenshot."""
    pc = open_page(page, workdir)
    assert pc.broken == [], f"images that did not decode: {pc.broken}"
    assert pc.n_images == len(figure_names), (pc.n_images, figure_names)
    for tid in ("table-1", "table-2"):
        assert tid in pc.rects, f"{tid} is not in the rendered page"
        assert region_is_drawn(pc.screenshot, pc.rects[tid]), f"{tid} renders blank"
    for name in figure_names:
        assert name in pc.rects, f"figure {name} not in the page"
        assert region_is_drawn(pc.screenshot, pc.rects[name]), f"figure {name} renders blank"
    assert pc.screenshot.std() > 10, "the page screenshot is blank"
    return pc
