"""`flamectl capture` (issue #4 builds it)."""

from __future__ import annotations

from flamectl.cli.common import ConfigOpt
from flamectl.cli.notyet import not_yet


def capture(config: ConfigOpt = None) -> None:
    """Not implemented yet."""
    not_yet("capture", 4)
