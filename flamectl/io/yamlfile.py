"""Reading a YAML mapping file with one clear error line for every way it can be wrong."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from flamectl.errors import FlamectlError


def read_yaml_mapping(
    path: Path, error: type[FlamectlError], missing: str = "not found"
) -> dict[str, Any]:
    """The top-level mapping of a YAML file.

    Raises ``error`` (one line naming ``path``) if the file is missing (``missing`` says how),
    unreadable, not valid YAML (also: absurdly nested) or not a mapping at the top level.
    """
    path = Path(path)
    if not path.is_file():
        msg = f"{path}: {missing}"
        raise error(msg)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError, RecursionError) as err:
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        msg = f"{path}: not valid YAML ({first})"
        raise error(msg) from err
    except OSError as err:
        msg = f"{path}: cannot be read ({err.strerror or err})"
        raise error(msg) from err
    if not isinstance(data, dict):
        msg = f"{path}: expected a mapping at the top level"
        raise error(msg)
    return data
