"""The project's one YAML reader: safe, bounded, strict about duplicate keys and aliases.

Every YAML file flamectl reads (configs, capture sessions, calibration files, trial snapshots,
board files) goes through :func:`safe_load`:

- ``yaml.SafeLoader`` (no Python objects);
- anchors and aliases are refused, so a few hundred bytes cannot expand into gigabytes
  ("billion laughs");
- a key that appears twice in one mapping is refused with both line numbers (PyYAML keeps the
  last one silently, e.g. a second ``safety:`` section that drops the first);
- files are read up to :data:`MAX_YAML_BYTES` only.
"""

from __future__ import annotations

import reprlib
from pathlib import Path
from typing import IO, Any

import yaml
from yaml.nodes import MappingNode, Node

from flamectl.errors import FlamectlError

MAX_YAML_BYTES = 8 * 1024 * 1024  # the largest session.yaml/config we expect is a few kB


class YamlRefused(yaml.MarkedYAMLError):
    """Well-formed YAML that flamectl refuses (alias, anchor, duplicate key); has a line mark."""

    def __init__(self, problem: str, mark: Any) -> None:
        super().__init__(problem=problem, problem_mark=mark)

    def __str__(self) -> str:
        where = f"line {self.problem_mark.line + 1}: " if self.problem_mark is not None else ""
        return f"{where}{self.problem}"


class StrictSafeLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses anchors, aliases and duplicate mapping keys."""

    def compose_node(self, parent: Node | None, index: Any) -> Node | None:
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent):
            raise YamlRefused(
                f"YAML aliases are not allowed (*{_short(event.anchor)})", event.start_mark
            )
        anchor = getattr(event, "anchor", None)
        if anchor is not None:
            raise YamlRefused(f"YAML anchors are not allowed (&{_short(anchor)})", event.start_mark)
        return super().compose_node(parent, index)  # type: ignore[no-any-return]

    def construct_mapping(self, node: MappingNode, deep: bool = False) -> dict[Any, Any]:
        if isinstance(node, MappingNode):
            first: dict[Any, int] = {}
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                try:
                    seen = key in first
                except TypeError:  # unhashable: the base class reports it
                    continue
                line = key_node.start_mark.line + 1
                if seen:
                    raise YamlRefused(
                        f"duplicate key {_short(key)!r} (lines {first[key]} and {line})",
                        key_node.start_mark,
                    )
                first[key] = line
        return super().construct_mapping(node, deep=deep)  # type: ignore[no-any-return]


def _short(value: object, limit: int = 40) -> str:
    """``str(value)`` cut to ``limit`` characters (never builds a huge string first)."""
    s = value if isinstance(value, str) else str(value)[: limit + 1]
    return s if len(s) <= limit else s[: limit - 3] + "..."


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxdict = 2, 4, 4
_REPR.maxstring, _REPR.maxother, _REPR.maxlong = 60, 60, 40


def short_repr(value: object) -> str:
    """A repr of at most 60 characters for an error line; never builds a huge value's full repr."""
    got = _REPR.repr(value)
    return got if len(got) <= 60 else got[:57] + "..."


def safe_load(source: str | bytes | IO[str] | IO[bytes]) -> Any:
    """Parse one YAML document with :class:`StrictSafeLoader` (raises ``yaml.YAMLError``)."""
    loader = StrictSafeLoader(source)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()  # type: ignore[no-untyped-call]


def read_yaml_text(path: Path, limit: int = MAX_YAML_BYTES) -> str:
    """The UTF-8 text of a YAML file, refusing files over ``limit`` bytes (OSError/ValueError)."""
    with open(path, "rb") as fh:
        data = fh.read(limit + 1)
    if len(data) > limit:
        msg = f"larger than {limit // (1024 * 1024)} MB"
        raise ValueError(msg)
    return data.decode("utf-8")


def load_yaml_file(path: Path, limit: int = MAX_YAML_BYTES) -> Any:
    """:func:`safe_load` of a file read with :func:`read_yaml_text`."""
    return safe_load(read_yaml_text(Path(path), limit))


def read_yaml_mapping(
    path: Path, error: type[FlamectlError], missing: str = "not found"
) -> dict[str, Any]:
    """The top-level mapping of a YAML file.

    Raises ``error`` (one line naming ``path``) if the file is missing (``missing`` says how),
    unreadable, too large, not valid YAML (also: absurdly nested, aliases, duplicate keys) or not
    a mapping at the top level.
    """
    path = Path(path)
    if not path.is_file():
        msg = f"{path}: {missing}"
        raise error(msg)
    try:
        data = load_yaml_file(path)
    except (yaml.YAMLError, UnicodeDecodeError, RecursionError) as err:
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        msg = f"{path}: not valid YAML ({first})"
        raise error(msg) from err
    except ValueError as err:
        msg = f"{path}: refused ({err})"
        raise error(msg) from err
    except OSError as err:
        msg = f"{path}: cannot be read ({err.strerror or err})"
        raise error(msg) from err
    if not isinstance(data, dict):
        msg = f"{path}: expected a mapping at the top level"
        raise error(msg)
    return data
