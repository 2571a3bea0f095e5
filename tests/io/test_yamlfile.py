"""The one YAML reader: duplicate keys, aliases and anchors refused with their lines, bounded."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from flamectl.config import load_config
from flamectl.errors import ConfigError, FormatError
from flamectl.io.yamlfile import read_yaml_mapping

LAUGHS = "\n".join(
    ["a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    + [f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join(['*' + chr(97 + i)] * 9)}]" for i in range(8)]
    + ["threshold_K: *i"]
)


def test_duplicate_keys_are_refused_with_both_lines() -> None:
    from flamectl.io.yamlfile import safe_load

    with pytest.raises(yaml.YAMLError, match=r"duplicate key 'safety' \(lines 1 and 3\)"):
        safe_load("safety: {purge_s: 5}\nname: x\nsafety: {purge_s: 0}\n")
    with pytest.raises(yaml.YAMLError, match="duplicate key 'b'"):
        safe_load("a:\n  b: 1\n  b: 2\n")


def test_aliases_and_anchors_are_refused() -> None:
    from flamectl.io.yamlfile import safe_load

    with pytest.raises(yaml.YAMLError, match="anchors are not allowed"):
        safe_load(LAUGHS)
    with pytest.raises(yaml.YAMLError, match="line 2"):
        safe_load("a: 1\nb: &x 2\n")


def test_plain_yaml_still_loads() -> None:
    from flamectl.io.yamlfile import safe_load

    assert safe_load("a: [1, 2]\nb: {c: d}\n'1': x\n1: y\n") == {
        "a": [1, 2],
        "b": {"c": "d"},
        "1": "x",
        1: "y",
    }


def test_config_with_two_safety_sections_is_one_line_error(tmp_path: Path) -> None:
    p = tmp_path / "c.yaml"
    p.write_text("name: x\nsafety:\n  purge_s: 5\ntorch:\n  backend: sim\nsafety:\n  purge_s: 0\n")
    with pytest.raises(ConfigError) as err:
        load_config(p, check_files=False)
    msg = str(err.value)
    assert "\n" not in msg and "duplicate key 'safety'" in msg and "lines 2 and 6" in msg


def test_oversized_yaml_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "big.yaml"
    with open(p, "wb") as fh:
        fh.truncate(9 * 1024 * 1024)  # sparse: no disk used
    with pytest.raises(FormatError, match="larger than"):
        read_yaml_mapping(p, FormatError)


def test_every_yaml_read_goes_through_the_strict_loader() -> None:
    """No module parses YAML itself (``yaml.safe_load``/``yaml.load``): only io/yamlfile.py."""
    import re

    pkg = Path(__file__).resolve().parents[2] / "flamectl"
    offenders = [
        str(p.relative_to(pkg))
        for p in pkg.rglob("*.py")
        if p.name != "yamlfile.py"
        and re.search(
            r"yaml\.(safe_load|load|full_load|unsafe_load|load_all|safe_load_all)\b", p.read_text()
        )
    ]
    assert offenders == []
