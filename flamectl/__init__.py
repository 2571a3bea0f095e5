"""flamectl — field-operations toolkit for a robotic weed-flaming system.

Layers (dependency direction, top imports bottom only):

    cli  →  mission  →  safety / hardware / calibration / io / config  →  flame / geometry

``flamectl.geometry`` and ``flamectl.flame`` are pure (numpy/scipy/OpenCV maths, no I/O, no SDKs).
Importing ``flamectl`` imports no hardware SDK.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
