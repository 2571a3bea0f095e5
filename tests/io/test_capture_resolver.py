"""The frame list's cached image-path resolution equals resolve_inside, errors included."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from flamectl.io.capture import _Resolver
from flamectl.io.paths import OutsideFolder, resolve_inside


def test_resolver_equals_resolve_inside(tmp_path: Path) -> None:
    root = tmp_path / "sess"
    (root / "thermal").mkdir(parents=True)
    (root / "thermal" / "a.png").write_bytes(b"x")
    outside = tmp_path / "secret.png"
    outside.write_bytes(b"s")
    os.symlink(outside, root / "thermal" / "leak.png")  # a leaf symlink leading out
    os.symlink(root / "thermal" / "a.png", root / "thermal" / "alias.png")  # one staying in
    os.symlink(tmp_path, root / "up")  # a directory symlink leading out
    (root / "sub").mkdir()
    os.symlink(root / "thermal", root / "sub" / "t")  # a directory symlink staying in
    names = [
        "thermal/a.png",
        "thermal/missing.png",
        "thermal/alias.png",
        "sub/t/a.png",
        "./thermal/a.png",
        "thermal/../thermal/a.png",
        str(root / "thermal" / "a.png"),
        "thermal/.",
        "thermal/..",
    ]
    bad = ["thermal/leak.png", "up/secret.png", "../secret.png", str(outside), ".."]
    res = _Resolver(root)
    for _ in range(2):  # the second round from the cache
        for n in names:
            assert res(n) == resolve_inside(root, n), n
        for n in bad:
            with pytest.raises(OutsideFolder) as e:
                res(n)
            with pytest.raises(OutsideFolder) as ref:
                resolve_inside(root, n)
            assert str(e.value) == str(ref.value), n
