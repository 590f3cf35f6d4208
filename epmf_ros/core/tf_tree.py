"""The vehicle's transform tree (ROS's TF) in plain numpy: frames, static and timed transforms, chains.

Each frame has at most one parent. An edge parent -> child holds T_parent_child, the pose of the child in the
parent's frame, which carries a point from child coordinates into parent coordinates: what a
geometry_msgs/TransformStamped with header.frame_id = parent and child_frame_id = child says. A static edge
(`/tf_static`, a URDF's fixed joints, the calibration) holds at all times; a dynamic one (`/tf`, odometry) is
a series of stamped samples, interpolated between the two nearest ones (translation linear, rotation by slerp)
and never extrapolated: past the newest sample (or before the oldest) the nearest one stands in for at most
`max_age_ns`, after that the lookup fails and says so.

`lookup(target, source, stamp_ns)` returns T_target_source (4 x 4, float64), which takes points in the
`source` frame into the `target` frame, composed through every intermediate frame (lidar -> base_link ->
camera_mount -> camera_optical): with C the two frames' nearest common ancestor,

    T_target_source = T_C_target^-1 . T_C_source,    T_C_f = T_C_p1 . T_p1_p2 . ... . T_pk_f.

A lookup that cannot be answered raises `TransformMissing`, which names the pair of frames and why; `find`
returns None instead. This mirrors tf2's `lookupTransform(target_frame, source_frame, time)`.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field

import numpy as np

from epmf_ros.core.ego_motion import interpolate

DEFAULT_MAX_AGE_NS = 200_000_000      # how long a timed transform's newest sample stands in for later ones
DEFAULT_MAX_GAP_NS = 1_000_000_000    # samples further apart than this are not interpolated between
DEFAULT_CACHE_NS = 10_000_000_000     # samples this much older than the newest are forgotten, as tf2's cache
RIGID_TOLERANCE = 1e-6


class TransformMissing(LookupError):
    """No transform between `target` and `source` at the time asked; `reason` says what is missing."""

    def __init__(self, target: str, source: str, reason: str):
        super().__init__(f"no transform from {source!r} to {target!r}: {reason}")
        self.target, self.source, self.reason = target, source, reason


def _checked_rigid(T: np.ndarray, what: str) -> np.ndarray:
    """4 x 4 float64 copy of T, refused unless an orthonormal right-handed rotation with last row 0 0 0 1.

    Private for now: core/rig's calibration check is to become the one check (noted for the lead)."""
    T = np.array(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ValueError(f"{what}: expected a finite 4 x 4 transform, got shape {T.shape}")
    R = T[:3, :3]
    error = max(np.abs(T[3] - [0, 0, 0, 1]).max(), np.abs(R.T @ R - np.eye(3)).max())
    if error > RIGID_TOLERANCE or np.linalg.det(R) < 0:
        raise ValueError(f"{what}: not a rigid transform (orthonormal rotation, last row 0 0 0 1)")
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4 x 4 transform: [R^T | -R^T t]."""
    inverse = np.eye(4)
    inverse[:3, :3] = T[:3, :3].T
    inverse[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return inverse


@dataclass
class _Edge:
    parent: str
    static: bool
    stamps: list[int] = field(default_factory=list)
    poses: list[np.ndarray] = field(default_factory=list)


class TFTree:
    """Transforms between named frames, static and timed; see the module's docstring for the conventions."""

    def __init__(self, max_age_ns: int = DEFAULT_MAX_AGE_NS, max_gap_ns: int = DEFAULT_MAX_GAP_NS,
                 cache_ns: int = DEFAULT_CACHE_NS):
        self.max_age_ns, self.max_gap_ns, self.cache_ns = max_age_ns, max_gap_ns, cache_ns
        self._edges: dict[str, _Edge] = {}

    @property
    def frames(self) -> set[str]:
        """Every frame named so far, parents and children."""
        return set(self._edges) | {edge.parent for edge in self._edges.values()}

    def parent(self, frame: str) -> str | None:
        edge = self._edges.get(frame)
        return None if edge is None else edge.parent

    def set_static(self, parent: str, child: str, T_parent_child: np.ndarray) -> None:
        """A transform that holds at all times; a later one for the same child replaces it (as /tf_static)."""
        T = _checked_rigid(T_parent_child, f"static transform {parent} -> {child}")
        self._check_edge(parent, child)
        self._edges[child] = _Edge(parent, static=True, stamps=[0], poses=[T])

    def add(self, parent: str, child: str, stamp_ns: int, T_parent_child: np.ndarray) -> None:
        """One sample of a timed transform (/tf); a child re-parented or turned dynamic starts afresh."""
        T = _checked_rigid(T_parent_child, f"transform {parent} -> {child}")
        self._check_edge(parent, child)
        edge = self._edges.get(child)
        if edge is None or edge.static or edge.parent != parent:
            edge = self._edges[child] = _Edge(parent, static=False)
        at = bisect.bisect_left(edge.stamps, stamp_ns)
        if at < len(edge.stamps) and edge.stamps[at] == stamp_ns:
            edge.poses[at] = T  # the same stamp again: the latest message wins
        else:
            edge.stamps.insert(at, stamp_ns)
            edge.poses.insert(at, T)
        keep = bisect.bisect_left(edge.stamps, edge.stamps[-1] - self.cache_ns)
        del edge.stamps[:keep], edge.poses[:keep]

    def _check_edge(self, parent: str, child: str) -> None:
        if not parent or not child or parent == child:
            raise ValueError(f"transform {parent!r} -> {child!r}: needs two different, non-empty frame names")
        frame: str | None = parent
        while frame is not None:  # a loop would make the tree a graph with no answer
            if frame == child:
                raise ValueError(f"transform {parent} -> {child}: {child} is already an ancestor of {parent}")
            frame = self.parent(frame)

    def chain(self, frame: str) -> list[str]:
        """frame, its parent, ..., the root."""
        chain = [frame]
        while (parent := self.parent(chain[-1])) is not None:
            chain.append(parent)
        return chain

    def _edge_at(self, child: str, stamp_ns: int | None, target: str, source: str) -> np.ndarray:
        edge = self._edges[child]
        if edge.static:
            return edge.poses[0]
        stamps, poses = edge.stamps, edge.poses
        if stamp_ns is None:
            return poses[-1]
        at = bisect.bisect_left(stamps, stamp_ns)
        if at < len(stamps) and stamps[at] == stamp_ns:
            return poses[at]
        if 0 < at < len(stamps):
            t0, t1 = stamps[at - 1], stamps[at]
            if t1 - t0 > self.max_gap_ns:
                raise TransformMissing(target, source, f"{edge.parent} -> {child} has no samples within "
                                       f"{self.max_gap_ns / 1e9:g} s around the time asked")
            return interpolate(poses[at - 1], poses[at], (stamp_ns - t0) / (t1 - t0))
        nearest = 0 if at == 0 else len(stamps) - 1
        age = abs(stamp_ns - stamps[nearest])
        if age > self.max_age_ns:
            side = "newest" if nearest else "oldest"
            limit = self.max_age_ns / 1e9
            raise TransformMissing(target, source, f"{edge.parent} -> {child}: the {side} sample is "
                                   f"{age / 1e9:.3f} s from the time asked (at most {limit:g} s)")
        return poses[nearest]

    def _to_ancestor(self, chain: list[str], stamp_ns: int | None, target: str, source: str) -> np.ndarray:
        """T_ancestor_frame for chain = [frame, ..., ancestor]."""
        T = np.eye(4)
        for child in chain[:-1]:
            T = self._edge_at(child, stamp_ns, target, source) @ T
        return T

    def lookup(self, target: str, source: str, stamp_ns: int | None = None) -> np.ndarray:
        """T_target_source at `stamp_ns` (None: each timed transform's newest); raises TransformMissing."""
        if target == source:
            return np.eye(4)
        for frame in (target, source):
            if frame not in self.frames:
                raise TransformMissing(target, source, f"frame {frame!r} is not in the tree")
        up_target, up_source = self.chain(target), self.chain(source)
        common = next((frame for frame in up_target if frame in set(up_source)), None)
        if common is None:
            raise TransformMissing(target, source, f"they are in two unconnected trees (roots "
                                   f"{up_target[-1]!r} and {up_source[-1]!r})")
        T_c_target = self._to_ancestor(up_target[:up_target.index(common) + 1], stamp_ns, target, source)
        T_c_source = self._to_ancestor(up_source[:up_source.index(common) + 1], stamp_ns, target, source)
        return invert(T_c_target) @ T_c_source

    def find(self, target: str, source: str, stamp_ns: int | None = None) -> np.ndarray | None:
        """lookup, or None where it would raise."""
        try:
            return self.lookup(target, source, stamp_ns)
        except TransformMissing:
            return None
