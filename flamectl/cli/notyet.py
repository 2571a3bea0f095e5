"""Placeholder behaviour for commands a later issue builds: a clear message and exit code 3."""

from __future__ import annotations

from typing import NoReturn

from flamectl.errors import NotImplementedYet


def not_yet(command: str, issue: int) -> NoReturn:
    msg = f"`flamectl {command}` is not implemented yet (issue #{issue})"
    raise NotImplementedYet(msg)
