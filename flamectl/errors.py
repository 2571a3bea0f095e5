"""The package's exception hierarchy.

Library code raises these; only the CLI layer turns them into a one-line message and an exit code.
"""

from __future__ import annotations


class FlamectlError(Exception):
    """Base of every error flamectl raises on purpose. ``exit_code`` is what the CLI exits with."""

    exit_code: int = 1


class ConfigError(FlamectlError):
    """A config file is malformed, has an unknown key or a wrong type, or names a missing file."""

    exit_code = 2


class CalibrationError(FlamectlError):
    """A calibration file is missing or invalid, or a calibration could not be computed."""

    exit_code = 2


class FormatError(FlamectlError):
    """A capture session, fits file, image or trial folder does not follow its format."""

    exit_code = 2


class GeometryError(FlamectlError, ValueError):
    """Bad geometric input: wrong shape, non-finite values, a non-rigid transform."""

    exit_code = 2


class FitError(FlamectlError):
    """A flame could not be fitted to a frame (no flame visible, a view empty, ...)."""


class HardwareError(FlamectlError):
    """A device is unreachable, vanished, or answered wrongly; or its SDK is not installed."""

    exit_code = 4


class SafetyError(FlamectlError):
    """A safety interlock refused or ended an operation; the gas has been closed."""

    exit_code = 5


class LockoutError(SafetyError):
    """The torch controller is locked out; only ``flamectl torch reset`` clears it."""


class MissionAborted(FlamectlError):
    """A trial was aborted (fault, interlock, Ctrl-C); the trial folder holds status ``aborted``."""

    exit_code = 6


class NotImplementedYet(FlamectlError):
    """A command that a later issue will build."""

    exit_code = 3
