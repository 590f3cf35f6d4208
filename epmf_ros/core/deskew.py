"""Per-point time: a spinning LiDAR's points carried to one instant, in plain numpy.

A sweep is not an instant: column k of an HDL-64 at 10 Hz fires k / 2048 of 100 ms after the first. With the
vehicle's pose W(t) = T_world_ego(t), interpolated from pose samples, the point p_i fired at t_i is carried to
the LiDAR frame at the cloud's stamp t_s,

    p_i' = T_ego_lidar^-1 . W(t_s)^-1 . W(t_i) . T_ego_lidar . p_i,

and each camera's T_cam_lidar then carries the stamp to its exposure (core.ego_motion.compensated). The
composition of the two is the exact per-point transform to each camera's time,
T_cam_lidar . T_ego_lidar^-1 . W(t_cam)^-1 . W(t_i) . T_ego_lidar, so one deskewed cloud serves every camera,
and the per-sweep compensation is the special case t_i = t_s (this module then changes nothing).

Between two pose samples the motion is interpolated as core.ego_motion.interpolate does (translation linear,
rotation by slerp, here as Rodrigues' formula about the samples' relative axis).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from epmf_ros.base.system import NS_PER_S
from epmf_ros.core.ego_motion import MAX_GAP_NS, PoseSamples

__all__ = ["PoseSamples", "SweepClock", "deskew", "deskewed_points", "point_times"]

TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}  # lidar.time_unit -> seconds
TIME_REFERENCES = ("start", "middle", "end")  # what the cloud's stamp is: the sweep's start, middle or end
# A time field may reach this share of a period beyond the sweep's nominal window (a sweep spans a little
# more than one period on some drivers) before it is called out of range.
RANGE_TOLERANCE = 0.1
_warned: set[str] = set()  # one warning per cause and field, per process


@dataclass(frozen=True)
class SweepClock:
    """How a cloud's per-point time field reads (the rig's `lidar.time_*` keys): its name (empty: none),
    unit, what the header stamp is, and the sweep period (s)."""

    field: str = ""
    unit: str = "s"
    reference: str = "start"
    period: float = 0.1

    @property
    def window(self) -> tuple[float, float]:
        """The sweep's span (s) relative to the stamp: (0, period) for `start`, (-period, 0) for `end`."""
        start = {"start": 0.0, "middle": -0.5, "end": -1.0}[self.reference] * self.period
        return start, start + self.period


def warn_once(cause: str, message: str) -> None:
    """One warning per cause for the life of the process: a bad field repeats on every cloud."""
    if cause not in _warned:
        _warned.add(cause)
        logging.getLogger(__name__).warning(message)


def point_times(raw: np.ndarray | None, clock: SweepClock) -> np.ndarray | None:
    """The points' times (float64 s, relative to the stamp) from the raw field in `clock.unit`; None, with
    one warning, where the field is absent, all zeros, not finite or outside the sweep's window."""
    if not clock.field:
        return None
    if raw is None:
        warn_once(f"absent:{clock.field}", f"lidar.time_field {clock.field!r}: the cloud has no such field; "
                  "points are compensated per sweep")
        return None
    times = np.asarray(raw).astype(np.float64, copy=False).reshape(-1) * TIME_UNITS[clock.unit]
    if len(times) == 0:
        return None
    low, high = float(times.min()), float(times.max())
    start, end = clock.window
    slack = RANGE_TOLERANCE * clock.period
    if not (np.isfinite(low) and np.isfinite(high)):
        reason = "holds values that are not finite"
    elif low == 0.0 and high == 0.0:
        reason = "is all zeros (the driver does not fill it)"
    elif low < start - slack or high > end + slack:
        reason = (f"spans {low:.6g} to {high:.6g} s, outside the sweep's {start:g} to {end:g} s "
                  f"(lidar.time_unit {clock.unit}, lidar.time_reference {clock.reference}, "
                  f"lidar.sweep_period {clock.period:g})")
    else:
        return times
    warn_once(f"bad:{clock.field}", f"lidar.time_field {clock.field!r} {reason}; it is ignored and the points "
              "are compensated per sweep")
    return None


def deskewed_points(points: np.ndarray, raw_times: np.ndarray | None, clock: SweepClock, stamp_ns: int,
                    samples: PoseSamples | None, T_ego_lidar: np.ndarray) -> np.ndarray | None:
    """The cloud (N x 4 float32: x, y, z, intensity) with each point carried from its own time to the LiDAR
    frame at the stamp: the one step node, eval and segment share. None (the cloud is used as measured,
    compensated per sweep) where the rig names no time field, the field is unusable (one warning), or the
    poses do not cover the sweep (one warning)."""
    times = point_times(raw_times, clock)
    if times is None:
        return None
    if samples is None or len(samples.stamps_ns) < 2 or np.diff(samples.stamps_ns).max() > MAX_GAP_NS:
        xyz = None
    else:
        xyz = deskew(points[:, :3], times, stamp_ns, samples, T_ego_lidar)
    if xyz is None:
        warn_once("poses", f"lidar.time_field {clock.field!r}: the vehicle poses do not cover a sweep "
                  "(ego_motion.topic, at least as often as the LiDAR spins); such clouds are compensated per sweep")
        return None
    out = np.array(points, dtype=np.float32)
    out[:, :3] = xyz
    return out


def _axis_angle(R: np.ndarray) -> tuple[np.ndarray, float]:
    """Unit axis and angle of a rotation (the axis is arbitrary for no rotation)."""
    angle = float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)))
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    norm = np.linalg.norm(w)
    if norm < 1e-12:  # no rotation (a half turn between two pose samples is no vehicle's)
        return np.array([0.0, 0.0, 1.0]), 0.0
    return w / norm, angle


class _Segment(NamedTuple):
    """The motion between two pose samples, as p' = G u + sin(f theta) G K u + (1 - cos(f theta)) G K^2 u
    + d + f e, with u = T_ego_lidar . p (Rodrigues' formula for the slerp of ego_motion.interpolate)."""

    linear: np.ndarray  # 3 x 9: p -> (G u, G K u, G K^2 u) without u's translation
    offset: np.ndarray  # 9: their constant parts, d folded into the first three
    drift: np.ndarray  # 3: e, the lerp of the translations
    theta: float


def _segment(A: np.ndarray, P0: np.ndarray, P1: np.ndarray, L: np.ndarray) -> _Segment:
    """A . W(f) . L between poses P0 (f = 0) and P1 (f = 1): W(f) = (R0 exp(f theta K), lerp)."""
    R0 = P0[:3, :3]
    # arccos gives the angle in [0, pi]: the short way round, which slerp takes too
    axis, theta = _axis_angle(R0.T @ P1[:3, :3])
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    G = A[:3, :3] @ R0
    stacked = np.concatenate([G, G @ K, G @ K @ K])  # 9 x 3
    offset = stacked @ L[:3, 3]
    offset[:3] += A[:3, :3] @ P0[:3, 3] + A[:3, 3]
    return _Segment((stacked @ L[:3, :3]).T, offset, A[:3, :3] @ (P1[:3, 3] - P0[:3, 3]), theta)


def deskew(xyz: np.ndarray, times_s: np.ndarray, stamp_ns: int, samples: PoseSamples,
           T_ego_lidar: np.ndarray) -> np.ndarray | None:
    """Each point carried from its firing time to the LiDAR frame at the stamp (module docstring).

    xyz: N x 3, LiDAR frame at each point's time, metres; times_s: N, seconds relative to `stamp_ns`;
    samples: poses covering the stamp and every point's time. Returns N x 3 float32 (component-major
    underneath: the arithmetic runs along the points), or None where the samples do not cover them (no
    extrapolation)."""
    stamps = np.asarray(samples.stamps_ns, dtype=np.int64)
    pose_at_stamp = samples.at(stamp_ns)
    if pose_at_stamp is None or len(times_s) == 0:
        return None
    knots = (stamps - stamp_ns) / NS_PER_S  # float64 seconds: exact to the ns for any sweep length
    low, high = float(times_s.min()), float(times_s.max())
    if low < knots[0] or high > knots[-1]:
        return None
    L = np.asarray(T_ego_lidar, dtype=np.float64)
    A = np.linalg.inv(L) @ np.linalg.inv(pose_at_stamp)
    if len(knots) < 2:
        return None
    # the segments [knots[s], knots[s + 1]] the points fall in: first to last - 1
    first = min(max(int(np.searchsorted(knots, low, side="right")) - 1, 0), len(knots) - 2)
    last = max(min(int(np.searchsorted(knots, high, side="left")), len(knots) - 1), first + 1)
    if last - first == 1:
        return _apply(xyz, times_s, knots, first, samples.poses, A, L).T
    segment = np.searchsorted(knots[first + 1:last], times_s, side="right").astype(np.int16)
    order = np.argsort(segment, kind="stable")  # radix sort of small integers: linear time
    bounds = np.searchsorted(segment[order], np.arange(last - first + 1))
    # one gather into segment order, contiguous slices per segment, one scatter back
    xyz_sorted, times_sorted = np.asarray(xyz)[order], times_s[order]
    out = np.empty((3, len(xyz)), dtype=np.float32)
    for s, begin, end in zip(range(first, last), bounds[:-1], bounds[1:], strict=True):
        if end > begin:
            out[:, begin:end] = _apply(xyz_sorted[begin:end], times_sorted[begin:end], knots, s, samples.poses,
                                       A, L)
    scattered = np.empty_like(out)
    scattered[:, order] = out
    return scattered.T


def _apply(xyz: np.ndarray, times_s: np.ndarray, knots: np.ndarray, s: int, poses: np.ndarray,
           A: np.ndarray, L: np.ndarray) -> np.ndarray:
    """Segment s's motion applied to its points (3 x n float32): one matrix product, then per point the
    slerp's angle. Rows of points, not columns: numpy's loops then run along the points."""
    f = ((times_s - knots[s]) / (knots[s + 1] - knots[s])).astype(np.float32)
    seg = _segment(A, np.asarray(poses[s], np.float64), np.asarray(poses[s + 1], np.float64), L)
    terms = seg.linear.T.astype(np.float32) @ np.asarray(xyz, dtype=np.float32).T  # 9 x n
    terms += seg.offset.astype(np.float32)[:, None]
    phi = f * np.float32(seg.theta)
    out = terms[:3]
    out += np.sin(phi) * terms[3:6]
    out += (np.float32(1) - np.cos(phi)) * terms[6:9]
    out += f * seg.drift.astype(np.float32)[:, None]
    return out
