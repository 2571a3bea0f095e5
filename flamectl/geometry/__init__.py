"""Pure geometry: rigid transforms ``T_a_b``, pinhole cameras with OpenCV distortion, lines.

No I/O, no SDKs. Units: metres and radians unless a name says otherwise.
"""

from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.lines import closest_points_lines, point_line_distance
from flamectl.geometry.transforms import (
    check_transform,
    compose,
    invert,
    matrix_from_quat,
    matrix_from_rotvec,
    quat_from_matrix,
    rotvec_from_matrix,
    transform_from_rt,
    transform_points,
)

__all__ = [
    "PinholeCamera",
    "check_transform",
    "closest_points_lines",
    "compose",
    "invert",
    "matrix_from_quat",
    "matrix_from_rotvec",
    "point_line_distance",
    "quat_from_matrix",
    "rotvec_from_matrix",
    "transform_from_rt",
    "transform_points",
]
