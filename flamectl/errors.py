"""The package's exception hierarchy.

Library code raises these; only the CLI layer turns them into a one-line message and an exit code.
Every kind of error has its own code (listed in the README, "Exit codes"; tests/cli/test_exit_codes.py
checks they are distinct):

====  ==============================================================================
   0  success
   1  an unexpected error, or Ctrl-C outside a command that handles it (click's Abort)
   2  usage: an unknown option, a bad option value (click's UsageError)
   3  config                     (ConfigError)
   4  hardware                   (HardwareError; ``hw check`` with a device unavailable)
   5  safety: an interlock, a lockout (SafetyError, LockoutError)
   6  mission: a trial aborted   (MissionAborted)
   7  calibration                (CalibrationError)
   8  format: a session, fits file, image or trial folder (FormatError)
   9  geometry: bad geometric input (GeometryError)
  10  a flame could not be fitted (FitError)
  11  not implemented yet        (NotImplementedYet)
 130  interrupted by SIGINT (143: SIGTERM): 128 + the signal number, after a clean shutdown
====  ==============================================================================
"""

from __future__ import annotations

USAGE_EXIT_CODE = 2
"""click's ``UsageError.exit_code``: no error class below uses it."""


class FlamectlError(Exception):
    """Base of every error flamectl raises on purpose. ``exit_code`` is what the CLI exits with."""

    exit_code: int = 1


class ConfigError(FlamectlError):
    """A config file is malformed, has an unknown key or a wrong type, or names a missing file."""

    exit_code = 3


class CalibrationError(FlamectlError):
    """A calibration file is missing or invalid, or a calibration could not be computed."""

    exit_code = 7


class FormatError(FlamectlError):
    """A capture session, fits file, image or trial folder does not follow its format."""

    exit_code = 8


class GeometryError(FlamectlError, ValueError):
    """Bad geometric input: wrong shape, non-finite values, a non-rigid transform."""

    exit_code = 9


class FitError(FlamectlError):
    """A flame could not be fitted to a frame (no flame visible, a view empty, ...)."""

    exit_code = 10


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

    exit_code = 11
