"""The simulated Spot base: SE(2) walking with speed and acceleration limits, standing and sitting,
odometry that drifts from the truth, E-stop and lease faults.

State in the true ``world`` frame (``x``, ``y``, ``yaw``) and in the base's odometry frame (``ox``,
``oy``, ``oyaw``): odometry integrates the commanded velocities, the truth adds a scale error, a yaw
drift per metre and noise. :class:`flamectl.hardware.sim.devices.SimBase` is the device adapter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flamectl.config.schema import SimConfig
from flamectl.errors import HardwareError
from flamectl.geometry.transforms import compose, invert, se2_matrix
from flamectl.hardware.sim import mounts
from flamectl.hardware.sim.faults import ActiveFaults

Array = NDArray[np.float64]


#: Walking acceleration (m/s²), yaw acceleration (rad/s²) and yaw-rate limit (rad/s) of the
#: simulated body (the Spot SDK publishes no acceleration figures; the same values as before).
ACCEL_MPS2 = 0.8
YAW_ACCEL_RAD_S2 = 2.0
MAX_YAW_RATE_RAD_S = 0.8


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


def _braking_speed(remaining: float, vmax: float, accel: float, h: float) -> float:
    """The speed (≥ 0) toward a goal ``remaining`` away (m or rad) from which braking at
    ``accel`` stops on it, at most ``vmax``, and never past it within the next step ``h``."""
    if remaining <= 0.0:
        return 0.0
    return float(min(vmax, np.sqrt(2.0 * accel * remaining), remaining / h))


@dataclass
class BaseModel:
    """The base's true and odometry pose, velocities and body height (metres, radians, m/s)."""

    faults: ActiveFaults
    rng: np.random.Generator
    max_speed: float
    scale_err: float
    """Odometry scale error: the true distance walked is (1 + scale_err) × the odometry's."""
    yaw_err_per_m: float
    """True yaw drift per metre walked, rad/m."""
    height: float
    standing: bool
    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    ox: float = 0.0
    oy: float = 0.0
    oyaw: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    wz: float = 0.0
    goal: tuple[float, float, float] | None = None
    """Walk goal (x, y, yaw) in odom."""
    estop_since: float | None = None
    """Simulated time the E-stop engaged (None: released)."""

    @classmethod
    def create(
        cls, sc: SimConfig, max_speed_mps: float, rng: np.random.Generator, faults: ActiveFaults
    ) -> BaseModel:
        """A base at the world origin; its odometry errors drawn from ``rng`` (scale, then yaw)."""
        return cls(
            faults=faults,
            rng=rng,
            max_speed=float(max_speed_mps),
            scale_err=float(rng.normal(0.0, sc.odom_drift_frac)),
            yaw_err_per_m=float(np.radians(rng.normal(0.0, sc.odom_yaw_drift_deg_per_m))),
            height=mounts.BODY_HEIGHT_M if sc.start_standing else mounts.SIT_HEIGHT_M,
            standing=bool(sc.start_standing),
        )

    # ------------------------------------------------------------------ frames
    def T_world_odom(self) -> Array:
        T_wb = se2_matrix(self.x, self.y, self.yaw)
        T_ob = se2_matrix(self.ox, self.oy, self.oyaw)
        return compose(T_wb, invert(T_ob))

    def T_world_body(self) -> Array:
        return se2_matrix(self.x, self.y, self.yaw, self.height)

    def T_odom_body_measured(self) -> Array:
        return se2_matrix(self.ox, self.oy, self.oyaw, self.height)

    # ------------------------------------------------------------------ commands
    def check(self) -> None:
        """HardwareError if the base cannot take commands (E-stop, lost lease)."""
        if self.faults.has("estop"):
            msg = "base: E-stop engaged"
            raise HardwareError(msg)
        if self.faults.has("lease-loss"):
            msg = "base: lease lost (another client took the robot)"
            raise HardwareError(msg)

    def command_goal(self, x: float, y: float, yaw: float) -> None:
        self.check()
        if not self.standing:
            msg = "base: not standing (call stand() first)"
            raise HardwareError(msg)
        self.goal = (float(x), float(y), float(yaw))

    def stand(self, stand: bool) -> None:
        self.check()
        self.standing = bool(stand)
        if not stand:
            self.goal = None

    def stop(self) -> None:
        self.goal = None

    def moving(self) -> bool:
        return bool(abs(self.vx) + abs(self.vy) + abs(self.wz) > 1e-3)

    def engage_estop(self, t: float) -> None:
        self.estop_since = t
        self.goal = None

    def teleport(self, x: float, y: float, yaw: float) -> None:
        """Put the base at a world pose (scene set-up; the odometry is reset to agree)."""
        self.x, self.y, self.yaw = float(x), float(y), float(yaw)
        self.ox, self.oy, self.oyaw = float(x), float(y), float(yaw)
        self.vx, self.vy, self.wz, self.goal = 0.0, 0.0, 0.0, None

    # ------------------------------------------------------------------ dynamics
    def step(self, h: float) -> None:
        """Advance ``h`` seconds."""
        if self.estop_since is not None:
            self.vx, self.vy, self.wz, self.goal, self.standing = 0.0, 0.0, 0.0, None, False
            self.height = max(mounts.SIT_HEIGHT_M, self.height - 0.4 * h)
            return
        target_h = mounts.BODY_HEIGHT_M if self.standing else mounts.SIT_HEIGHT_M
        dh = target_h - self.height
        self.height += float(np.clip(dh, -0.4 * h, 0.4 * h))
        vx_d = vy_d = wz_d = 0.0
        amax, alpha = ACCEL_MPS2, YAW_ACCEL_RAD_S2
        if self.goal is not None and self.standing:
            gx, gy, gyaw = self.goal
            ex, ey = gx - self.ox, gy - self.oy
            c, s = np.cos(self.oyaw), np.sin(self.oyaw)
            bx, by = c * ex + s * ey, -s * ex + c * ey
            dist = float(np.hypot(bx, by))
            # Spot follows its SE(2) trajectory to the goal at the commanded speed limit and
            # brakes to a stop on it (basic_command.proto SE2TrajectoryCommand.Feedback:
            # STATUS_STOPPING "nearing the end ... final positioning", then STATUS_STOPPED at the
            # end of the trajectory): the fastest stop the acceleration limit allows, not a
            # proportional crawl that only ever approaches the goal.
            sp = _braking_speed(dist, self.max_speed, amax, h)
            if dist > 1e-9:
                vx_d, vy_d = sp * bx / dist, sp * by / dist
            e = _wrap(gyaw - self.oyaw)
            wz_d = float(np.sign(e)) * _braking_speed(abs(e), MAX_YAW_RATE_RAD_S, alpha, h)
        # acceleration limits
        self.vx += float(np.clip(vx_d - self.vx, -amax * h, amax * h))
        self.vy += float(np.clip(vy_d - self.vy, -amax * h, amax * h))
        self.wz += float(np.clip(wz_d - self.wz, -alpha * h, alpha * h))
        vx, vy, wz = self.vx, self.vy, self.wz
        if abs(vx) + abs(vy) + abs(wz) < 1e-9:
            return
        # odometry integrates the commanded motion; the truth has scale and yaw errors and noise
        c, s = np.cos(self.oyaw), np.sin(self.oyaw)
        self.ox += (c * vx - s * vy) * h
        self.oy += (s * vx + c * vy) * h
        self.oyaw = _wrap(self.oyaw + wz * h)
        speed = float(np.hypot(vx, vy))
        k = 1.0 + self.scale_err
        n = (
            self.rng.standard_normal(3)
            * np.array([0.002, 0.002, 0.002])
            * np.sqrt(h)
            * (speed + abs(wz))
        )
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        self.x += (c * vx - s * vy) * k * h + n[0]
        self.y += (s * vx + c * vy) * k * h + n[1]
        self.yaw = _wrap(self.yaw + wz * h + self.yaw_err_per_m * speed * h + n[2])
