"""The one YAML config every subcommand shares: schema (pydantic) and loader.

The loader and the schema are imported on first use of one of the names below (PEP 562): every
command imports :mod:`flamectl.config.secrets` for its log redaction, and that must not build the
pydantic schema (~0.15 s) for a ``--help`` or a command that reads no config.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from flamectl.config.loader import DEFAULT_CONFIG, config_to_yaml, find_config, load_config
    from flamectl.config.schema import Config

__all__ = ["DEFAULT_CONFIG", "Config", "config_to_yaml", "find_config", "load_config"]

_HOME = {
    "DEFAULT_CONFIG": "flamectl.config.loader",
    "config_to_yaml": "flamectl.config.loader",
    "find_config": "flamectl.config.loader",
    "load_config": "flamectl.config.loader",
    "Config": "flamectl.config.schema",
}


def __getattr__(name: str) -> Any:
    home = _HOME.get(name)
    if home is None:
        msg = f"module {__name__!r} has no attribute {name!r}"
        raise AttributeError(msg)
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value  # later lookups are plain module attributes
    return value
