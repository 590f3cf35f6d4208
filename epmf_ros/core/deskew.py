"""Per-point time: a spinning LiDAR's points carried to one instant, in plain numpy.

A sweep is not an instant: column k of an HDL-64 at 10 Hz fires k / 2048 of 100 ms after the first. With the
vehicle's pose W(t) = T_world_ego(t), interpolated from pose samples, the point p_i fired at t_i is carried to
the LiDAR frame at the cloud's stamp t_s,

    p_i' = T_ego_lidar^-1 . W(t_s)^-1 . W(t_i) . T_ego_lidar . p_i,

and each camera's T_cam_lidar then carries the stamp to its exposure (core.ego_motion.compensated). The
composition of the two is the exact per-point transform to each camera's time,
T_cam_lidar . T_ego_lidar^-1 . W(t_cam)^-1 . W(t_i) . T_ego_lidar, so one deskewed cloud serves every camera,
and the per-sweep compensation is the special case t_i = t_s (this module then changes nothing).

Over the sweep the vehicle's motion is a cubic in time per matrix entry, fitted (least squares) to the pose
samples themselves where six or more cover the sweep (odometry at 50 Hz or more), else to six instants of
the pose source's own interpolation between them (core.ego_motion.interpolate: translation linear, rotation
by slerp). A cubic follows a vehicle's motion over 100 ms (a turn of 0.1 rad leaves 0.1^4 / 24 of it, 0.3 mm
at 80 m) and is smooth where the piecewise interpolation has corners at the samples; one matrix product and
Horner's rule then carry every point, with no search or gather per point.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from epmf_ros.base.system import NS_PER_S
from epmf_ros.core.ego_motion import MAX_GAP_NS, PoseSamples

__all__ = ["PoseSamples", "SweepClock", "deskew", "deskewed_points", "point_times"]

TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}  # lidar.time_unit -> seconds
# What the field counts from: the stamp, which is the sweep's start, middle or end; or `absolute`, the same
# clock as the stamp (Hesai's float64 seconds), the stamp then somewhere within the sweep.
TIME_REFERENCES = ("start", "middle", "end", "absolute")
# A time field may reach this share of a period beyond the sweep's nominal window (a sweep spans a little
# more than one period on some drivers) before it is called out of range.
RANGE_TOLERANCE = 0.1
# The sweep's motion: a polynomial of DEGREE in time per matrix entry, fitted to at least FIT_TIMES poses.
FIT_TIMES = 6
DEGREE = 3
# Points per matrix product: below OpenBLAS's threshold for threads (m n k < 262144), so it runs on this
# thread. On the shared 2-core machine one product of the whole cloud took 6 ms of CPU, its threads spinning
# for a core, against 0.7 ms in chunks.
BLAS_CHUNK = 5120  # 12 x 4 x 5120 = 245,760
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
        """The sweep's span (s) relative to the stamp: (0, period) for `start`, (-period, 0) for `end`, and
        for `absolute` either side."""
        if self.reference == "absolute":
            return -self.period, self.period
        start = {"start": 0.0, "middle": -0.5, "end": -1.0}[self.reference] * self.period
        return start, start + self.period


def warn_once(cause: str, message: str) -> None:
    """One warning per cause for the life of the process: a bad field repeats on every cloud."""
    if cause not in _warned:
        _warned.add(cause)
        logging.getLogger(__name__).warning(message)


def point_times(raw: np.ndarray | None, clock: SweepClock, stamp_ns: int = 0) -> np.ndarray | None:
    """The points' times (float64 s, relative to the stamp) from the raw field in `clock.unit`; None, with
    one warning, where the field is absent, all zeros, not finite or outside the sweep's window."""
    if not clock.field:
        return None
    if raw is None:
        warn_once(f"absent:{clock.field}", f"lidar.time_field {clock.field!r}: the cloud has no such field; "
                  "points are compensated per sweep")
        return None
    times = np.asarray(raw).reshape(-1)
    if not (times.dtype == np.float32 and clock.unit == "s" and clock.reference != "absolute"):
        times = times.astype(np.float64) * TIME_UNITS[clock.unit]  # float32 seconds (Velodyne) as they are
    if clock.reference == "absolute":
        times = times - stamp_ns / NS_PER_S  # float64 seconds of the epoch: 0.2 us apart, enough here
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
    warn_once(f"bad:{clock.field}",
              f"lidar.time_field {clock.field!r} {reason}; it is ignored and the points are compensated "
              "per sweep")
    return None


def deskewed_points(points: np.ndarray, raw_times: np.ndarray | None, clock: SweepClock, stamp_ns: int,
                    samples: PoseSamples | None, T_ego_lidar: np.ndarray) -> np.ndarray | None:
    """The cloud (N x 4 float32: x, y, z, intensity) with each point carried from its own time to the LiDAR
    frame at the stamp: the one step node, eval and segment share. None (the cloud is used as measured,
    compensated per sweep) where the rig names no time field, the field is unusable (one warning), or the
    poses do not cover the sweep (one warning)."""
    times = point_times(raw_times, clock, stamp_ns)
    if times is None:
        return None
    if samples is None or len(samples.stamps_ns) < 2 or np.diff(samples.stamps_ns).max() > MAX_GAP_NS:
        xyz = None
    else:
        out = np.empty((len(points), 4), dtype=np.float32)
        xyz = deskew(points[:, :3], times, stamp_ns, samples, T_ego_lidar, out[:, :3])
    if xyz is None:
        warn_once("poses", f"lidar.time_field {clock.field!r}: the vehicle poses do not cover a sweep "
                  "(ego_motion.topic, at least as often as the LiDAR spins); such clouds are compensated "
                  "per sweep")
        return None
    out[:, 3] = points[:, 3]
    return out


def _motion_series(low: float, high: float, stamp_ns: int, samples: PoseSamples, pose_at_stamp: np.ndarray,
                   T_ego_lidar: np.ndarray) -> tuple[np.ndarray, float, float]:
    """The motion L^-1 W(t_s)^-1 W(t) L over [low, high] (s after the stamp) as a cubic per matrix entry in
    s = (t - middle) / half: 3 (DEGREE + 1) x 4 float32 rows C_k, p' = sum_k s^k C_k [p; 1]. Fitted (least
    squares) to the pose samples themselves where FIT_TIMES or more lie within one sample of the span, else
    to FIT_TIMES instants of the pose source's own interpolation between them."""
    L = np.asarray(T_ego_lidar, dtype=np.float64)
    A = np.linalg.inv(L) @ np.linalg.inv(pose_at_stamp)
    offsets = (np.asarray(samples.stamps_ns, dtype=np.int64) - stamp_ns) / NS_PER_S
    first = max(int(np.searchsorted(offsets, low, side="right")) - 1, 0)
    last = min(int(np.searchsorted(offsets, high, side="left")) + 1, len(offsets))
    if last - first >= FIT_TIMES:  # poses at 50 Hz or more: no interpolation needed
        fit, poses = offsets[first:last], np.asarray(samples.poses[first:last], dtype=np.float64)
    else:
        middle, half = (low + high) / 2, (high - low) / 2
        fit = middle + half * np.cos(np.pi * (np.arange(FIT_TIMES) + 0.5) / FIT_TIMES)  # Chebyshev nodes
        ends = samples.stamps_ns[0], samples.stamps_ns[-1]
        at = np.clip(np.round(stamp_ns + fit * NS_PER_S), ends[0], ends[1]).astype(np.int64)
        poses = np.stack([samples.at(int(stamp)) for stamp in at])
    motion = A @ poses @ L
    middle, half = (fit[0] + fit[-1]) / 2, max(abs(fit[-1] - fit[0]) / 2, 1e-9)
    vandermonde = np.vander((fit - middle) / half, DEGREE + 1, increasing=True)
    coefficients = np.linalg.lstsq(vandermonde, motion[:, :3, :].reshape(len(fit), 12), rcond=None)[0]
    return coefficients.reshape(3 * (DEGREE + 1), 4).astype(np.float32), middle, half


def deskew(xyz: np.ndarray, times_s: np.ndarray, stamp_ns: int, samples: PoseSamples,
           T_ego_lidar: np.ndarray, out: np.ndarray | None = None) -> np.ndarray | None:
    """Each point carried from its firing time to the LiDAR frame at the stamp (module docstring).

    xyz: N x 3, LiDAR frame at each point's time, metres; times_s: N, seconds relative to `stamp_ns`;
    samples: poses covering the stamp and every point's time. Returns N x 3 float32 (written into `out`
    where given, e.g. the x, y, z columns of a cloud), or None where the samples do not cover them (no
    extrapolation)."""
    stamps = np.asarray(samples.stamps_ns, dtype=np.int64)
    pose_at_stamp = samples.at(stamp_ns)
    if pose_at_stamp is None or len(times_s) == 0 or len(stamps) < 2:
        return None
    low, high = float(times_s.min()), float(times_s.max())
    if stamp_ns + low * NS_PER_S < stamps[0] - 1 or stamp_ns + high * NS_PER_S > stamps[-1] + 1:
        return None
    series, middle, half = _motion_series(low, high, stamp_ns, samples, pose_at_stamp, T_ego_lidar)
    return _apply(series, np.float32(1 / half), np.float32(middle / half), xyz, times_s, out)


def _apply(series: np.ndarray, scale: np.float32, shift: np.float32, xyz: np.ndarray, times_s: np.ndarray,
           out: np.ndarray | None) -> np.ndarray:
    """p' = sum_k s^k C_k [p; 1], s = t * scale - shift, a chunk of BLAS_CHUNK points at a time: rows of
    coordinates (numpy's loops run along the points) that stay in the cache from the product to the result."""
    n = len(times_s)
    out = np.empty((n, 3), dtype=np.float32) if out is None else out
    homogeneous = np.ones((4, BLAS_CHUNK), dtype=np.float32)  # [x; y; z; 1]
    terms = np.empty((len(series), BLAS_CHUNK), dtype=np.float32)  # 3 (DEGREE + 1) rows
    s = np.empty(BLAS_CHUNK, dtype=np.float32)
    for begin in range(0, n, BLAS_CHUNK):
        end = min(begin + BLAS_CHUNK, n)
        m = end - begin
        homogeneous[:3, :m] = xyz[begin:end].T
        np.matmul(series, homogeneous[:, :m], out=terms[:, :m])
        np.multiply(times_s[begin:end], scale, out=s[:m], casting="unsafe")
        s[:m] -= shift
        acc = terms[3 * DEGREE:, :m]
        for k in range(DEGREE - 1, -1, -1):  # Horner's rule in s
            acc *= s[:m]
            acc += terms[3 * k:3 * k + 3, :m]
        out[begin:end] = acc.T
    return out
