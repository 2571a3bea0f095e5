"""Isolation of the interop tests, which run `flame-fit` in-process many times."""

from __future__ import annotations

from collections.abc import Iterator

import pytest


@pytest.fixture(autouse=True)
def _fresh_flame_fit_worker_state() -> Iterator[None]:
    """`flame-fit`'s serial path keeps its frame list in a per-process dict (``flamefit._worker``)
    that outlives one invocation; a second in-process run on another session would fit the first
    session's frames. Cleared around every test here so no test (ours or a later one) sees another's."""
    from flamectl.cli import flamefit

    state = getattr(flamefit, "_worker", None)
    if isinstance(state, dict):
        state.clear()
    yield
    if isinstance(state, dict):
        state.clear()
