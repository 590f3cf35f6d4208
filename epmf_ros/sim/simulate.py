"""The simulator: a rig, a beam model and a seed give a deterministic sequence of frames.

Frames come in scenes of `frames_per_scene`: within a scene the ego drives along its lane at `speed`, or on an
arc at `yaw_rate` (rad/s) whose chord is the lane (it starts heading right of the lane and ends left of it,
so a scene stays on its street); each scene is a new street. The sweep rolls (sim.lidar): each column is cast
from the ego's pose at its own firing time, and its time is kept; `instant_sweep` casts the whole sweep from
the pose at the stamp, as before. With `camera_delay_ns` the cameras expose that long after the sweep's stamp
(its start), from where the ego has moved to by then. Other traffic stays where it is at the stamp, for the
sweep and the cameras alike, so only the ego's motion differs.
Scene `k` draws from the seed and `k` only, frame `i`'s sensor noise from the seed and `i` only, so any
frame can be made on its own and the same seed and rig give byte-identical output.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from epmf_ros.base.system import NS_PER_S
from epmf_ros.core.frame import Frame
from epmf_ros.core.rig import Rig
from epmf_ros.sim.camera import CameraRender, camera_model, render
from epmf_ros.sim.lidar import HDL64E, BeamModel, LidarScan, beam_directions, column_times, scan
from epmf_ros.sim.raycast import Caster, face_normals, rotate
from epmf_ros.sim.scene import Placement, Scene, generate_scene

LIDAR_HEIGHT = 1.73  # metres above the road, as on KITTI's car
FRAME_PERIOD_NS = 100_000_000  # 10 Hz
POSE_PERIOD_NS = 10_000_000  # 100 Hz, as an INS publishes: the poses a rolling sweep is interpolated between
SWEEP_END_NS = 99_999_000  # the sweep's last pose, short of the next stamp (where a new scene may start)


@dataclass(frozen=True)
class SimFrame:
    index: int
    stamp_ns: int
    scan: LidarScan
    cameras: dict[str, CameraRender]
    pose: np.ndarray  # 4 x 4 LiDAR frame to world
    lighting: str
    seconds: float = 0.0  # wall and CPU time it took to make
    cpu_seconds: float = 0.0
    camera_pose: np.ndarray | None = None  # LiDAR frame to world at the cameras' exposure (None: `pose`)
    camera_stamp_ns: int | None = None  # the cameras' exposure time (None: `stamp_ns`)
    # (stamp ns, 4 x 4 LiDAR frame to world) every POSE_PERIOD_NS over a rolling sweep and at the cameras'
    # exposure: what a vehicle's localisation would publish meanwhile; empty for an instantaneous sweep
    poses: tuple[tuple[int, np.ndarray], ...] = ()

    def to_frame(self, rig: Rig) -> Frame:
        """The pipeline's view of this frame (what a dataset folder or a bag of it reads back as)."""
        views = {c.name: c.view(self.cameras[c.name].image, stamp_ns=self.stamp_ns) for c in rig.cameras}
        return Frame(points=self.scan.points, views=views, stamp_ns=self.stamp_ns)


class Simulator:
    def __init__(self, rig: Rig, seed: int = 0, lidar: BeamModel = HDL64E, frames_per_scene: int = 1,
                 speed: float = 8.0, start_ns: int = 1_700_000_000_000_000_000, camera_delay_ns: int = 0,
                 placement: Placement | None = None, yaw_rate: float = 0.0, instant_sweep: bool = False):
        self.rig = rig
        self.placement = placement or Placement()  # how often the scenes hold the rare classes
        self.seed = int(seed)
        self.lidar = lidar
        self.frames_per_scene = max(1, int(frames_per_scene))
        self.speed = float(speed)
        self.start_ns = int(start_ns)
        self.camera_delay_ns = int(camera_delay_ns)
        self.yaw_rate = float(yaw_rate)  # rad/s, positive: turning left
        self.instant_sweep = bool(instant_sweep)
        self._column_times = column_times(lidar)
        self._cameras = [camera_model(c) for c in rig.cameras]
        self._beams = beam_directions(lidar)
        self._cached: tuple[int, Scene, Caster, np.ndarray, np.ndarray] | None = None
        self._world_dirs: list[np.ndarray] | None = None
        self._moved: tuple[int, Caster] | None = None
        self.frame_seconds: list[float] = []  # wall time of each frame made, for the timing line
        self.frame_cpu_seconds: list[float] = []  # CPU time of this process (all threads) per frame

    def scene(self, k: int) -> tuple[Scene, Caster, np.ndarray, np.ndarray]:
        """Scene k, its ray caster, face normals and the ego's start pose offsets (y, yaw)."""
        if self._cached is None or self._cached[0] != k:
            rng = np.random.default_rng([self.seed, k, 0])
            travel = self.speed * (self.frames_per_scene - 1) * FRAME_PERIOD_NS / NS_PER_S
            scene = generate_scene(rng, travel, self.speed, self.placement)
            offsets = np.array([scene.ego_y + rng.normal(0, 0.25), rng.normal(0, np.radians(1.5))])
            self._cached = (k, scene, Caster(scene.vertices, scene.faces), face_normals(scene.vertices, scene.faces),
                            offsets)
            self._world_dirs = None
        return self._cached[1:]

    def pose(self, index: int) -> np.ndarray:
        """The LiDAR's pose (4 x 4, LiDAR frame to world) at frame `index`'s stamp."""
        if self.yaw_rate:
            return self.poses_at(index, np.zeros(1))[0]
        _, _, _, (y, yaw) = self.scene(index // self.frames_per_scene)
        x = self.speed * (index % self.frames_per_scene) * FRAME_PERIOD_NS / NS_PER_S
        c, s = np.cos(yaw), np.sin(yaw)
        pose = np.eye(4)
        pose[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
        pose[:3, 3] = [x, y, LIDAR_HEIGHT]
        return pose

    def pose_at(self, index: int, offset_ns: int) -> np.ndarray:
        """The ego's pose `offset_ns` after frame `index`'s stamp."""
        if self.yaw_rate:
            return self.poses_at(index, np.array([offset_ns / NS_PER_S]))[0]
        pose = self.pose(index)
        pose[0, 3] += self.speed * offset_ns / NS_PER_S
        return pose

    def poses_at(self, index: int, offsets_s: np.ndarray) -> np.ndarray:
        """The ego's poses (n x 4 x 4) `offsets_s` seconds after frame `index`'s stamp: straight along x, or
        on the arc of `yaw_rate` whose chord over the scene is the lane."""
        offsets_s = np.asarray(offsets_s, dtype=np.float64)
        if not self.yaw_rate:
            poses = np.repeat(self.pose(index)[None], len(offsets_s), axis=0)
            poses[:, 0, 3] += self.speed * offsets_s
            return poses
        _, _, _, (y, yaw) = self.scene(index // self.frames_per_scene)
        seconds = (index % self.frames_per_scene) * FRAME_PERIOD_NS / NS_PER_S + offsets_s
        middle = (self.frames_per_scene - 1) * FRAME_PERIOD_NS / NS_PER_S / 2
        w, radius = self.yaw_rate, self.speed / self.yaw_rate
        heading, first = w * (seconds - middle), -w * middle  # of the travel, against the lane
        poses = np.repeat(np.eye(4)[None], len(offsets_s), axis=0)
        c, s = np.cos(yaw + heading), np.sin(yaw + heading)
        poses[:, 0, 0], poses[:, 0, 1], poses[:, 1, 0], poses[:, 1, 1] = c, -s, s, c
        poses[:, 0, 3] = radius * (np.sin(heading) - np.sin(first))
        poses[:, 1, 3] = y - radius * (np.cos(heading) - np.cos(first))
        poses[:, 2, 3] = LIDAR_HEIGHT
        return poses

    def caster(self, index: int) -> Caster:
        """The ray caster of frame `index`'s instant: traffic has moved since the scene began."""
        scene, caster, _, _ = self.scene(index // self.frames_per_scene)
        seconds = (index % self.frames_per_scene) * FRAME_PERIOD_NS / NS_PER_S
        if not seconds or not scene.velocities.any():
            return caster
        if self._moved is None or self._moved[0] != index:
            self._moved = (index, Caster(scene.vertices_at(seconds), scene.faces))
        return self._moved[1]

    def scan(self, index: int) -> tuple[LidarScan, np.random.Generator]:
        """Frame `index`'s LiDAR sweep alone (and the frame's noise generator, drawn past the sweep)."""
        scene, _, normals, _ = self.scene(index // self.frames_per_scene)
        rng = np.random.default_rng([self.seed, index, 1])
        columns = None if self.instant_sweep else self.poses_at(index, self._column_times)
        return scan(self.caster(index), scene, normals, self.pose(index), self.lidar, rng, self._beams,
                    columns), rng

    def frame(self, index: int) -> SimFrame:
        """Frame `index`: the scan, every camera's render and the poses, all a function of (seed, index) only."""
        began, began_cpu = time.perf_counter(), time.process_time()
        scene, _, normals, _ = self.scene(index // self.frames_per_scene)
        pose = self.pose(index)
        lidar, rng = self.scan(index)
        caster = self.caster(index)
        camera_pose = self.pose_at(index, self.camera_delay_ns) if self.camera_delay_ns else pose
        if self._world_dirs is None or self.yaw_rate:  # the heading is constant within a straight scene
            self._world_dirs = [rotate(m.directions, camera_pose[:3, :3]) for m in self._cameras]
        cameras = {m.name: render(caster, scene, normals, camera_pose, m, rng, d)
                   for m, d in zip(self._cameras, self._world_dirs, strict=True)}
        seconds, cpu = time.perf_counter() - began, time.process_time() - began_cpu
        self.frame_seconds.append(seconds)
        self.frame_cpu_seconds.append(cpu)
        stamp = self.start_ns + index * FRAME_PERIOD_NS
        return SimFrame(index, stamp, lidar, cameras, pose, scene.lighting.name, seconds, cpu,
                        camera_pose, stamp + self.camera_delay_ns, self.sweep_poses(index, stamp))

    def sweep_poses(self, index: int, stamp_ns: int) -> tuple[tuple[int, np.ndarray], ...]:
        """SimFrame.poses of frame `index` (stamped from `stamp_ns`)."""
        if self.instant_sweep:
            return ()
        offsets = sorted({*range(0, SWEEP_END_NS, POSE_PERIOD_NS), SWEEP_END_NS, self.camera_delay_ns})
        poses = self.poses_at(index, np.array(offsets) / NS_PER_S)
        return tuple((stamp_ns + offset, pose) for offset, pose in zip(offsets, poses, strict=True))

    def frames(self, indices: Iterable[int], workers: int = 1) -> Iterator[SimFrame]:
        """Frames in order, made by `workers` processes (each frame depends only on the seed and its index, so
        the output is the same for any number of workers)."""
        indices = list(indices)
        if workers <= 1 or len(indices) < 2:
            yield from (self.frame(i) for i in indices)
            return
        import multiprocessing

        # spawn: a forked child would inherit Embree's thread pool mid-state
        context = multiprocessing.get_context("spawn")
        settings = (self.rig, self.seed, self.lidar, self.frames_per_scene, self.speed, self.start_ns,
                    self.camera_delay_ns, self.placement, self.yaw_rate, self.instant_sweep)
        with context.Pool(workers, _start_worker, settings) as pool:
            for frame in pool.imap(_worker_frame, indices, chunksize=self.frames_per_scene):
                self.frame_seconds.append(frame.seconds)
                self.frame_cpu_seconds.append(frame.cpu_seconds)
                yield frame

    def timing_line(self) -> str:
        """Median and spread of the simulation time per frame (scene, scan and images; no file writing)."""
        t = np.array(self.frame_seconds)
        if not len(t):
            return "no frame simulated"
        cpu = float(np.median(self.frame_cpu_seconds))
        return (f"simulation {np.median(t):.3f} s/frame median (min {t.min():.3f}, max {t.max():.3f}, "
                f"CPU {cpu:.3f} s; "
                f"{self.lidar.beams} x {self.lidar.azimuth_steps} "
                f"{'instant' if self.instant_sweep else 'rolling'} scan, "
                + ", ".join(f"{m.width} x {m.height}" for m in self._cameras) + " image)")


_WORKER: Simulator | None = None


def _start_worker(rig: Rig, seed: int, lidar: BeamModel, frames_per_scene: int, speed: float, start_ns: int,
                  camera_delay_ns: int, placement: Placement, yaw_rate: float, instant_sweep: bool) -> None:
    global _WORKER
    # Ctrl-C reaches the whole process group: the parent decides when to stop, a worker must not die mid-frame
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _WORKER = Simulator(rig, seed, lidar, frames_per_scene, speed, start_ns, camera_delay_ns, placement,
                        yaw_rate, instant_sweep)


def _worker_frame(index: int) -> SimFrame:
    return _WORKER.frame(index)
