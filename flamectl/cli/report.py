"""`flamectl report` (issue #9 builds it)."""

from __future__ import annotations

from flamectl.cli.common import ConfigOpt
from flamectl.cli.notyet import not_yet


def report(config: ConfigOpt = None) -> None:
    """Not implemented yet."""
    not_yet("report", 9)
