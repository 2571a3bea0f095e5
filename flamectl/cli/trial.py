"""`flamectl run-trial` (issue #7 builds it)."""

from __future__ import annotations

from flamectl.cli.common import ConfigOpt
from flamectl.cli.notyet import not_yet


def run_trial(config: ConfigOpt = None) -> None:
    """Not implemented yet."""
    not_yet("run-trial", 7)
