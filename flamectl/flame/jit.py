"""Lazy numba compilation shared by the compiled modules (:mod:`.tube_jit`, :mod:`.frame_jit`,
:mod:`.surface_jit`): a module registers its kernels as plain Python functions, and the first call
of :meth:`JitModule.available` imports numba (~0.5 s), compiles them (cached on disk) and swaps the
dispatchers into the module's globals, where kernels calling kernels find them. With numba missing
or ``FLAMECTL_NO_JIT=1``, or numba unusable, the callers keep their numpy path.
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Callable
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

# numba installed, FLAMECTL_NO_JIT unset or 0
_ENABLED = importlib.util.find_spec("numba") is not None and os.environ.get(
    "FLAMECTL_NO_JIT", ""
) in ("", "0")


class JitModule:
    """A module's kernels, compiled together on first use (numba imported then, ~0.5 s) and
    swapped into the module's globals, where kernels calling kernels find them."""

    def __init__(self, module_globals: dict[str, Any]) -> None:
        self._globals = module_globals
        self.kernels: dict[str, Callable[..., Any]] = {}  # name → Python function
        self._compiled = False
        self._failed = False

    def jit(self, fn: F) -> F:
        """Register ``fn`` as a kernel of the module."""
        self.kernels[fn.__name__] = fn
        return fn

    def available(self) -> bool:
        """Whether the module's kernels are compiled (first call: numba imported, kernels compiled)."""
        if self._compiled:
            return True
        if self._failed or not _ENABLED:
            return False
        try:
            import numba

            jitted = {}
            for cache in (True, False):  # no writable cache folder: compile in memory
                try:
                    jitted = {
                        name: numba.njit(cache=cache, nogil=True, error_model="numpy")(fn)
                        for name, fn in self.kernels.items()
                    }
                    break
                except RuntimeError:
                    if not cache:
                        raise
        except Exception as err:  # a broken numba install must not stop flame fitting
            import warnings

            warnings.warn(f"flamectl: numba unusable ({err}); numpy path used", stacklevel=2)
            self._failed = True
            return False
        self._globals.update(jitted)
        self._compiled = True
        return True
