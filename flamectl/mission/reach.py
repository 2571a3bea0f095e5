"""Fast, well-seeded inverse kinematics for planning, through the :class:`Arm` interface only.

Planning asks for many poses, most of them near the edge of the arm's workspace, where a numeric
IK started from a fixed spread of seeds often misses a solution and, when there is none, spends
long on proving it. :class:`IkHelper` keeps a table of random joint configurations and their
flange poses (from ``arm.forward_kinematics``), starts a bounded least-squares solve from the
caller's seed and the table's nearest entries, and only hands a converged configuration to the
arm's own ``inverse_kinematics`` (which then confirms it at once). An unreachable pose is reported
after a few short local solves.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

Array = NDArray[np.float64]

_ROT_WEIGHT_M = 0.2


class IkHelper:
    """Seeded IK for one arm (see the module docstring). Deterministic (fixed table seed)."""

    def __init__(
        self,
        arm: Any,
        n_table: int = 4000,
        seed: int = 0,
        pos_tol_m: float = 2e-4,
        rot_tol: float = 2e-3,
        table: tuple[Array, Array, Array] | None = None,
        max_cost: float = 0.4,
    ) -> None:
        self.arm = arm
        self.lo = np.asarray(arm.joint_lower_rad, dtype=np.float64)
        self.hi = np.asarray(arm.joint_upper_rad, dtype=np.float64)
        self.n_table = n_table
        self.seed = seed
        self.pos_tol_m = pos_tol_m
        self.rot_tol = rot_tol
        self._Q: Array | None = table[0] if table else None
        self._P: Array | None = table[1] if table else None
        self._R: Array | None = table[2] if table else None
        self.max_cost = max_cost
        self.recent: list[Array] = []
        self.calls = 0
        self.failures = 0

    def table(self) -> tuple[Array, Array, Array]:
        """(configurations (N, 6), flange positions (N, 3), flattened rotations (N, 9)); shareable
        between helpers of arms with the same kinematics."""
        return self._table()

    def _table(self) -> tuple[Array, Array, Array]:
        if self._Q is None:
            rng = np.random.default_rng(self.seed)
            Q = rng.uniform(self.lo, self.hi, (self.n_table, self.lo.size))
            T = np.array([np.asarray(self.arm.forward_kinematics(q), dtype=np.float64) for q in Q])
            self._Q, self._P, self._R = Q, T[:, :3, 3], T[:, :3, :3].reshape(len(Q), 9)
        assert self._P is not None and self._R is not None
        return self._Q, self._P, self._R

    def nearest(self, T_arm_ee: Array, k: int = 3) -> tuple[Array, Array]:
        """The ``k`` table configurations whose flange poses are closest to ``T_arm_ee``, and their
        pose distances (m + 0.2 × chordal rotation)."""
        Q, P, R = self._table()
        c = np.linalg.norm(P - T_arm_ee[:3, 3], axis=1) + _ROT_WEIGHT_M * np.linalg.norm(
            R - T_arm_ee[:3, :3].reshape(9), axis=1
        )
        idx = np.argsort(c)[:k]
        return Q[idx], c[idx]

    def _residual(self, q: Array, T: Array) -> Array:
        F = np.asarray(self.arm.forward_kinematics(q), dtype=np.float64)
        return np.concatenate(
            [F[:3, 3] - T[:3, 3], _ROT_WEIGHT_M * (F[:3, :3] - T[:3, :3]).ravel()]
        )

    def _local(self, T: Array, q0: Array) -> Array | None:
        eps = 1e-7
        x0 = np.clip(q0, self.lo + eps, self.hi - eps)
        res = least_squares(
            self._residual,
            x0,
            bounds=(self.lo, self.hi),
            args=(T,),
            method="trf",
            xtol=1e-10,
            ftol=1e-10,
            gtol=1e-10,
            max_nfev=25,
        )
        q = np.clip(res.x, self.lo, self.hi)
        F = np.asarray(self.arm.forward_kinematics(q), dtype=np.float64)
        dp = float(np.linalg.norm(F[:3, 3] - T[:3, 3]))
        dr = float(np.linalg.norm(F[:3, :3] - T[:3, :3]))
        return q if dp <= self.pos_tol_m and dr <= self.rot_tol else None

    def solve(
        self, T_arm_ee: Array, q_seed: Array | None = None, extra_seeds: Sequence[Array] = ()
    ) -> Array | None:
        """Joint angles reaching ``T_arm_ee`` within the limits, or None."""
        self.calls += 1
        T = np.asarray(T_arm_ee, dtype=np.float64)
        starts: list[Array] = []
        if q_seed is not None:
            starts.append(np.asarray(q_seed, dtype=np.float64))
        starts += [np.asarray(s, dtype=np.float64) for s in extra_seeds]
        if self.recent:
            # the recent solution whose pose is nearest
            fk = [np.asarray(self.arm.forward_kinematics(q))[:3, 3] for q in self.recent]
            j = int(np.argmin([np.linalg.norm(p - T[:3, 3]) for p in fk]))
            starts.append(self.recent[j])
        near, cost = self.nearest(T, 2)
        if not starts and cost[0] > self.max_cost:
            self.failures += 1  # nothing in the table comes close: not reachable
            return None
        starts += list(near)
        for q0 in starts:
            q = self._local(T, q0)
            if q is None:
                continue
            confirmed = self.arm.inverse_kinematics(T, q)
            if confirmed is None:
                continue
            out = np.asarray(confirmed, dtype=np.float64)
            self.recent = [out, *self.recent[:7]]
            return out
        self.failures += 1
        return None
