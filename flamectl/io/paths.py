"""Path containment: a path named inside a session or trial folder must stay inside it.

A recorded file names its images relative to its folder; a ``../..`` path, an absolute path or a
symlink that leads out of the folder would make a shared report embed (or a fit read) a file the
folder never held. :func:`resolve_inside` resolves the way the OS will open the path (every
symlink followed) and refuses anything outside the folder.
"""

from __future__ import annotations

import os
from pathlib import Path

from flamectl.errors import FormatError


class OutsideFolder(FormatError, ValueError):
    """A path that resolves outside the folder it was named in."""


def resolve_inside(root: Path | str, name: Path | str) -> Path:
    """``root / name`` with every symlink resolved; OutsideFolder unless it is inside ``root``.

    ``name`` may be relative (to ``root``) or absolute; either way the *resolved* path must be
    ``root`` itself or below it (the resolved ``root``: a session reached through a symlink is
    fine). Raises OutsideFolder (one line) otherwise, or for a name with a NUL byte.
    """
    text = os.fspath(name)
    if "\x00" in text:
        msg = f"{_short(text)}: a path with a NUL byte"
        raise OutsideFolder(msg)
    base = Path(os.path.realpath(root))
    real = Path(os.path.realpath(os.path.join(base, text)))
    if real != base and not real.is_relative_to(base):
        msg = f"{_short(text)}: resolves outside its folder {base} (to {_short(str(real))})"
        raise OutsideFolder(msg)
    return real


def is_inside(root: Path | str, name: Path | str) -> bool:
    """Whether :func:`resolve_inside` accepts ``name``."""
    try:
        resolve_inside(root, name)
    except OutsideFolder:
        return False
    return True


def _short(s: str, limit: int = 80) -> str:
    return s if len(s) <= limit else s[: limit - 3] + "..."
