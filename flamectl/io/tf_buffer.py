"""A transform tree over time, as ROS's tf2 keeps one: look up ``T_target_source`` at a time.

Edges are ``T_parent_child`` (tf's ``TransformStamped``: ``header.frame_id`` is the parent,
``child_frame_id`` the child), static (``/tf_static``, valid at every time) or dynamic (``/tf``,
interpolated between samples: linear in translation, slerp in rotation, as tf2's
``BufferCore::lookupTransform`` does). A sample at exactly the asked time is returned unchanged
(no interpolation arithmetic), so a recording's own poses come back bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation, Slerp

from flamectl.errors import FormatError
from flamectl.geometry.transforms import invert

Array = NDArray[np.float64]


class TfError(FormatError):
    """A transform cannot be looked up: no chain between the frames, or no sample near the time."""


@dataclass
class _Edge:
    parent: str
    static: Array | None = None
    times_ns: list[int] = field(default_factory=list)
    poses: list[Array] = field(default_factory=list)  # T_parent_child per time
    _sorted: bool = True


class TfBuffer:
    """Every edge of a recording's tf tree; ``max_gap_ns`` bounds extrapolation past the samples."""

    def __init__(self, max_gap_ns: int = 0) -> None:
        self.max_gap_ns = int(max_gap_ns)
        self._edges: dict[str, _Edge] = {}  # by child frame: tf is a tree, one parent per child

    @staticmethod
    def _name(frame: str) -> str:
        return frame.lstrip("/")  # ROS 1 recordings often write "/frame"

    def add(self, parent: str, child: str, t_ns: int, T_parent_child: Array, static: bool) -> None:
        parent, child = self._name(parent), self._name(child)
        edge = self._edges.get(child)
        if edge is None or edge.parent != parent:
            # a re-parented frame: tf2 too keeps only the newest parent
            edge = self._edges[child] = _Edge(parent)
        T = np.asarray(T_parent_child, dtype=np.float64)
        if static:
            edge.static = T
            return
        if edge.times_ns and t_ns < edge.times_ns[-1]:
            edge._sorted = False
        edge.times_ns.append(int(t_ns))
        edge.poses.append(T)

    @property
    def frames(self) -> set[str]:
        return set(self._edges) | {e.parent for e in self._edges.values()}

    def _edge_at(self, child: str, t_ns: int) -> Array:
        edge = self._edges[child]
        if edge.static is not None:
            return edge.static
        if not edge._sorted:
            order = np.argsort(edge.times_ns, kind="stable")
            edge.times_ns = [edge.times_ns[i] for i in order]
            edge.poses = [edge.poses[i] for i in order]
            edge._sorted = True
        times = edge.times_ns
        i = int(np.searchsorted(times, t_ns))
        if i < len(times) and times[i] == t_ns:
            return edge.poses[i]
        if i == 0 or i == len(times):
            j = 0 if i == 0 else len(times) - 1
            if abs(times[j] - t_ns) <= self.max_gap_ns:
                return edge.poses[j]
            msg = (
                f"tf: {edge.parent} -> {child} has no sample near t = {t_ns * 1e-9:.6f} s "
                f"(samples from {times[0] * 1e-9:.6f} to {times[-1] * 1e-9:.6f} s)"
            )
            raise TfError(msg)
        t0, t1 = times[i - 1], times[i]
        a = (t_ns - t0) / (t1 - t0)
        P0, P1 = edge.poses[i - 1], edge.poses[i]
        rots = Rotation.from_matrix(np.stack([P0[:3, :3], P1[:3, :3]]))
        T = np.eye(4)
        T[:3, :3] = Slerp([0.0, 1.0], rots)([a]).as_matrix()[0]
        T[:3, 3] = (1 - a) * P0[:3, 3] + a * P1[:3, 3]
        return T

    def _chain(self, frame: str) -> list[str]:
        """``frame`` and its ancestors up to the root."""
        chain = [frame]
        while chain[-1] in self._edges:
            parent = self._edges[chain[-1]].parent
            if parent in chain:
                msg = f"tf: the tree has a loop through {parent}"
                raise TfError(msg)
            chain.append(parent)
        return chain

    def lookup(self, target: str, source: str, t_ns: int) -> Array:
        """``T_target_source`` at ``t_ns``: maps points in ``source`` into ``target``."""
        target, source = self._name(target), self._name(source)
        for f in (target, source):
            if f not in self.frames:
                msg = f"tf: frame {f!r} is not in the recording's tf tree (has {', '.join(sorted(self.frames)) or 'none'})"
                raise TfError(msg)
        up_s, up_t = self._chain(source), self._chain(target)
        common = next((f for f in up_s if f in up_t), None)
        if common is None:
            msg = (
                f"tf: no chain connects {target!r} and {source!r} "
                f"({target} reaches root {up_t[-1]!r}, {source} reaches root {up_s[-1]!r})"
            )
            raise TfError(msg)
        T_common_source = np.eye(4)
        for child in up_s[: up_s.index(common)]:
            T_common_source = self._edge_at(child, t_ns) @ T_common_source
        T_common_target = np.eye(4)
        for child in up_t[: up_t.index(common)]:
            T_common_target = self._edge_at(child, t_ns) @ T_common_target
        if not up_t.index(common):
            return T_common_source
        return invert(T_common_target) @ T_common_source

    def connects(self, target: str, source: str) -> bool:
        target, source = self._name(target), self._name(source)
        if target not in self.frames or source not in self.frames:
            return False
        return bool(set(self._chain(target)) & set(self._chain(source)))
