"""Load the YAML config: find it, parse it, validate it, resolve its paths.

Precedence (highest first): the ``--config`` option, the ``FLAMECTL_CONFIG`` environment variable,
then the packaged default (``configs/default.yaml`` of the repository, shipped inside the package
as ``flamectl/data/configs``, so a wheel or pipx install has it too: the simulator). CLI flags of a command override the
values the file gives for that run. Every problem becomes one :class:`ConfigError` line naming the
file, the field path and what was expected.
"""

from __future__ import annotations

import difflib
import os
from importlib.resources import files
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from flamectl.config.schema import Config
from flamectl.config.secrets import redact, scrub
from flamectl.errors import ConfigError
from flamectl.io.atomic import to_jsonable
from flamectl.io.yamlfile import load_yaml_file, short_repr

ENV_VAR = "FLAMECTL_CONFIG"
# ``flamectl/data/configs`` is a symlink to the repository's ``configs/`` (one source of truth);
# building the wheel copies the files in (pyproject ``package-data``).
DEFAULT_CONFIG = Path(str(files("flamectl").joinpath("data", "configs", "default.yaml")))


def find_config(path: Path | str | None = None) -> Path:
    """The config file to use: ``path``, else ``$FLAMECTL_CONFIG``, else the bundled default."""
    if path is not None:
        return Path(path)
    env = os.environ.get(ENV_VAR)
    if env:
        return Path(env)
    return DEFAULT_CONFIG


def _loc_part(part: object) -> str:
    """One element of an error location: as is, or quoted if it would break the one-line message."""
    s = str(part)
    return s if s.isprintable() and s.strip() == s and s else repr(s)


def _format_error(path: Path, err: ValidationError) -> str:
    errors = err.errors(include_url=False)
    # A typo'd key shows up as "unknown key" plus "required key missing": the typo is the news.
    e = next((x for x in errors if x["type"] == "extra_forbidden"), errors[0])
    loc = ".".join(_loc_part(p) for p in e["loc"]) or "(top level)"
    kind = e["type"]
    if kind == "extra_forbidden":
        what = "unknown key"
        known = [
            x["loc"][-1]
            for x in errors
            if x["type"] == "missing" and x["loc"][:-1] == e["loc"][:-1]
        ]
        close = difflib.get_close_matches(str(e["loc"][-1]), [str(k) for k in known], n=1)
        if close:
            what += f" (did you mean {close[0]!r}?)"
    elif kind == "missing":
        what = "required key missing"
    else:
        what = " ".join(str(e["msg"]).split())
        if what.startswith("Value error, "):
            what = what[len("Value error, ") :]
        if (
            "input" in e
            and kind not in ("model_type", "dict_type")
            and not isinstance(e["input"], dict)
        ):
            # scrubbed before it is cut: a secret typed into a field never shows, not even half
            got = redact(e["input"])
            what += f" (got {short_repr(got)})"
    more = f" (+{err.error_count() - 1} more)" if err.error_count() > 1 else ""
    return scrub(f"{path}: {loc}: {what}{more}")


def load_config(path: Path | str | None = None, *, check_files: bool = True) -> Config:
    """Load and validate a config file (see the module docstring for which one).

    Relative paths inside the file are resolved against the file's folder. With
    ``check_files=False`` missing calibration files are tolerated (for ``config show`` of a draft).
    """
    p = find_config(path)
    if not p.is_file():
        msg = f"{p}: config file not found"
        raise ConfigError(msg)
    try:
        data = load_yaml_file(p)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        msg = f"{p}: not valid YAML{where}: {problem}"
        raise ConfigError(msg) from err
    except (ValueError, OSError) as err:  # not UTF-8, too large, unreadable
        msg = f"{p}: cannot be read ({err})"
        raise ConfigError(msg) from err
    except RecursionError as err:
        msg = f"{p}: not valid YAML: nested too deeply"
        raise ConfigError(msg) from err
    if data is None:
        data = {}
    if not isinstance(data, dict):
        msg = f"{p}: expected a mapping of sections at the top level, got {type(data).__name__}"
        raise ConfigError(msg)
    if "source" in data:
        msg = f"{p}: source: unknown key (it is set by the loader)"
        raise ConfigError(msg)
    data = {**data, "source": str(p.resolve())}
    try:
        return Config.model_validate(
            data, context={"base_dir": p.resolve().parent, "check_files": check_files}
        )
    except ValidationError as err:
        raise ConfigError(_format_error(p, err)) from err


def config_to_yaml(config: Config) -> str:
    """The resolved config as YAML (paths absolute; any registered secret scrubbed)."""
    data: dict[str, Any] = redact(to_jsonable(config.model_dump(mode="json")))
    return yaml.safe_dump(data, sort_keys=False)
