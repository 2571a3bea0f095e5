"""The process-wide secret registry and the scrubber every output uses (config layer).

It lives below ``safety`` so that the config loader can scrub its validation errors and
``config show`` its YAML; :mod:`flamectl.config.credentials` loads the secrets and registers them
here (and re-exports these names).
"""

from __future__ import annotations

import re
import threading
from collections.abc import Mapping
from typing import Any

REDACTED = "<redacted>"
SECRET_KEY = re.compile(
    r"(password|passwd|secret|token|api[_-]?key|credential(?!s_file))", re.IGNORECASE
)

_secrets: set[str] = set()
_secrets_lock = threading.Lock()


class Secret:
    """A secret string: ``reveal()`` gives it; ``repr``/``str``/f-strings give ``<redacted>``."""

    __slots__ = ("_value",)

    def __init__(self, value: str) -> None:
        self._value = value
        register_secret(value)

    def reveal(self) -> str:
        return self._value

    def __repr__(self) -> str:
        return f"Secret({REDACTED!r})"

    def __str__(self) -> str:
        return REDACTED

    def __format__(self, spec: str) -> str:
        return REDACTED

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Secret) and other._value == self._value

    def __hash__(self) -> int:
        return hash(self._value)

    def __reduce__(self) -> Any:
        msg = "secrets are not picklable"
        raise TypeError(msg)


def register_secret(value: str) -> None:
    """Scrub ``value`` from everything :func:`redact` and the log filter see (>= 4 chars)."""
    if value and len(value) >= 4:
        with _secrets_lock:
            _secrets.add(value)


def scrub(text: str) -> str:
    """``text`` with every registered secret replaced by ``<redacted>``."""
    with _secrets_lock:
        secrets = sorted(_secrets, key=len, reverse=True)
    for s in secrets:
        if s in text:
            text = text.replace(s, REDACTED)
    return text


def redact(obj: Any) -> Any:
    """A copy of ``obj`` with secrets replaced by ``<redacted>`` (secret-looking keys too).

    Strings are scrubbed; numbers are compared by their text, so a secret of digits written as
    a YAML number is caught too.
    """
    if isinstance(obj, Secret):
        return REDACTED
    if isinstance(obj, str):
        return scrub(obj)
    if isinstance(obj, Mapping):
        return {
            redact(k): (
                REDACTED if SECRET_KEY.search(str(k)) and v not in (None, "") else redact(v)
            )
            for k, v in obj.items()
        }
    if isinstance(obj, list | tuple):
        return type(obj)(redact(v) for v in obj)
    if isinstance(obj, int | float) and not isinstance(obj, bool):
        text = str(obj)
        return REDACTED if scrub(text) != text else obj
    return obj
