"""Whether a weed of a base stop is already inside the arm's flaming workspace from where the
base stands: then the approach does not walk (the arm reaches instead of the legs).

The test is the flaming pose the approach would walk for: the nozzle pointing down at the
flaming height (:func:`.approach.nozzle_reach`) over the nozzle target, reachable by the arm's IK
with its joint margin and the torch interlocks (nozzle below the horizon, clear of the robot;
:meth:`.aim.ArmModel.solve`) — and so are the targets ``REACH_MARGIN_M`` around it, which leaves
room for the sighting burn's correction and the aim's search — and the target lies within
``REACH_LATERAL_M`` of the arm's straight-ahead line, as the approach would put it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from flamectl.mission.approach import nozzle_reach
from flamectl.mission.context import RunCache, StageContext, vertical
from flamectl.mission.plan_base import weed_in_arm

Array = NDArray[np.float64]

#: How far (m) around the nozzle target the flaming pose must stay reachable.
REACH_MARGIN_M = 0.04
#: How far (m) beside the arm's straight-ahead line the nozzle target may lie: the nozzle then
#: points as the approach's stand-off pose would have it (a default plot with targets reached
#: far to the side killed 2 of 4 of them, against 11 of 11 flamed from the sweet spot).
REACH_LATERAL_M = 0.12


def in_flaming_reach(
    ctx: StageContext, aim_xy: Array, ground_z: float, flaming_h: float | None
) -> bool:
    """Whether the nozzle target ``aim_xy`` (odom x, y) and the points ``REACH_MARGIN_M`` around
    it are reachable at the flaming height from the current base pose (module docstring)."""
    arm_xy = ctx.robot.extrinsics["T_body_arm"][:2, 3]
    fwd, side = weed_in_arm(ctx.robot.base.pose(), aim_xy, arm_xy)
    if fwd <= 0.0 or abs(side) > REACH_LATERAL_M:
        return False
    _, hz = nozzle_reach(ctx, ground_z, flaming_h)
    arm = ctx.arm_model()
    c = np.asarray(aim_xy, dtype=np.float64)[:2]
    r = REACH_MARGIN_M
    points = [c, c + (r, 0.0), c - (r, 0.0), c + (0.0, r), c - (0.0, r)]
    seed = ctx.seed.q
    for roll in list(ctx.cache.nozzle_rolls_deg):
        T = np.eye(4)
        T[:3, :3] = vertical(roll)
        ok = True
        for p in points:
            T[:3, 3] = [p[0], p[1], ground_z + hz]
            sol = arm.solve(T, seed)
            if sol is None:
                ok = False
                break
            seed = sol[0]
        if ok:
            RunCache.prefer(ctx.cache.nozzle_rolls_deg, roll)
            return True
    return False
