"""Camera calibration on OpenCV: boards and their detection, intrinsics, nozzle-board extrinsics,
hand-eye calibration, and hand-eye data collection on the hardware interfaces.

Modules: ``boards`` (specs, board files, detection; their images for tests and the simulator are
:mod:`flamectl.geometry.board_render`'s), ``pose`` (PnP, robust pose averaging), ``intrinsics``, ``nozzle``, ``handeye``,
``dataset`` (``flamectl-handeye/1`` folders), ``collect`` (pose planning and recording),
``output`` (merging results into calibration files). Everything raises
:class:`flamectl.errors.CalibrationError` with one line on bad input.
"""

from flamectl.calibration.boards import Board, Detection, load_gray, parse_board_spec
from flamectl.calibration.handeye import HandEyeResult, HandEyeSample, calibrate_hand_eye
from flamectl.calibration.intrinsics import IntrinsicsResult, intrinsics_from_images
from flamectl.calibration.nozzle import NozzleResult, nozzle_from_images

__all__ = [
    "Board",
    "Detection",
    "HandEyeResult",
    "HandEyeSample",
    "IntrinsicsResult",
    "NozzleResult",
    "calibrate_hand_eye",
    "intrinsics_from_images",
    "load_gray",
    "nozzle_from_images",
    "parse_board_spec",
]
