"""The base of every config section (unknown keys are errors, values immutable) and the path
types: every path resolves against the folder of the config file that names it."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    ValidationInfo,
)


def _resolve(p: Path, info: ValidationInfo) -> Path:
    base = (info.context or {}).get("base_dir")
    try:
        p = Path(p).expanduser()
    except RuntimeError as err:  # "~nosuchuser/..."
        msg = f"cannot expand {str(p)!r}: {err}"
        raise ValueError(msg) from err
    if not p.is_absolute() and base is not None:
        p = Path(base) / p
    return Path(p.resolve()) if base is not None else p


def _existing_file(p: Path, info: ValidationInfo) -> Path:
    p = _resolve(p, info)
    if (info.context or {}).get("check_files", True) and not p.is_file():
        msg = f"file not found: {p}"
        raise ValueError(msg)
    return p


ResolvedPath = Annotated[Path, AfterValidator(_resolve)]
"""A path, resolved against the config file's folder."""

CalibFile = Annotated[Path, AfterValidator(_existing_file)]
"""A calibration file that must exist, resolved against the config file's folder."""


class Section(BaseModel):
    """Base of every config section: unknown keys are errors, values are immutable."""

    model_config = ConfigDict(
        extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False
    )
