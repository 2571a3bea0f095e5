"""Robot credentials and keeping secrets out of logs, ``config show`` and trial snapshots.

Spot credentials come from the environment (``BOSDYN_CLIENT_USERNAME`` / ``BOSDYN_CLIENT_PASSWORD``,
the SDK's own variables) or from a file readable only by its owner (``chmod 600``; a file that
group or others can read, or that someone else owns, is refused) holding ``username: ...`` and
``password: ...`` lines (YAML-style; ``key = value`` also accepted). Never from the config file.

Every loaded secret is registered with :func:`register_secret`; :func:`redact` scrubs registered
secrets (and the values of secret-looking keys such as ``password``, ``token``) from any
str/dict/list, and :class:`RedactingFilter` (installed by :func:`install_log_redaction`) does the
same for every log record. :class:`Secret` never shows its value in ``repr``/``str``.
"""

from __future__ import annotations

import logging
import os
import re
import stat
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flamectl.errors import ConfigError

ENV_USERNAME = "BOSDYN_CLIENT_USERNAME"
ENV_PASSWORD = "BOSDYN_CLIENT_PASSWORD"
REDACTED = "<redacted>"
SECRET_KEY = re.compile(
    r"(password|passwd|secret|token|api[_-]?key|credential(?!s_file))", re.IGNORECASE
)

_secrets: set[str] = set()
_secrets_lock = threading.Lock()


class CredentialsError(ConfigError):
    """Credentials are missing, or the credentials file is unsafe or malformed."""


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


@dataclass(frozen=True)
class SpotCredentials:
    username: str
    password: Secret
    source: str


def register_secret(value: str) -> None:
    """Scrub ``value`` from everything :func:`redact` and the log filter see (>= 4 chars)."""
    if value and len(value) >= 4:
        with _secrets_lock:
            _secrets.add(value)


def _scrub(text: str) -> str:
    with _secrets_lock:
        secrets = sorted(_secrets, key=len, reverse=True)
    for s in secrets:
        if s in text:
            text = text.replace(s, REDACTED)
    return text


def redact(obj: Any) -> Any:
    """A copy of ``obj`` with secrets replaced by ``<redacted>`` (secret-looking keys too)."""
    if isinstance(obj, Secret):
        return REDACTED
    if isinstance(obj, str):
        return _scrub(obj)
    if isinstance(obj, Mapping):
        return {
            k: (REDACTED if SECRET_KEY.search(str(k)) and v not in (None, "") else redact(v))
            for k, v in obj.items()
        }
    if isinstance(obj, list | tuple):
        return type(obj)(redact(v) for v in obj)
    return obj


class RedactingFilter(logging.Filter):
    """Scrubs registered secrets from log messages and their arguments."""

    def filter(self, record: logging.LogRecord) -> bool:
        try:
            msg = record.getMessage()
        except Exception:
            return True
        clean = _scrub(msg)
        if record.exc_info and record.exc_info[1] is not None:
            exc_text = logging.Formatter().formatException(record.exc_info)
            if _scrub(exc_text) != exc_text:
                record.exc_text = _scrub(exc_text)
                record.exc_info = None
        if clean != msg or record.args:
            record.msg, record.args = clean, ()
        return True


def install_log_redaction(logger: logging.Logger | None = None) -> RedactingFilter:
    """Add a :class:`RedactingFilter` to ``logger`` (default: root) and all its handlers."""
    lg = logger or logging.getLogger()
    f = RedactingFilter()
    lg.addFilter(f)
    for h in lg.handlers:
        h.addFilter(f)
    return f


def _parse_lines(text: str) -> dict[str, str]:
    values: dict[str, str] = {}
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        sep = ":" if ":" in line and ("=" not in line or line.index(":") < line.index("=")) else "="
        key, found, value = line.partition(sep)
        if found:
            values[key.strip().lower()] = value.strip().strip("'\"")
    return values


def read_credentials_file(path: Path) -> SpotCredentials:
    """An owner-only credentials file; CredentialsError (never showing the secret) otherwise."""
    path = Path(path).expanduser()
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except OSError as err:
        msg = f"Spot credentials file {path} cannot be opened: {err.strerror}"
        raise CredentialsError(msg) from err
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            msg = f"Spot credentials file {path} is not a regular file"
            raise CredentialsError(msg)
        if st.st_mode & 0o077:
            msg = (
                f"Spot credentials file {path} is readable by group/others (mode "
                f"{stat.S_IMODE(st.st_mode):03o}); refusing it: chmod 600 {path}"
            )
            raise CredentialsError(msg)
        if hasattr(os, "getuid") and st.st_uid != os.getuid():
            msg = f"Spot credentials file {path} is not owned by you; refusing it"
            raise CredentialsError(msg)
        with os.fdopen(fd, "r", encoding="utf-8", errors="replace") as fh:
            fd = -1
            text = fh.read(65536)
    finally:
        if fd >= 0:
            os.close(fd)
    values = _parse_lines(text)
    user = values.get("username") or values.get(ENV_USERNAME.lower())
    password = values.get("password") or values.get(ENV_PASSWORD.lower())
    if not user or not password:
        msg = f"Spot credentials file {path} needs 'username: ...' and 'password: ...' lines"
        raise CredentialsError(msg)
    return SpotCredentials(user, Secret(password), str(path))


def load_spot_credentials(
    credentials_file: Path | None = None, environ: Mapping[str, str] | None = None
) -> SpotCredentials:
    """From ``BOSDYN_CLIENT_USERNAME``/``PASSWORD``, else the owner-only ``credentials_file``."""
    env = os.environ if environ is None else environ
    user, password = env.get(ENV_USERNAME), env.get(ENV_PASSWORD)
    if user and password:
        return SpotCredentials(user, Secret(password), "environment")
    if bool(user) != bool(password) and credentials_file is None:
        missing = ENV_PASSWORD if user else ENV_USERNAME
        msg = f"Spot credentials incomplete: {missing} is not set"
        raise CredentialsError(msg)
    if credentials_file is not None:
        return read_credentials_file(Path(credentials_file))
    msg = (
        f"Spot credentials missing: set {ENV_USERNAME} and {ENV_PASSWORD}, or point "
        "base.credentials_file at a file only you can read (chmod 600)"
    )
    raise CredentialsError(msg)


def register_environment_secrets(environ: Mapping[str, str] | None = None) -> None:
    """Register the secret-looking environment variables (e.g. ``BOSDYN_CLIENT_PASSWORD``)."""
    env = os.environ if environ is None else environ
    for k, v in env.items():
        if SECRET_KEY.search(k) and v:
            register_secret(v)
