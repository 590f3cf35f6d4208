"""Approximate-time synchronisation of one LiDAR stream with N camera streams, in plain Python.

The node and the bag evaluator feed the same `ApproximateSync` with the same messages, so what is evaluated
is what runs on the car. Its notion of time is the sensors' own stamps (the newest stamp seen, or an explicit
`poll(now_ns)`), never the wall clock, so replaying a bag gives the same matches every time.

Rules, per cloud at stamp t (stamps in ns; a camera's image stamps have its `time_offset` added first):
- for each camera, the image nearest to t, if it lies within `slop`; else that camera is missing;
- a camera's choice is final once it has an image stamped at or after t (later ones can only be farther);
  or, for a camera silent for `camera_timeout` before t, once time has reached t + slop (an image of its
  return could still be in flight); else once time has reached t + camera_timeout;
- clouds come out in stamp order, one matched set per cloud; a cloud older than one already emitted is
  dropped (counted), as is the oldest when more than `queue_size` wait;
- memory is bounded: at most `queue_size` clouds and `queue_size` images per camera are kept.
CameraInfo is latched per camera (vehicles publish it beside every image): the latest one wins.

Ego motion (`ego_motion=True`): vehicle poses (4 x 4, vehicle to world) fed by `add_pose` are looked up at
the cloud's stamp and at each matched image's (shifted) stamp, interpolated between the poses around it
(epmf_ros.core.ego_motion.PoseBuffer), and come out in the MatchedSet. A cloud also waits until a pose stamped at
or after t + slop + the largest camera offset is in (every matched image is then covered), or time has
reached t + camera_timeout; a stamp the poses do not cover gets None (no compensation for that camera).
With a sweep window (`sweep`: the span of the cloud's points relative to its stamp, from lidar.time_*), the
cloud also waits for a pose past the sweep's end, and the MatchedSet carries the poses over the whole sweep
(`sweep_poses`), from which each point's own time is looked up (epmf_ros.core.deskew).
"""

from __future__ import annotations

import bisect
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from epmf_ros.base.system import NS_PER_S
from epmf_ros.core.ego_motion import PoseBuffer, PoseSamples
from epmf_ros.core.rig_params import default_of


@dataclass(frozen=True)
class Match:
    """The image chosen for one camera: its own (unshifted) stamp, the payload and the latched info."""

    stamp_ns: int
    image: Any
    info: Any


@dataclass(frozen=True)
class MatchedSet:
    """One cloud and, per camera of the rig, its matched image, or None (missing: a degraded frame)."""

    stamp_ns: int
    cloud: Any
    matches: dict[str, Match | None]
    infos: dict[str, Any]  # latest CameraInfo per camera, also for cameras without an image
    lidar_pose: Any = None  # vehicle pose at the cloud's stamp (ego_motion only), or None
    camera_poses: dict[str, Any] = field(default_factory=dict)  # vehicle pose at each matched image's stamp
    sweep_poses: PoseSamples | None = None  # the poses over the sweep's span (ego_motion with a sweep window)

    @property
    def missing(self) -> tuple[str, ...]:
        return tuple(name for name, match in self.matches.items() if match is None)

    @property
    def degraded(self) -> bool:
        return any(match is None for match in self.matches.values())


@dataclass
class SyncStats:
    clouds_in: int = 0
    images_in: int = 0
    emitted: int = 0
    degraded: int = 0
    clouds_dropped_late: int = 0  # stamped at or before a cloud already emitted, or a repeated stamp
    clouds_dropped_overflow: int = 0  # forced out by queue_size, emitted with what was there
    images_dropped: int = 0  # pushed out of a full image queue or too old to match any cloud
    missing: dict[str, int] = field(default_factory=dict)  # per camera, sets emitted without it


@dataclass
class _Camera:
    offset_ns: int
    stamps: list[int] = field(default_factory=list)  # shifted stamps, sorted
    images: list[Any] = field(default_factory=list)
    newest_ns: int | None = None  # newest shifted stamp ever seen
    info: Any = None


class ApproximateSync:
    """One LiDAR stream + N cameras -> MatchedSets, one per cloud, in stamp order."""

    def __init__(
        self,
        cameras: Iterable[str],
        queue_size: int = default_of("sync.queue_size"),
        slop: float = default_of("sync.slop"),
        camera_timeout: float = default_of("sync.camera_timeout"),
        time_offsets: Mapping[str, float] | None = None,
        ego_motion: bool = False,
        sweep: tuple[float, float] = (0.0, 0.0),
    ):
        if queue_size < 1:
            raise ValueError("queue_size must be at least 1")
        offsets = dict(time_offsets or {})
        self._cameras = {name: _Camera(offset_ns=round(offsets.get(name, 0.0) * NS_PER_S)) for name in cameras}
        unknown = set(offsets) - set(self._cameras)
        if unknown:
            raise ValueError(f"time offsets for unknown cameras: {', '.join(sorted(unknown))}")
        self.queue_size = queue_size
        self.slop_ns = round(slop * NS_PER_S)
        self.timeout_ns = round(camera_timeout * NS_PER_S)
        self._clouds: deque[tuple[int, Any]] = deque()  # sorted by stamp
        self._last_emitted: int | None = None
        self._now: int | None = None
        self._poses = PoseBuffer() if ego_motion else None
        # seconds relative to a cloud's stamp over which its points were fired: (0, 0) is one instant
        self._sweep_ns = (round(sweep[0] * NS_PER_S), round(sweep[1] * NS_PER_S))
        self._pose_lead_ns = self._pose_lead()
        self.stats = SyncStats(missing={name: 0 for name in self._cameras})

    @property
    def cameras(self) -> tuple[str, ...]:
        return tuple(self._cameras)

    @property
    def now_ns(self) -> int | None:
        """The newest stamp of any message seen (polls do not move it)."""
        return self._now

    @property
    def pending(self) -> int:
        return len(self._clouds)

    def add_info(self, camera: str, info: Any) -> None:
        self._camera(camera).info = info

    def add_pose(self, stamp_ns: int, pose: Any) -> list[MatchedSet]:
        """A vehicle pose (4 x 4 array, vehicle to world) at `stamp_ns`; ignored without ego_motion."""
        if self._poses is None:
            return []
        self._poses.add(stamp_ns, pose)
        # Poses do not move the clock: a localisation running ahead of the sensors must not time out a
        # camera whose image is still on its way.
        return self._release()

    def add_image(self, camera: str, stamp_ns: int, image: Any) -> list[MatchedSet]:
        """Queue one image of `camera` (its own stamp; the camera's offset is added here); the sets now due."""
        state = self._camera(camera)
        shifted = stamp_ns + state.offset_ns
        self.stats.images_in += 1
        if self._last_emitted is not None and shifted < self._last_emitted - self.slop_ns:
            self.stats.images_dropped += 1  # too old for any cloud still to come
            return self._release()
        at = bisect.bisect_right(state.stamps, shifted)
        state.stamps.insert(at, shifted)
        state.images.insert(at, (stamp_ns, image))
        if len(state.stamps) > self.queue_size:
            del state.stamps[0], state.images[0]
            self.stats.images_dropped += 1
        state.newest_ns = shifted if state.newest_ns is None else max(state.newest_ns, shifted)
        self._advance(shifted)
        return self._release()

    def add_cloud(self, stamp_ns: int, cloud: Any) -> list[MatchedSet]:
        """Queue one cloud; the sets now due, the oldest clouds first when more than `queue_size` wait."""
        self.stats.clouds_in += 1
        stamps = [stamp for stamp, _ in self._clouds]
        if (self._last_emitted is not None and stamp_ns <= self._last_emitted) or stamp_ns in stamps:
            self.stats.clouds_dropped_late += 1  # late, or a repeated stamp
            return self._release()
        self._clouds.insert(bisect.bisect_right(stamps, stamp_ns), (stamp_ns, cloud))
        self._advance(stamp_ns)
        out = []
        while len(self._clouds) > self.queue_size:
            self.stats.clouds_dropped_overflow += 1
            out.append(self._emit())
        return out + self._release()

    def poll(self, now_ns: int) -> list[MatchedSet]:
        """Let time pass without a message (the node calls this from a timer): releases timed-out clouds.

        The time polled is an estimate (the node extrapolates the newest stamp by the wall clock), so it is
        not kept: a cloud arriving later is judged by message stamps and the polls after it. Else a sensor
        clock slower than the wall (a bag played at half rate, stamps that lag) would make every new cloud
        look timed out on arrival, before its images could come in."""
        return self._release(now_ns)

    def flush(self) -> list[MatchedSet]:
        """End of input (a bag's end): every waiting cloud comes out with what is there."""
        out = []
        while self._clouds:
            out.append(self._emit())
        return out

    def retune(self, slop: float, camera_timeout: float, time_offsets: Mapping[str, float]) -> None:
        """New slop, camera timeout and per-camera offsets (s) for the next match (a live parameter set).

        The queued images move with their camera's offset, so the next cloud is matched as if the new
        offset had always been in force; what was already emitted stays as it was."""
        unknown = set(time_offsets) - set(self._cameras)
        if unknown:
            raise ValueError(f"time offsets for unknown cameras: {', '.join(sorted(unknown))}")
        self.slop_ns = round(slop * NS_PER_S)
        self.timeout_ns = round(camera_timeout * NS_PER_S)
        for name, offset in time_offsets.items():
            state = self._cameras[name]
            shift = round(offset * NS_PER_S) - state.offset_ns
            state.offset_ns += shift
            state.stamps = [stamp + shift for stamp in state.stamps]  # one shift keeps them sorted
            state.newest_ns = None if state.newest_ns is None else state.newest_ns + shift
        self._pose_lead_ns = self._pose_lead()

    def _pose_lead(self) -> int:
        """How far past a cloud's stamp a pose must be in: past every image it may match, and past the
        sweep's last point."""
        images = self.slop_ns + max((abs(c.offset_ns) for c in self._cameras.values()), default=0)
        return max(images, self._sweep_ns[1])

    def reset(self) -> None:
        """Forget every waiting message and the clock, keeping the stats and the latched CameraInfo: for
        when sensor time jumps back (a bag played in a loop, a simulator restarted)."""
        self._clouds.clear()
        self._last_emitted = self._now = None
        for state in self._cameras.values():
            state.stamps.clear()
            state.images.clear()
            state.newest_ns = None
        if self._poses is not None:
            self._poses.clear()

    def _camera(self, name: str) -> _Camera:
        try:
            return self._cameras[name]
        except KeyError:
            raise ValueError(f"unknown camera {name!r}") from None

    def _advance(self, stamp_ns: int) -> None:
        self._now = stamp_ns if self._now is None else max(self._now, stamp_ns)

    def _decided(self, state: _Camera, stamp_ns: int, now_ns: int | None) -> bool:
        newest = state.newest_ns
        if newest is not None and newest >= stamp_ns:
            return True  # an image at or after t is in: later ones can only be farther
        now = self._now if now_ns is None else max(now_ns, self._now if self._now is not None else now_ns)
        waited = -1 if now is None else now - stamp_ns
        if newest is not None and stamp_ns - newest > self.timeout_ns:
            # The camera had gone silent before t. It may just have come back with an image still in
            # flight, so wait as long as an image that could still match (stamped up to t + slop) needs.
            return waited >= self.slop_ns
        return waited >= self.timeout_ns

    def _release(self, now_ns: int | None = None) -> list[MatchedSet]:
        out = []
        while self._clouds and all(self._decided(s, self._clouds[0][0], now_ns) for s in self._cameras.values()) \
                and self._poses_decided(self._clouds[0][0], now_ns):
            out.append(self._emit())
        return out

    def _poses_decided(self, stamp_ns: int, now_ns: int | None) -> bool:
        if self._poses is None:
            return True
        newest = self._poses.newest_ns
        if newest is not None and newest >= stamp_ns + self._pose_lead_ns:
            return True
        now = self._now if now_ns is None else max(now_ns, self._now if self._now is not None else now_ns)
        return now is not None and now - stamp_ns >= self.timeout_ns

    def _emit(self) -> MatchedSet:
        stamp_ns, cloud = self._clouds.popleft()
        matches = {name: self._nearest(state, stamp_ns) for name, state in self._cameras.items()}
        self._last_emitted = stamp_ns
        for state in self._cameras.values():
            self._prune(state)
        infos = {name: s.info for name, s in self._cameras.items()}
        if self._poses is None:
            result = MatchedSet(stamp_ns, cloud, matches, infos)
        else:
            camera_poses = {name: self._poses.at(match.stamp_ns + self._cameras[name].offset_ns)
                            for name, match in matches.items() if match is not None}
            start, end = self._sweep_ns
            sweep = self._poses.samples(stamp_ns + start, stamp_ns + end) if start != end else None
            result = MatchedSet(stamp_ns, cloud, matches, infos, self._poses.at(stamp_ns), camera_poses,
                                sweep)
            self._poses.prune(stamp_ns - max(self._pose_lead_ns, -start))
        self.stats.emitted += 1
        if result.degraded:
            self.stats.degraded += 1
            for name in result.missing:
                self.stats.missing[name] += 1
        return result

    def _nearest(self, state: _Camera, stamp_ns: int) -> Match | None:
        at = bisect.bisect_left(state.stamps, stamp_ns)
        # Ties go to the earlier image, so the choice does not depend on what arrives later.
        candidates = [i for i in (at - 1, at) if 0 <= i < len(state.stamps)]
        if not candidates:
            return None
        best = min(candidates, key=lambda i: (abs(state.stamps[i] - stamp_ns), state.stamps[i]))
        if abs(state.stamps[best] - stamp_ns) > self.slop_ns:
            return None
        original, image = state.images[best]
        return Match(original, image, state.info)

    def _prune(self, state: _Camera) -> None:
        # Clouds to come are newer than the last emitted one, so images older than it by more than the slop
        # can never match again.
        keep = bisect.bisect_left(state.stamps, self._last_emitted - self.slop_ns)
        if keep:
            del state.stamps[:keep], state.images[:keep]
