"""`flamectl flame-fit` (issue #3 builds it)."""

from __future__ import annotations

from flamectl.cli.common import ConfigOpt
from flamectl.cli.notyet import not_yet


def flame_fit(config: ConfigOpt = None) -> None:
    """Fit the flame model to every frame of a capture session (not implemented yet)."""
    not_yet("flame-fit", 3)
