"""Wind over the field: a mean wind, turbulent fluctuations and gusts (deterministic under a seed).

The horizontal wind is ``mean + fluctuation + gusts``: the fluctuation is an Ornstein–Uhlenbeck
process per component (relative std ``turbulence``, time constant ``tau_s``); gusts arrive as a
Poisson process (``gust_rate_per_min``), each a smooth sin² bump of 1–3 s along the mean direction
± 30°, of ``gust_strength`` × (mean speed + 1 m/s). :meth:`gust` adds one now (fault injection).

A plot (``flamectl run-plot``) lasts many minutes, over which real wind turns and freshens:
:meth:`Wind.drifting` lets the *mean* drift (:class:`Drift`: an Ornstein–Uhlenbeck process on the
direction and on the log of the speed, time constant minutes; the speed kept within the
kind's range, see :attr:`Wind.speed_mps`) from its own generator, spawned
from the wind's so that the draws the wind makes without drift (the single-weed trial's) are the
same draws as before.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flamectl.config.schema import PlotConfig

Array = NDArray[np.float64]

LIGHT_SPEED_MPS = (0.3, 1.0)
STRONG_SPEED_MPS = (2.5, 4.5)


@dataclass(frozen=True)
class Drift:
    """A slowly drifting mean wind: stationary std of the direction (rad) and of the log speed,
    and the time constant (s) of both Ornstein–Uhlenbeck processes."""

    tau_s: float = 240.0
    direction_std_rad: float = 0.35  # 20°
    log_speed_std: float = 0.25


def plot_drift(plot: PlotConfig) -> Drift:
    """The drift of a plot's wind (``plot.sim_wind_drift_*``)."""
    return Drift(
        plot.sim_wind_drift_tau_s,
        float(np.radians(plot.sim_wind_drift_direction_deg)),
        plot.sim_wind_drift_log_speed,
    )


@dataclass
class _Gust:
    t0: float
    duration_s: float
    vector: Array


class Wind:
    def __init__(
        self,
        rng: np.random.Generator,
        kind: str = "light",
        speed_mps: float | None = None,
        direction_deg: float | None = None,
        turbulence: float = 0.3,
        gust_rate_per_min: float | None = None,
        gust_strength: float = 0.8,
        tau_s: float = 1.5,
    ) -> None:
        self.kind = kind
        lo, hi = LIGHT_SPEED_MPS if kind == "light" else STRONG_SPEED_MPS
        self._drift_range_mps = (0.5 * lo, 1.2 * hi)
        self.speed0_mps = float(speed_mps) if speed_mps is not None else float(rng.uniform(lo, hi))
        self.direction0_rad = (
            float(np.radians(direction_deg))
            if direction_deg is not None
            else float(rng.uniform(0, 2 * np.pi))
        )
        self.turbulence = turbulence
        self.gust_rate_per_s = (
            gust_rate_per_min
            if gust_rate_per_min is not None
            else (2.0 if kind == "light" else 6.0)
        ) / 60.0
        self.gust_strength = gust_strength
        self.tau_s = tau_s
        self._rng = rng
        self._fluct = np.zeros(2)
        self._gusts: list[_Gust] = []
        self._t = 0.0
        self._drift: Drift | None = None
        self._drift_rng: np.random.Generator | None = None
        self._drift_x = np.zeros(2)  # (direction offset rad, log speed factor)

    def drifting(self, drift: Drift) -> Wind:
        """This wind with a drifting mean from now on (see the module docstring)."""
        self._drift = drift
        # spawning leaves this generator's own stream untouched
        self._drift_rng = self._rng.spawn(1)[0]
        return self

    @property
    def speed_mps(self) -> float:
        """The mean wind's speed now (m/s); a drift stays within half the kind's slowest and
        1.2 × its fastest drawn speed (a light wind does not drift into a strong one)."""
        if self._drift is None:
            return self.speed0_mps
        lo, hi = self._drift_range_mps
        v = self.speed0_mps * float(np.exp(self._drift_x[1]))
        return min(max(v, min(lo, self.speed0_mps)), max(hi, self.speed0_mps))

    @property
    def direction_rad(self) -> float:
        """The direction the mean wind blows toward now (world frame, rad)."""
        return self.direction0_rad + float(self._drift_x[0])

    @property
    def mean(self) -> Array:
        d = np.array([np.cos(self.direction_rad), np.sin(self.direction_rad), 0.0])
        return self.speed_mps * d

    def step(self, t: float) -> None:
        """Advance the fluctuations and the gust process to time ``t``."""
        dt = t - self._t
        if dt <= 0:
            return
        self._t = t
        if self._drift is not None and self._drift_rng is not None:
            d = self._drift
            b = np.exp(-dt / d.tau_s)
            sd = np.array([d.direction_std_rad, d.log_speed_std])
            noise = self._drift_rng.standard_normal(2)
            self._drift_x = b * self._drift_x + np.sqrt(1 - b * b) * sd * noise
        a = np.exp(-dt / self.tau_s)
        sd = self.turbulence * max(self.speed_mps, 0.2)
        self._fluct = a * self._fluct + np.sqrt(1 - a * a) * sd * self._rng.standard_normal(2)
        if self._rng.random() < 1.0 - np.exp(-self.gust_rate_per_s * dt):
            self._add_gust(t, self.gust_strength * (self.speed_mps + 1.0))
        self._gusts = [g for g in self._gusts if g.t0 + g.duration_s > t]

    def _add_gust(self, t0: float, speed: float, duration_s: float | None = None) -> None:
        ang = self.direction_rad + float(self._rng.uniform(-0.5, 0.5))
        dur = duration_s if duration_s is not None else float(self._rng.uniform(1.0, 3.0))
        self._gusts.append(_Gust(t0, dur, speed * np.array([np.cos(ang), np.sin(ang), 0.0])))

    def gust(self, t: float, speed_mps: float = 6.0, duration_s: float = 3.0) -> None:
        """A sudden strong gust starting at ``t`` (fault injection)."""
        self._add_gust(t, speed_mps, duration_s)

    def at(self, t: float) -> Array:
        """Wind velocity (3,) m/s in the world frame (horizontal) at time ``t`` (≈ the current time)."""
        v = self.mean + np.array([self._fluct[0], self._fluct[1], 0.0])
        for g in self._gusts:
            x = (t - g.t0) / g.duration_s
            if 0.0 <= x <= 1.0:
                v = v + g.vector * np.sin(np.pi * x) ** 2
        return v
