"""Path containment (issue 19 #6): property test against an independent model of the tree."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flamectl.errors import FormatError
from flamectl.io.capture import Session, SessionWriter

# the tree: ROOT/{a/, a/b/, f, in_link -> a, out_link -> OUTSIDE, up_link -> ..}; OUTSIDE/x
_TMP = Path(tempfile.mkdtemp(prefix="flamectl-paths-"))
ROOT, OUTSIDE = _TMP / "root", _TMP / "outside"
(ROOT / "a" / "b").mkdir(parents=True)
OUTSIDE.mkdir()
(ROOT / "f").write_text("")
(OUTSIDE / "x").write_text("")
(ROOT / "in_link").symlink_to(ROOT / "a")
(ROOT / "out_link").symlink_to(OUTSIDE)
(ROOT / "up_link").symlink_to("..")
LINKS = {"in_link": ["a"], "out_link": None, "up_link": [".."]}  # None: leaves the tree


def model_inside(parts: list[str]) -> bool:
    """Walk the components as the OS does, on a model of the tree (no os.path calls)."""
    if len(parts) > 1 and parts[0] == "":
        return False  # "/...": absolute, and these names never spell the way down to ROOT
    stack: list[str] = []
    todo = list(parts)
    while todo:
        p = todo.pop(0)
        if p in ("", "."):
            continue
        if p == "..":
            if not stack:
                return False  # above ROOT: the parent of ROOT is outside
            stack.pop()
            continue
        if not stack and p in LINKS:
            target = LINKS[p]
            if target is None:
                return False
            todo = target + todo
            continue
        stack.append(p)
    return True


names = st.sampled_from([".", "..", "a", "b", "f", "zz", "in_link", "out_link", "up_link", ""])


@settings(max_examples=400, deadline=None)
@given(parts=st.lists(names, min_size=1, max_size=7))
def test_containment_matches_the_model(parts: list[str]) -> None:
    from flamectl.io.paths import is_inside, resolve_inside

    name = "/".join(parts)
    assert is_inside(ROOT, name) == model_inside(parts), name
    if is_inside(ROOT, name):
        real = resolve_inside(ROOT, name)
        assert os.path.commonpath([real, os.path.realpath(ROOT)]) == os.path.realpath(ROOT)


@given(parts=st.lists(names, min_size=1, max_size=5))
def test_absolute_paths_only_when_inside(parts: list[str]) -> None:
    from flamectl.io.paths import is_inside

    assert not is_inside(ROOT, "/" + "/".join(parts))
    assert is_inside(ROOT, str(ROOT / "a")) and not is_inside(ROOT, str(OUTSIDE / "x"))


def test_nul_byte_is_refused() -> None:
    from flamectl.io.paths import OutsideFolder, resolve_inside

    with pytest.raises(OutsideFolder, match="NUL"):
        resolve_inside(ROOT, "a\x00b")


def _one_frame_session(root: Path, image_path: str) -> Session:
    import numpy as np

    from flamectl.geometry.camera import PinholeCamera

    cam = PinholeCamera(
        np.array([[100.0, 0, 80], [0, 100.0, 60], [0, 0, 1]]), np.zeros(5), 160, 120
    )
    with SessionWriter(root, {"cam0": cam}, 400.0) as w:
        w.add({"cam0": np.full((120, 160), 300.0)}, {"cam0": np.eye(4)}, 0.0)
    text = (root / "frames.jsonl").read_text().replace("thermal/000001_cam0.png", image_path)
    (root / "frames.jsonl").write_text(text)
    return Session.open(root)


@pytest.mark.parametrize(
    "bad", ["../outside.png", "/etc/passwd", "thermal/../../x.png", "leak.png"]
)
def test_session_image_paths_outside_the_folder_are_refused(tmp_path: Path, bad: str) -> None:
    root = tmp_path / "s"
    root.mkdir()
    (root / "leak.png").symlink_to("/etc/passwd")
    s = _one_frame_session(root, bad)
    with pytest.raises(FormatError, match="outside its folder"):
        s.frame_list()
    skipped: list[str] = []
    assert list(s.frames(on_error=skipped.append)) == [] and len(skipped) == 1


def test_frames_file_outside_the_folder_is_refused(tmp_path: Path) -> None:
    root = tmp_path / "s"
    root.mkdir()
    _one_frame_session(root, "thermal/000001_cam0.png")
    meta = (
        (root / "session.yaml").read_text().replace("frames: frames.jsonl", "frames: ../../x.jsonl")
    )
    (root / "session.yaml").write_text(meta)
    with pytest.raises(FormatError, match="frames: .*outside its folder"):
        Session.open(root)
