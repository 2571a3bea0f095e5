"""The torch's ground heating, measured: how much surface a dwell heats to the lethal dose, and
how much it heats at all, by how far above the surface the visible flame ends and how long it
dwells.

What drives a weed's lethal cover is not the flame's cross-section where it meets the weed (the
aim planner's heat footprint, 12–25 cm²) but the hot gas past the visible tip and the wall jet
that spreads over the surface: the lethal area grows with the dwell and falls steeply as the
visible tip ends higher above the surface (still air, 3 s: 100 cm² with the tip at the surface,
51 cm² 4 cm above it, 0 at 8 cm). In a strong wind the flame leaves the nozzle bent and its hot
gas runs on sideways, so the lethal area at the same tip height is smaller (2.5–3.5 m/s: 22 cm²
at 4 cm). The tables below hold those areas, measured by ``benchmarks/dose_table.py`` on the
simulator's flame (a flat surface under a nozzle pointing down, 1 cm cells, the dose of
:mod:`.plot_truth`: 30 K over the soil; "hot": 15 K, the verification's and Table II's hot spot),
the median over flame seeds and winds 0–1 m/s (``_LIGHT``) and 2.5–3.5 m/s (``_STRONG``). They are
looked up by the flame estimate's tip direction (:func:`tip_cos`: the cosine from straight down of
the fitted flame's last sixth, ~0.9 in a light wind, ~0.5 in a strong one), interpolated between
the two. On a robot the tables are a field measurement of the burner (a thermal camera over a
flat plate at a few heights and dwell times), not a constant of the code.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: The visible tip's height above the surface (m) and the dwell (s) of the tables' cells.
STANDOFF_M = np.array([-0.06, -0.04, -0.02, 0.0, 0.02, 0.04, 0.06, 0.08, 0.10, 0.12, 0.14])
DWELL_S = np.array([1.0, 2.0, 3.0, 4.5, 6.0, 7.5, 9.0])
#: The tip's downward cosine each table was measured at (median of its flames).
_COS_LIGHT = 0.9
_COS_STRONG = 0.5

# fmt: off
#: Lethal (30 K) area, cm², [standoff][dwell]: winds 0–1 m/s (six flames: 0 m/s seeds 3, 4, 6;
#: 0.6 m/s seeds 4, 5; 1.0 m/s seed 4), the median.
_LETHAL_LIGHT_CM2 = np.array([
    [84, 146, 180, 217, 242, 258, 286],  # -0.06
    [69, 123, 151, 188, 211, 230, 246],  # -0.04
    [52, 98, 132, 161, 179, 198, 212],  # -0.02
    [34, 79, 104, 133, 151, 164, 180],  # +0.00
    [12, 58, 78, 107, 122, 132, 144],  # +0.02
    [0, 34, 54, 80, 92, 101, 114],  # +0.04
    [0, 6, 28, 53, 66, 73, 82],  # +0.06
    [0, 0, 0, 16, 29, 40, 50],  # +0.08
    [0, 0, 0, 0, 0, 3, 8],  # +0.10
    [0, 0, 0, 0, 0, 0, 0],  # +0.12
    [0, 0, 0, 0, 0, 0, 0],  # +0.14
], dtype=np.float64)
#: Hot (15 K) area, cm², as above.
_HOT_LIGHT_CM2 = np.array([
    [160, 220, 252, 300, 330, 346, 373],  # -0.06
    [139, 191, 223, 258, 290, 310, 328],  # -0.04
    [108, 162, 192, 225, 248, 267, 289],  # -0.02
    [89, 134, 161, 188, 214, 230, 246],  # +0.00
    [66, 104, 126, 158, 174, 186, 198],  # +0.02
    [38, 76, 94, 124, 136, 146, 165],  # +0.04
    [12, 50, 65, 89, 106, 114, 128],  # +0.06
    [0, 16, 36, 58, 74, 82, 90],  # +0.08
    [0, 0, 0, 16, 30, 42, 51],  # +0.10
    [0, 0, 0, 0, 0, 2, 7],  # +0.12
    [0, 0, 0, 0, 0, 0, 0],  # +0.14
], dtype=np.float64)
#: Lethal area, cm²: winds 2.5–3.5 m/s (four flames: 2.5 m/s seeds 3, 4; 3.5 m/s seeds 4, 5).
_LETHAL_STRONG_CM2 = np.array([
    [114, 201, 244, 278, 302, 324, 338],  # -0.06
    [96, 176, 209, 244, 269, 286, 299],  # -0.04
    [75, 144, 178, 214, 232, 250, 262],  # -0.02
    [43, 111, 142, 172, 194, 210, 218],  # +0.00
    [13, 76, 104, 134, 152, 166, 179],  # +0.02
    [0, 34, 58, 82, 102, 115, 128],  # +0.04
    [0, 0, 2, 22, 35, 52, 62],  # +0.06
    [0, 0, 0, 0, 0, 0, 0],  # +0.08
    [0, 0, 0, 0, 0, 0, 0],  # +0.10
    [0, 0, 0, 0, 0, 0, 0],  # +0.12
    [0, 0, 0, 0, 0, 0, 0],  # +0.14
], dtype=np.float64)
#: Hot area, cm², strong winds.
_HOT_STRONG_CM2 = np.array([
    [209, 282, 322, 355, 380, 403, 416],  # -0.06
    [181, 248, 284, 316, 340, 362, 378],  # -0.04
    [154, 215, 244, 276, 300, 321, 332],  # -0.02
    [117, 173, 205, 236, 254, 276, 284],  # +0.00
    [81, 132, 162, 191, 211, 226, 238],  # +0.02
    [36, 93, 113, 140, 156, 175, 184],  # +0.04
    [0, 30, 49, 76, 94, 108, 121],  # +0.06
    [0, 0, 0, 1, 8, 18, 32],  # +0.08
    [0, 0, 0, 0, 0, 0, 0],  # +0.10
    [0, 0, 0, 0, 0, 0, 0],  # +0.12
    [0, 0, 0, 0, 0, 0, 0],  # +0.14
], dtype=np.float64)
# fmt: on


def tip_cos(center_odom_rel: Array) -> float:
    """The downward cosine of the flame's tip direction (its last sixth; centre (N, 3), odom axes
    relative to the nozzle, z up): 1 for a flame straight down, less as the wind bends it."""
    C = np.asarray(center_odom_rel, dtype=np.float64)
    k = max(2, C.shape[0] // 6)
    d = C[-1] - C[-k]
    n = float(np.linalg.norm(d))
    return float(-d[2] / n) if n > 1e-9 else 1.0


def tip_standoff_m(center_odom_rel: Array, nozzle_z: float, plane_z: float) -> float:
    """How far above the plane ``z = plane_z`` the visible flame ends (its lowest point; negative:
    the flame would reach through it) for a nozzle at height ``nozzle_z`` (odom, m)."""
    C = np.asarray(center_odom_rel, dtype=np.float64)
    return float(nozzle_z + np.min(C[:, 2]) - plane_z)


def _lookup(table: Array, standoff_m: float, dwell_s: float) -> float:
    """Bilinear in (standoff, dwell); above the tallest standoff nothing, beyond the longest
    dwell the longest's, below the shortest dwell in proportion to it (the surface heats from
    zero)."""
    if standoff_m >= float(STANDOFF_M[-1]) or dwell_s <= 0:
        return 0.0
    s = float(np.clip(standoff_m, STANDOFF_M[0], STANDOFF_M[-1]))
    t = float(min(dwell_s, DWELL_S[-1]))
    scale = 1.0
    if t < DWELL_S[0]:
        scale, t = t / float(DWELL_S[0]), float(DWELL_S[0])
    by_s = np.array([np.interp(t, DWELL_S, row) for row in table])
    return scale * float(np.interp(s, STANDOFF_M, by_s))


def _blend(light: Array, strong: Array, standoff_m: float, dwell_s: float, cos: float) -> float:
    w = float(np.clip((cos - _COS_STRONG) / (_COS_LIGHT - _COS_STRONG), 0.0, 1.0))
    return w * _lookup(light, standoff_m, dwell_s) + (1 - w) * _lookup(strong, standoff_m, dwell_s)


def lethal_area_m2(standoff_m: float, dwell_s: float, cos: float = _COS_LIGHT) -> float:
    """The surface area (m²) a dwell of ``dwell_s`` heats to the lethal dose, the visible tip
    ``standoff_m`` above it, the flame's tip direction ``cos`` (:func:`tip_cos`)."""
    return 1e-4 * _blend(_LETHAL_LIGHT_CM2, _LETHAL_STRONG_CM2, standoff_m, dwell_s, cos)


def hot_area_m2(standoff_m: float, dwell_s: float, cos: float = _COS_LIGHT) -> float:
    """The surface area (m²) the dwell heats 15 K or more (the hot spot), as :func:`lethal_area_m2`."""
    return 1e-4 * _blend(_HOT_LIGHT_CM2, _HOT_STRONG_CM2, standoff_m, dwell_s, cos)
