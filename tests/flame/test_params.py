from __future__ import annotations

import dataclasses

import pytest

from flamectl.config.schema import FlameFitConfig
from flamectl.errors import ConfigError
from flamectl.flame import FitParams


def test_config_section_mirrors_fit_params() -> None:
    cfg = FlameFitConfig()
    for f in dataclasses.fields(FitParams):
        assert hasattr(cfg, f.name), f.name
        assert getattr(cfg, f.name) == getattr(FitParams(), f.name), f.name


def test_overrides_and_validation() -> None:
    p = FitParams().with_overrides(d_m=0.02)
    assert p.d_m == 0.02
    with pytest.raises(ConfigError, match="unknown"):
        FitParams().with_overrides(nope=1)
    with pytest.raises(ConfigError):
        FitParams(min_radius_m=0.2, max_radius_m=0.1)


def test_config_builds_fit_params() -> None:
    p = FlameFitConfig(d_m=0.02, model="line").fit_params()
    assert isinstance(p, FitParams) and p.d_m == 0.02
