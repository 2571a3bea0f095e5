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

import contextlib
import logging
import os
import stat
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from flamectl.config.secrets import REDACTED, SECRET_KEY, Secret, redact, register_secret, scrub
from flamectl.errors import ConfigError

__all__ = [
    "ENV_PASSWORD",
    "ENV_USERNAME",
    "REDACTED",
    "SECRET_KEY",
    "CredentialsError",
    "RedactingFilter",
    "Secret",
    "SpotCredentials",
    "install_log_redaction",
    "load_spot_credentials",
    "read_credentials_file",
    "redact",
    "register_config_secrets",
    "register_environment_secrets",
    "register_secret",
]

ENV_USERNAME = "BOSDYN_CLIENT_USERNAME"
ENV_PASSWORD = "BOSDYN_CLIENT_PASSWORD"


class CredentialsError(ConfigError):
    """Credentials are missing, or the credentials file is unsafe or malformed."""


@dataclass(frozen=True)
class SpotCredentials:
    username: str
    password: Secret
    source: str


_scrub = scrub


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


def _check_folders(path: Path) -> None:
    """Refuse a file whose folder path holds a symlink, or a real parent others can write to.

    A symlinked parent folder can be swapped by whoever controls the link; a group/other-writable
    folder (without the sticky bit) lets someone else replace the file. Checked on the real path.
    """
    absolute = Path(os.path.abspath(path))
    real_parent = Path(os.path.realpath(absolute.parent))
    if real_parent != absolute.parent:
        msg = (
            f"Spot credentials file {path} is behind a symlinked folder (really in "
            f"{real_parent}); refusing it: use the real path"
        )
        raise CredentialsError(msg)
    uid = os.getuid() if hasattr(os, "getuid") else None
    for folder in (real_parent, *real_parent.parents):
        try:
            st = os.stat(folder)
        except OSError as err:
            msg = f"Spot credentials file {path}: folder {folder} cannot be checked: {err.strerror}"
            raise CredentialsError(msg) from err
        if uid is not None and st.st_uid not in (uid, 0):
            msg = f"Spot credentials file {path}: folder {folder} is owned by someone else"
            raise CredentialsError(msg)
        if st.st_mode & 0o022 and not st.st_mode & stat.S_ISVTX:
            msg = (
                f"Spot credentials file {path}: folder {folder} is writable by group/others "
                f"(mode {stat.S_IMODE(st.st_mode):03o}); refusing it"
            )
            raise CredentialsError(msg)


def read_credentials_file(path: Path) -> SpotCredentials:
    """An owner-only credentials file; CredentialsError (never showing the secret) otherwise.

    Never blocks: opened non-blocking (a FIFO is refused, not waited on), never through a symlink
    (the file itself or a parent folder), only if it and its real parent folders are safe.
    """
    path = Path(path).expanduser()
    _check_folders(path)
    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
    try:
        fd = os.open(path, flags)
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


def register_config_secrets(credentials_file: Path | None) -> None:
    """Register the secrets a config points at (its credentials file), so that every output
    (``config show``, ``trial.yaml``, error lines, logs) scrubs them even before the robot is
    connected. A missing or unsafe file is ignored here: connecting reports it."""
    register_environment_secrets()
    if credentials_file is None:
        return
    with contextlib.suppress(CredentialsError):
        read_credentials_file(Path(credentials_file))
